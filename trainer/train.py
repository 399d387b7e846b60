"""LoRA training of the InferAgent (SFT, DPO) and the JudgeAgent (process model) with TRL + peft.

Defaults are the paper's (appendix A.6): LoRA r=32, alpha=64, learning rate 3e-5, 2 epochs,
on the language model's linear modules (``model.language_model.layers.N`` q/k/v/o and
gate/up/down projections — not the vision tower).  bf16 on a GPU, fp32 on the CPU.  The
datasets are the exports of :mod:`dataset.export` (``trl-sft``, ``trl-dpo``, ``judge``),
built from the log or passed in as an export directory.  Checkpoints go to
``OUT/checkpoints`` (``resume=True`` continues from the latest); the adapter is saved in
``OUT`` itself, so ``[agents.infer] backend = "transformers" model_dir = BASE adapter = OUT``
loads it.  Several GPUs: ``accelerate launch -m m2 train ...`` or ``torchrun`` (docs/TRAINING.md).

Each run is a :class:`trainer.events.TrainingRun` in the stream ``loop`` (or the loop's own).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

from dataset import ExportOptions
from dataset.export import export
from dataset.formats.prompting import IMAGE_TAG
from m2agents.hf_backend import chat_template, processor_class
from m2core.errors import UsageError
from m2store.projections import refresh
from trainer.events import TrainingRun

KINDS = {"sft": "trl-sft", "dpo": "trl-dpo", "judge": "judge"}
LANGUAGE_LINEAR = (r".*language_model\.layers\.\d+\."
                   r"(self_attn\.(q_proj|k_proj|v_proj|o_proj)|mlp\.(gate_proj|up_proj|down_proj))")


class TrainError(UsageError):
    """A training request the user must change; one line."""


@dataclass
class Hyper:
    r: int = 32
    alpha: int = 64
    dropout: float = 0.05
    lr: float = 3e-5
    epochs: float = 2.0
    batch_size: int = 1
    grad_accum: int = 1
    max_steps: int | None = None
    target_modules: str | list[str] = LANGUAGE_LINEAR
    save_steps: int = 200
    seed: int = 0
    min_pixels: int | None = None
    max_pixels: int | None = None
    beta: float = 0.1  # DPO

    def to_dict(self) -> dict[str, Any]:
        """The hyperparameters as a dict."""
        return asdict(self)


def fingerprint(export_dir: Path) -> dict[str, Any]:
    """sha256 over the exported files (relative path and bytes, in path order)."""
    h = hashlib.sha256()
    n = size = 0
    for p in sorted(q for q in export_dir.rglob("*") if q.is_file()):
        rel = p.relative_to(export_dir).as_posix()
        data = p.read_bytes()
        h.update(rel.encode() + b"\x00" + hashlib.sha256(data).digest())
        n += 1
        size += len(data)
    return {"sha256": h.hexdigest(), "files": n, "bytes": size, "dir": str(export_dir)}


def export_for(kind: str, store, out: Path, *, trees: Sequence[str] = (), hyper: Hyper = Hyper(),
               include_simulated: bool = False) -> Path:
    """Export the store's trajectories in the format ``kind`` trains on into ``out``; return it."""
    refresh(store)  # the trajectories view reads the projection tables
    opts = ExportOptions(trees=tuple(trees), min_pixels=hyper.min_pixels, max_pixels=hyper.max_pixels, force=True,
                         include_simulated=include_simulated)
    export(store, KINDS[kind], out, opts)
    return out


def _records(kind: str, export_dir: Path) -> Path:
    """The training file of an export; the judge export (ms-swift layout) is adapted to TRL's
    conversational layout (content parts) here."""
    if kind == "sft" or kind == "dpo":
        f = export_dir / "data.jsonl"
        if not f.exists():
            f = export_dir / "train.jsonl"
        return f
    src = export_dir / "train.jsonl"
    if not src.exists():
        raise TrainError(f"{export_dir} has no train.jsonl (is it a judge export?)")
    dst = export_dir.parent / (export_dir.name + ".trl-judge.jsonl")

    with src.open() as fi, dst.open("w") as fo:
        for line in fi:
            r = json.loads(line)
            system, user, answer = (m["content"] for m in r["messages"])
            user = user.replace(IMAGE_TAG, "", 1)
            fo.write(json.dumps({"id": r["id"], "images": r["images"], "messages": [
                {"role": "system", "content": [{"type": "text", "text": system}]},
                {"role": "user", "content": [{"type": "image"}, {"type": "text", "text": user}]},
                {"role": "assistant", "content": [{"type": "text", "text": answer}]}]}) + "\n")
    return dst


def load_dataset_of(kind: str, export_dir: Path):
    """The exported ``kind`` records as a Hugging Face dataset with their images loaded."""
    from datasets import Image, List, load_dataset

    f = _records(kind, export_dir)
    if not f.exists() or f.stat().st_size == 0:
        raise TrainError(f"no {kind} training records in {export_dir}: mine successful trajectories first")
    ds = load_dataset("json", data_files=str(f), split="train")
    ds = ds.map(lambda r: {"images": [str(export_dir / p) for p in r["images"]]})
    return ds.cast_column("images", List(Image()))


def processor_for(base: Path, hyper: Hyper):
    """The processor of the model at ``base`` (its tokenizer, images sized by ``hyper``'s pixels)."""
    from transformers import AutoImageProcessor, AutoTokenizer


    tok = AutoTokenizer.from_pretrained(base)
    kw = {}
    if hyper.max_pixels or hyper.min_pixels:
        kw["size"] = {"shortest_edge": hyper.min_pixels or 4 * 28 * 28, "longest_edge": hyper.max_pixels or 12845056}
    images = AutoImageProcessor.from_pretrained(base, **kw)

    class _Processor(processor_class()):
        """Saved with checkpoints as its tokenizer and image processor (there is no video processor)."""

        def save_pretrained(self, save_directory, *args, **kwargs):
            Path(save_directory).mkdir(parents=True, exist_ok=True)
            self.tokenizer.save_pretrained(save_directory)
            self.image_processor.save_pretrained(save_directory)
            return []

    return _Processor(image_processor=images, tokenizer=tok, video_processor=None,
                      chat_template=chat_template(base, tok))


def lora_config(hyper: Hyper):
    """The LoRA configuration of ``hyper`` (rank, alpha, dropout, target modules) for a causal LM."""
    from peft import LoraConfig

    return LoraConfig(r=hyper.r, lora_alpha=hyper.alpha, lora_dropout=hyper.dropout,
                      target_modules=hyper.target_modules, task_type="CAUSAL_LM")


@dataclass
class TrainResult:
    kind: str
    adapter: str
    global_step: int
    metrics: dict[str, Any] = field(default_factory=dict)
    data: dict[str, Any] = field(default_factory=dict)


def train(kind: str, base: str | Path, out: str | Path, *, store=None, data: str | Path | None = None,
          hyper: Hyper = Hyper(), resume: bool = False, trees: Sequence[str] = (), loop_id: str | None = None,
          stage: str | None = None, include_simulated: bool = False) -> TrainResult:
    """Train a LoRA adapter of ``kind`` (sft, dpo, judge) on ``base``; save it in ``out``
    (trees of the simulated backend are left out of the data unless ``include_simulated``)."""
    import torch
    from transformers import Qwen2_5_VLForConditionalGeneration

    if kind not in KINDS:
        raise TrainError(f"unknown training kind {kind!r}; choose sft, dpo or judge")
    base = Path(base)
    if not (base / "config.json").is_file():
        raise TrainError(f"--base {base}: not a model directory (no config.json)")
    out = Path(out)
    if (out / "adapter_config.json").exists() and not resume:
        raise TrainError(f"{out} already holds an adapter; pass --resume to continue or choose another --out")
    if data is None and store is None:
        raise TrainError("give the data: --store (exported here) or --data EXPORT_DIR")
    out.mkdir(parents=True, exist_ok=True)
    export_dir = Path(data) if data is not None else export_for(kind, store, out / f"data-{kind}", trees=trees,
                                                                hyper=hyper,
                                                                    include_simulated=include_simulated)
    if not export_dir.is_dir():
        raise TrainError(f"--data {export_dir} is not a directory")
    fp = fingerprint(export_dir)
    ds = load_dataset_of(kind, export_dir)
    gpu = torch.cuda.is_available()
    dtype = torch.bfloat16 if gpu else torch.float32
    model = Qwen2_5_VLForConditionalGeneration.from_pretrained(base, dtype=dtype)
    args = dict(output_dir=str(out / "checkpoints"), learning_rate=hyper.lr, num_train_epochs=hyper.epochs,
                per_device_train_batch_size=hyper.batch_size, gradient_accumulation_steps=hyper.grad_accum,
                max_steps=hyper.max_steps if hyper.max_steps else -1, bf16=gpu, use_cpu=not gpu, report_to=[],
                save_strategy="steps", save_steps=hyper.save_steps, save_total_limit=2, logging_steps=1,
                seed=hyper.seed, max_length=None)
    if kind == "dpo":
        from trl import DPOConfig, DPOTrainer

        trainer = DPOTrainer(model=model, args=DPOConfig(beta=hyper.beta, **args), train_dataset=ds,
                             processing_class=processor_for(base, hyper), peft_config=lora_config(hyper))
    else:
        from trl import SFTConfig, SFTTrainer

        trainer = SFTTrainer(model=model, args=SFTConfig(**args), train_dataset=ds,
                             processing_class=processor_for(base, hyper), peft_config=lora_config(hyper))
    ckpts = sorted((out / "checkpoints").glob("checkpoint-*"), key=lambda p: int(p.name.split("-")[-1]))
    result = trainer.train(resume_from_checkpoint=str(ckpts[-1]) if resume and ckpts else None)
    trainer.model.save_pretrained(str(out))
    metrics = {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in result.metrics.items()}
    metrics["training_loss"] = result.training_loss
    metrics["records"] = len(ds)
    if trainer.is_world_process_zero() and store is not None:
        stream = f"loop:{loop_id}" if loop_id else "loop"
        store.append(stream, store.stream_version(stream), [TrainingRun(
            kind=kind, base=str(base.resolve()), data=fp, hyper=hyper.to_dict(), metrics=metrics,
            output=str(out.resolve()), loop_id=loop_id, stage=stage)])
    return TrainResult(kind, str(out), result.global_step, metrics, fp)


__all__ = ["Hyper", "KINDS", "LANGUAGE_LINEAR", "TrainError", "TrainResult", "export_for", "fingerprint",
           "load_dataset_of", "lora_config", "processor_for", "train"]
