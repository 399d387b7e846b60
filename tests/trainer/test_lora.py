"""LoRA training (TRL + peft) on the tiny Qwen2.5-VL, on the CPU, from data exported out of a
mined store; the saved adapter reloaded gives the trained model's logits."""

from __future__ import annotations

import math

import pytest
from click.testing import CliRunner

from m2.cli import cli
from tests.optional import requires

pytestmark = requires("torch", "transformers", "peft", "trl", extra="train")

MAX_PIXELS = 64 * 28 * 28


def logits(model, processor):
    import torch

    batch = processor(text=["Thought: tap the Wi-Fi switch"], return_tensors="pt")
    with torch.no_grad():
        return model(**batch).logits


def hyper(**kw):
    from trainer.train import Hyper

    return Hyper(**{"r": 4, "alpha": 8, "lr": 5e-3, "max_steps": 2, "max_pixels": MAX_PIXELS, **kw})


@pytest.mark.parametrize("kind", ["sft", pytest.param("dpo", marks=pytest.mark.slow), "judge"])  # DPO: the slowest step
def test_lora_step_and_reload(kind, mined, tiny, tmp_path):
    from peft import PeftModel
    from transformers import Qwen2_5_VLForConditionalGeneration

    from m2store import Store
    from trainer.train import processor_for, train

    with Store.open(mined) as store:
        res = train(kind, tiny, tmp_path / "adapter", store=store, hyper=hyper())
        runs = [e.payload for e in store.events("loop") if e.type == "training_run"]
    assert res.global_step == 2 and math.isfinite(res.metrics["training_loss"])
    run = runs[-1]
    assert run["kind"] == kind and run["data"]["sha256"] == res.data["sha256"] and run["output"].endswith("adapter")
    assert run["hyper"]["r"] == 4 and run["hyper"]["lr"] == 5e-3

    proc = processor_for(tiny, hyper())
    base = Qwen2_5_VLForConditionalGeneration.from_pretrained(tiny).eval()
    before = logits(base, proc)
    reloaded = PeftModel.from_pretrained(Qwen2_5_VLForConditionalGeneration.from_pretrained(tiny),
                                         tmp_path / "adapter").eval()
    names = [n for n, _ in reloaded.named_parameters() if "lora_A" in n]
    assert names and all("language_model.layers" in n for n in names)
    assert not any("visual" in n for n in names)  # not the vision tower
    assert {n.split(".")[-4] for n in names} == {"q_proj", "k_proj", "v_proj", "o_proj",
                                                  "gate_proj", "up_proj", "down_proj"}
    after = logits(reloaded, proc)
    assert not (after == before).all(), "the adapter changed nothing"
    # the same adapter loaded twice (and through the transformers backend's loader) agrees exactly
    from m2agents.hf_backend import QwenModel

    backend = QwenModel(str(tiny), adapter=str(tmp_path / "adapter"))
    assert (logits(backend.model, proc) == after).all()


def test_resume_continues_from_checkpoint(mined, tiny, tmp_path):
    from m2store import Store
    from trainer.train import train

    with Store.open(mined) as store:
        train("sft", tiny, tmp_path / "a", store=store, hyper=hyper(max_steps=1, save_steps=1))
        res = train("sft", tiny, tmp_path / "a", store=store, hyper=hyper(max_steps=2, save_steps=1), resume=True)
    assert res.global_step == 2
    assert (tmp_path / "a" / "checkpoints" / "checkpoint-1").is_dir()


def test_cli_train_from_export_dir_and_errors(mined, tiny, tmp_path):
    r = CliRunner().invoke(cli, ["export", "trl-sft", str(tmp_path / "exp"), "--store", str(mined),
                                 "--max-pixels", str(MAX_PIXELS)])
    assert r.exit_code == 0, r.output
    args = ["train", "sft", "--base", str(tiny), "--out", str(tmp_path / "out"), "--store", str(tmp_path / "s"),
            "--data", str(tmp_path / "exp"), "--max-steps", "1", "--r", "4", "--alpha", "8",
            "--max-pixels", str(MAX_PIXELS)]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert "trained sft adapter" in r.output and (tmp_path / "out" / "adapter_config.json").exists()
    r = CliRunner().invoke(cli, args)  # the adapter exists: one clear line
    assert r.exit_code == 1 and "already holds an adapter" in r.output
    r = CliRunner().invoke(cli, ["train", "sft", "--base", str(tmp_path), "--out", str(tmp_path / "o2")])
    assert r.exit_code == 1 and "not a model directory" in r.output
