"""TRL's SFT and DPO trainers each train one step on the tiny Qwen2.5-VL from exported files."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from click.testing import CliRunner

from m2.cli import cli
from tests.optional import requires

pytestmark = requires("torch", "transformers", "peft", "trl", extra="train")

MAX_PIXELS = 64 * 28 * 28  # small images keep the CPU step short; export and processor agree on it


@pytest.fixture(scope="module")
def tiny(tiny_qwen):
    return tiny_qwen


def processor(model_dir: Path):
    from transformers import AutoImageProcessor, AutoTokenizer

    from m2agents.hf_backend import chat_template, processor_class

    tok = AutoTokenizer.from_pretrained(model_dir)
    images = AutoImageProcessor.from_pretrained(model_dir,
                                                size={"shortest_edge": 4 * 28 * 28, "longest_edge": MAX_PIXELS})
    return processor_class()(image_processor=images, tokenizer=tok, video_processor=None,
                              chat_template=chat_template(model_dir, tok))


def load(export_dir: Path, n: int):
    """As docs/DATASETS.md says: load the JSON lines, make image paths absolute, decode them."""
    from datasets import Image, List, load_dataset

    ds = load_dataset("json", data_files=str(export_dir / "data.jsonl"), split="train")
    ds = ds.map(lambda r: {"images": [str(export_dir / p) for p in r["images"]]})
    return ds.cast_column("images", List(Image())).select(range(min(n, len(ds))))


def export(mined, fmt, out):
    r = CliRunner().invoke(cli, ["export", fmt, str(out), "--store", str(mined), "--max-pixels", str(MAX_PIXELS)])
    assert r.exit_code == 0, r.output
    return out


def common_args():
    return dict(max_steps=1, per_device_train_batch_size=2, use_cpu=True, report_to=[], save_strategy="no",
                logging_steps=1, max_length=None, seed=0)


def lora():
    from peft import LoraConfig

    return LoraConfig(r=4, lora_alpha=8, target_modules=["q_proj", "v_proj"])


def lora_weights(model):
    return {k: v.detach().clone() for k, v in model.named_parameters() if "lora_B" in k}


def test_trl_sft_trains_one_step(mined, tiny, tmp_path):
    from transformers import Qwen2_5_VLForConditionalGeneration
    from trl import SFTConfig, SFTTrainer

    ds = load(export(mined, "trl-sft", tmp_path / "sft"), 2)
    model = Qwen2_5_VLForConditionalGeneration.from_pretrained(tiny)
    trainer = SFTTrainer(model=model, args=SFTConfig(output_dir=str(tmp_path / "run"), **common_args()),
                         train_dataset=ds, processing_class=processor(tiny), peft_config=lora())
    before = lora_weights(trainer.model)
    out = trainer.train()
    assert out.global_step == 1 and math.isfinite(out.training_loss) and out.training_loss > 0
    after = lora_weights(trainer.model)
    assert any(not (before[k] == after[k]).all() for k in before), "the step changed no LoRA weight"


@pytest.mark.slow  # about 5 s: TRL's DPO trainer; the SFT one stays in the fast tier
def test_trl_dpo_trains_one_step(mined, tiny, tmp_path):
    from transformers import Qwen2_5_VLForConditionalGeneration
    from trl import DPOConfig, DPOTrainer

    ds = load(export(mined, "trl-dpo", tmp_path / "dpo"), 2)
    model = Qwen2_5_VLForConditionalGeneration.from_pretrained(tiny)
    trainer = DPOTrainer(model=model, args=DPOConfig(output_dir=str(tmp_path / "run"), **common_args()),
                         train_dataset=ds, processing_class=processor(tiny), peft_config=lora())
    before = lora_weights(trainer.model)
    out = trainer.train()
    assert out.global_step == 1 and math.isfinite(out.training_loss)
    assert out.training_loss == pytest.approx(math.log(2), abs=1e-3)  # policy == reference at step 0
    after = lora_weights(trainer.model)
    assert any(not (before[k] == after[k]).all() for k in before), "the step changed no LoRA weight"
