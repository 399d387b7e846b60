"""The transformers backend on a tiny random Qwen2.5-VL built offline, saved to a temporary
directory and loaded back with ``from_pretrained`` (the code path a 7B model takes)."""

from __future__ import annotations

import io

import pytest
from PIL import Image

from m2agents import backends, qwen
from m2agents import hf_backend as hb
from m2core.actions import Action
from m2core.agents import Candidate, Step
from m2core.environment import Observation
from miner.config import ConfigError
from tests.optional import requires

pytestmark = requires("torch", "transformers", extra="train")

W, H = 360, 640  # a small phone keeps the random vision tower fast


@pytest.fixture(scope="module")
def model_dir(tiny_qwen):
    return tiny_qwen


def observation(color=(30, 120, 200), size=(W, H)) -> Observation:
    img = Image.new("RGB", size, color)
    for x in range(0, size[0], 40):  # some structure for the vision tower
        img.paste((255 - color[0], 90, 40), (x, 100, x + 20, 140))
    buf = io.BytesIO()
    img.save(buf, "PNG")
    return Observation(size[0], size[1], (), "com.m2.maps", buf.getvalue())


def spec(model_dir, **kw) -> dict:
    return {"backend": "transformers", "model_dir": str(model_dir), **kw}


def test_tiny_checkpoint_loads_like_a_real_one(model_dir):
    from transformers import AutoImageProcessor, AutoTokenizer, Qwen2_5_VLForConditionalGeneration

    model = Qwen2_5_VLForConditionalGeneration.from_pretrained(model_dir)
    tok = AutoTokenizer.from_pretrained(model_dir)
    ip = AutoImageProcessor.from_pretrained(model_dir)
    assert model.config.model_type == "qwen2_5_vl" and model.config.text_config.hidden_size == 64
    assert model.config.vision_config.depth == 2
    assert (ip.patch_size, ip.merge_size) == (14, 2)
    v, i = tok.encode("valid", add_special_tokens=False), tok.encode("invalid", add_special_tokens=False)
    assert v[0] != i[0]
    assert model.config.image_token_id == tok.convert_tokens_to_ids("<|image_pad|>")
    text = tok.apply_chat_template(
        [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": "hi"}]},
         {"role": "assistant", "content": "", "tool_calls": [
             {"function": {"name": "mobile_use", "arguments": {"action": "wait", "time": 1}}}]}],
        tools=[{"type": "function", "function": qwen.mobile_use_tool(364, 644)}], tokenize=False)
    assert "<tools>\n{" in text and "<|vision_start|><|image_pad|><|vision_end|>hi" in text
    assert '<tool_call>\n{"name": "mobile_use", "arguments": {"action": "wait", "time": 1}}\n</tool_call>' in text


def test_propose_returns_a_candidate_and_never_raises(model_dir):
    agent = hb.make_agent("infer", spec(model_dir, max_new_tokens=24), seed=0)
    hist = [Step(Action(action="click", coordinate=(100, 200)), "click 'Maps'", observation=observation())]
    prev = [Candidate(raw="", action=Action(action="system_button", button="Back"), backend="b")]
    for temperature in (0.0, 1.0):
        agent.config = hb.ModelConfig(**{**agent.config.__dict__, "temperature": temperature})
        cand = agent.propose("Open the settings", observation(), hist, prev)
        assert isinstance(cand, Candidate) and isinstance(cand.raw, str)
        assert cand.valid or cand.error  # random weights: almost surely invalid, but said why
        assert cand.usage.prompt_tokens > 100 and 1 <= cand.usage.completion_tokens <= 24
        assert cand.backend == "transformers:" + model_dir.name


def test_orchestra_and_outcome_never_raise(model_dir):
    orch = hb.make_agent("orchestra", spec(model_dir, max_new_tokens=12), 0)
    cands = [Candidate(raw="", action=Action(action="click", coordinate=(10, 20)), backend="a"),
             Candidate(raw="", action=Action(action="wait", time=1.0), backend="a")]
    res = orch.merge("x", observation(), cands)
    assert sorted(i for g in res.groups for i in g) == [0, 1]
    assert orch.choose("x", observation(), [], cands).index in (0, 1)
    judge = hb.make_agent("judge", spec(model_dir, max_new_tokens=12), 0)
    assert judge.outcome("x", observation(), []).status in ("success", "failure", "intermediate")
    assert judge.model is orch.model  # one loaded model per directory


def direct_logits(model_dir, req: qwen.Request):
    """The next-token logits computed without the backend: tokenizer, image processor and
    model straight from the directory, image tokens expanded by hand."""
    import torch
    from transformers import AutoImageProcessor, AutoTokenizer, Qwen2_5_VLForConditionalGeneration

    tok = AutoTokenizer.from_pretrained(model_dir)
    ip = AutoImageProcessor.from_pretrained(model_dir)
    model = Qwen2_5_VLForConditionalGeneration.from_pretrained(model_dir).eval()
    text = tok.apply_chat_template(req.hf_messages(), add_generation_prompt=True, tokenize=False)
    pix = ip(images=[req.image.image], return_tensors="pt")
    n_image_tokens = int(pix["image_grid_thw"].prod()) // ip.merge_size**2
    text = text.replace("<|image_pad|>", "<|image_pad|>" * n_image_tokens)
    ids = tok(text, return_tensors="pt", add_special_tokens=False)
    # transformers 5 places image tokens by mm_token_type_ids (1 = image) for the 3-D rope
    mm = (ids["input_ids"] == model.config.image_token_id).long()
    with torch.no_grad():
        out = model(input_ids=ids["input_ids"], attention_mask=ids["attention_mask"], mm_token_type_ids=mm,
                    pixel_values=pix["pixel_values"], image_grid_thw=pix["image_grid_thw"])
    logits = out.logits[0, -1]
    valid, invalid = tok.encode("valid")[0], tok.encode("invalid")[0]
    return logits[valid].item(), logits[invalid].item()


def test_process_reward_is_the_softmax_of_two_logits(model_dir):
    import torch

    judge = hb.make_agent("judge", spec(model_dir), 0)
    obs = observation()
    hist = [Step(Action(action="click", coordinate=(100, 200)), "click 'Maps'", observation=obs)]
    pj = judge.process("Get a route home", obs, hist)
    lv, li = direct_logits(model_dir, qwen.judge_request("process", "Get a route home", obs, hist, judge.pixels))
    assert pj.logit_valid == pytest.approx(lv, abs=1e-5) and pj.logit_invalid == pytest.approx(li, abs=1e-5)
    expected = torch.softmax(torch.tensor([lv, li], dtype=torch.float64), 0)[0].item()
    assert pj.reward == pytest.approx(expected, abs=1e-6)
    assert pj.raw in ("valid", "invalid") and pj.usage.prompt_tokens > 100


def test_batching_gives_the_same_rewards_as_one_by_one(model_dir):
    judge = hb.make_agent("judge", spec(model_dir, batch_size=3), 0)
    a, b = observation(), observation((200, 40, 10), size=(300, 640))
    click = Step(Action(action="click", coordinate=(100, 200)), "click 'Maps'", observation=a)
    swipe = Step(Action(action="swipe", coordinate=(150, 500), coordinate2=(150, 100)), "scroll down", observation=a)
    obs = [a, b, a, b]
    hists = [[], [click], [click, swipe, click], [swipe]]  # different prompt lengths: padding matters
    batched = judge.process_batch("Find a cafe", obs, hists)
    single = [judge.process("Find a cafe", o, h) for o, h in zip(obs, hists)]
    assert len(batched) == 4
    for x, y in zip(batched, single):
        assert x.logit_valid == pytest.approx(y.logit_valid, abs=1e-4)
        assert x.logit_invalid == pytest.approx(y.logit_invalid, abs=1e-4)
        assert x.reward == pytest.approx(y.reward, abs=1e-5)
    assert len({round(p.reward, 6) for p in single}) > 1  # the inputs do reach the model


def test_lora_adapter_gives_the_in_memory_peft_logits(model_dir, tmp_path):
    import torch
    from peft import LoraConfig, get_peft_model
    from transformers import Qwen2_5_VLForConditionalGeneration

    torch.manual_seed(1)
    base = Qwen2_5_VLForConditionalGeneration.from_pretrained(model_dir)
    peft_model = get_peft_model(base, LoraConfig(r=4, lora_alpha=8, init_lora_weights=False,
                                                 target_modules=["q_proj", "v_proj", "o_proj"])).eval()
    adapter = tmp_path / "adapter"
    peft_model.save_pretrained(adapter)

    judge = hb.make_agent("judge", spec(model_dir, adapter=str(adapter)), 0)
    plain = hb.make_agent("judge", spec(model_dir), 0)
    assert judge.model is not plain.model and judge.name.endswith("+adapter")
    req = qwen.judge_request("process", "Call Alice", observation(), [], judge.pixels)
    batch = judge.model.encode([req])
    with torch.no_grad():
        expected = peft_model(**batch).logits[:, -1, :]
    got, _ = judge.model.last_logits([req])
    torch.testing.assert_close(got, expected, rtol=0, atol=1e-6)
    base_logits, _ = plain.model.last_logits([req])
    assert not torch.allclose(base_logits, got, atol=1e-4)  # the adapter changes the model


@pytest.mark.parametrize("bad, message", [
    ({"temperture": 0.1}, "unknown key 'temperture'"),
    ({"dtype": "fp8"}, "dtype must be one of"),
    ({"device": "tpu"}, "device must be"),
    ({"max_new_tokens": 0}, "max_new_tokens must be a positive integer"),
    ({"adapter": "/nonexistent"}, "not a LoRA adapter"),
])
def test_bad_config_is_one_clear_line(model_dir, bad, message):
    with pytest.raises(ConfigError, match=message) as err:
        hb.make_agent("infer", spec(model_dir, **bad), 0)
    assert "\n" not in str(err.value)


def test_missing_model_dir(tmp_path):
    with pytest.raises(ConfigError, match="model_dir is required"):
        hb.make_agent("judge", {"backend": "transformers"}, 0)
    with pytest.raises(ConfigError, match="not a model directory"):
        hb.make_agent("judge", {"backend": "transformers", "model_dir": str(tmp_path)}, 0)


def test_split_judge_with_a_transformers_process_model(model_dir):
    judge = backends.make_agent("judge", spec(model_dir, max_new_tokens=8, process=spec(model_dir)), 0)
    assert isinstance(judge, backends.SplitJudgeAgent)
    out = judge.process_batch("x", [observation()], [[]])
    assert len(out) == 1 and 0.0 <= out[0].reward <= 1.0
