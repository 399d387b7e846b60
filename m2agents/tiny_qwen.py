"""A tiny, randomly initialised Qwen2.5-VL checkpoint, built offline.

:func:`build_tiny_qwen25vl` writes a model directory that loads back exactly the way a real
Qwen2.5-VL checkpoint does (``Qwen2_5_VLForConditionalGeneration.from_pretrained(dir)``,
``AutoTokenizer.from_pretrained(dir)``, the image processor from ``preprocessor_config.json``),
so tests, the exporter, the trainer and the GPU check drive the same code path a 7B model
takes, without downloading anything:

* a byte-level BPE tokenizer trained (with the ``tokenizers`` library) on the m2 prompts and
  tool-call text, plus the Qwen special tokens, so ``valid`` and ``invalid`` are single,
  distinct tokens, as they are in the real Qwen vocabulary;
* a Qwen2-VL chat template that renders image content parts, tools (``<tools>`` in the
  system prompt) and assistant ``<tool_call>`` blocks;
* a 2-layer text model (hidden 64) and a 2-block vision tower (patch 14, merge 2: the same
  28-pixel grid as the real model, so ``smart_resize`` sizes agree).

Random weights mean the answers are noise: the point is the plumbing, not the policy.
"""

from __future__ import annotations

import json
from pathlib import Path

SPECIAL_TOKENS = (
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|object_ref_start|>",
    "<|object_ref_end|>",
    "<|box_start|>",
    "<|box_end|>",
    "<|quad_start|>",
    "<|quad_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|vision_pad|>",
    "<|image_pad|>",
    "<|video_pad|>",
)
# ordinary (non-special) added tokens, as in Qwen2.5's tokenizer
ADDED_TOKENS = ("<tool_call>", "</tool_call>")

# The Qwen2.5-VL chat template (as in the released checkpoints), extended with Qwen2.5's
# tool rendering: tools go into the system prompt, assistant tool calls become <tool_call> blocks.
CHAT_TEMPLATE = """{% set image_count = namespace(value=0) %}\
{% if tools %}<|im_start|>system
{% if messages[0]['role'] == 'system' %}{% if messages[0]['content'] is string %}{{ messages[0]['content'] }}\
{% else %}{% for c in messages[0]['content'] %}{% if 'text' in c %}{{ c['text'] }}{% endif %}{% endfor %}{% endif %}\
{% else %}You are a helpful assistant.{% endif %}{{ '\\n\\n' }}# Tools

You may call one or more functions to assist with the user query.

You are provided with function signatures within <tools></tools> XML tags:
<tools>{% for tool in tools %}{{ '\\n' }}{{ tool | tojson }}{% endfor %}{{ '\\n' }}</tools>

For each function call, return a json object with function name and arguments within <tool_call></tool_call> XML tags:
<tool_call>
{"name": <function-name>, "arguments": <args-json-object>}
</tool_call><|im_end|>
{% endif %}\
{% for message in messages %}\
{% if loop.first and message['role'] != 'system' and not tools %}<|im_start|>system
You are a helpful assistant.<|im_end|>
{% endif %}\
{% if not (message['role'] == 'system' and tools) %}<|im_start|>{{ message['role'] }}
{% if message['content'] is string %}{{ message['content'] }}\
{% elif message['content'] is not none %}{% for content in message['content'] %}\
{% if content['type'] == 'image' or 'image' in content or 'image_url' in content %}\
{% set image_count.value = image_count.value + 1 %}{% if add_vision_id %}Picture {{ image_count.value }}: {% endif %}\
<|vision_start|><|image_pad|><|vision_end|>\
{% elif 'text' in content %}{{ content['text'] }}{% endif %}\
{% endfor %}{% endif %}\
{% if message['tool_calls'] %}{% for tool_call in message['tool_calls'] %}\
{% if tool_call['function'] is defined %}{% set tool_call = tool_call['function'] %}{% endif %}{{ '\\n' }}<tool_call>
{"name": "{{ tool_call['name'] }}", "arguments": \
{% if tool_call['arguments'] is string %}{{ tool_call['arguments'] }}\
{% else %}{{ tool_call['arguments'] | tojson }}{% endif %}}
</tool_call>{% endfor %}{% endif %}<|im_end|>
{% endif %}\
{% endfor %}\
{% if add_generation_prompt %}<|im_start|>assistant
{% endif %}"""

_WORDS = (
    "valid invalid success failure intermediate impossible_to_succeed not_yet_succeeded "
    "Thought Action Status Rationale Score Intent Step click long_press swipe type key wait "
    "system_button open terminate coordinate coordinate2 text time button status Back Home Menu "
    "Enter mobile_use name arguments action screen task progress user query candidate option "
    "answer letter group merge rank the a an of to and in on is it for with you this that"
)


def _corpus() -> list[str]:
    """Text to train the BPE merges on: the m2 prompts, tool calls and the judge's words."""
    lines: list[str] = []
    prompts = Path(__file__).resolve().parent.parent / "prompts"
    for p in sorted(prompts.glob("*.txt")):
        lines.extend(p.read_text(encoding="utf-8").splitlines())
    words = _WORDS.split()
    for i in range(40):  # repetition makes the answer words single tokens
        lines.append(" ".join(words))
        lines.extend(["valid", "invalid", "success", "failure", "intermediate", "A", "B", "C", "D"])
        lines.append('<tool_call>\n{"name": "mobile_use", "arguments": {"action": "click", '
                     f'"coordinate": [{i * 7}, {i * 13}]}}}}\n</tool_call>')
    return lines


def _tokenizer(vocab_size: int):
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers

    tok = Tokenizer(models.BPE(unk_token=None, byte_fallback=False))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=True)
    tok.decoder = decoders.ByteLevel()
    tok.post_processor = processors.ByteLevel(trim_offsets=False)
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        min_frequency=2,
        special_tokens=list(SPECIAL_TOKENS),
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tok.train_from_iterator(_corpus(), trainer=trainer)
    tok.add_tokens(list(ADDED_TOKENS))
    return tok


def build_tiny_qwen25vl(out_dir: str | Path, seed: int = 0, *, vocab_size: int = 1024) -> Path:
    """Write a tiny random Qwen2.5-VL checkpoint (model, tokenizer, image processor, chat
    template) to ``out_dir`` and return its path."""
    import torch
    from transformers import Qwen2_5_VLForConditionalGeneration, Qwen2VLImageProcessorPil

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    tokenizer = _hf_tokenizer(vocab_size)
    ids = {t: tokenizer.convert_tokens_to_ids(t) for t in SPECIAL_TOKENS}
    first = {w: tokenizer.encode(w, add_special_tokens=False)[0] for w in ("valid", "invalid")}
    if first["valid"] == first["invalid"]:  # pragma: no cover - guarded by the corpus
        raise RuntimeError("tiny tokenizer: 'valid' and 'invalid' share their first token")

    config = _tiny_config(len(tokenizer), ids)
    torch.manual_seed(seed)
    model = Qwen2_5_VLForConditionalGeneration(config)
    model.generation_config.eos_token_id = [ids["<|im_end|>"], ids["<|endoftext|>"]]
    model.generation_config.pad_token_id = ids["<|endoftext|>"]
    model.save_pretrained(out)
    tokenizer.save_pretrained(out)
    (out / "chat_template.json").write_text(json.dumps({"chat_template": CHAT_TEMPLATE}), encoding="utf-8")
    image_processor = Qwen2VLImageProcessorPil(
        patch_size=14, merge_size=2, temporal_patch_size=2,
        min_pixels=4 * 28 * 28, max_pixels=16384 * 28 * 28,
    )
    image_processor.save_pretrained(out)
    return out


def _hf_tokenizer(vocab_size: int):
    """The tiny BPE tokenizer as a ``transformers`` fast tokenizer with Qwen's special tokens
    and the chat template."""
    from transformers import PreTrainedTokenizerFast

    raw = _tokenizer(vocab_size)
    tokenizer = PreTrainedTokenizerFast(
        tokenizer_object=raw,
        eos_token="<|im_end|>",
        pad_token="<|endoftext|>",
        unk_token=None,
        bos_token=None,
        model_max_length=32768,
        padding_side="left",
        clean_up_tokenization_spaces=False,
        split_special_tokens=False,
        extra_special_tokens={"image_token": "<|image_pad|>", "video_token": "<|video_pad|>",
                              "vision_bos_token": "<|vision_start|>", "vision_eos_token": "<|vision_end|>"},
    )
    tokenizer.chat_template = CHAT_TEMPLATE
    return tokenizer


def _tiny_config(vocab_size: int, ids: dict[str, int]):
    """A Qwen2.5-VL configuration two layers deep (64 wide; a 32-wide vision tower) over
    ``vocab_size`` tokens, its special token ids from ``ids``."""
    from transformers import Qwen2_5_VLConfig

    head_dim = 16
    return Qwen2_5_VLConfig(
        text_config=dict(
            vocab_size=vocab_size,
            hidden_size=64,
            intermediate_size=128,
            num_hidden_layers=2,
            num_attention_heads=4,
            num_key_value_heads=2,
            head_dim=head_dim,
            max_position_embeddings=32768,
            rms_norm_eps=1e-6,
            rope_parameters={"rope_type": "default", "rope_theta": 1000000.0,
                             "mrope_section": [2, 3, 3]},  # sums to head_dim / 2
            bos_token_id=ids["<|endoftext|>"],
            eos_token_id=ids["<|im_end|>"],
            pad_token_id=ids["<|endoftext|>"],
            tie_word_embeddings=False,
        ),
        vision_config=dict(
            depth=2,
            hidden_size=32,
            intermediate_size=64,
            num_heads=2,
            in_channels=3,
            patch_size=14,
            spatial_merge_size=2,
            temporal_patch_size=2,
            window_size=112,
            out_hidden_size=64,
            fullatt_block_indexes=[1],
        ),
        image_token_id=ids["<|image_pad|>"],
        video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"],
        vision_end_token_id=ids["<|vision_end|>"],
        tie_word_embeddings=False,
    )


__all__ = ["CHAT_TEMPLATE", "SPECIAL_TOKENS", "build_tiny_qwen25vl"]
