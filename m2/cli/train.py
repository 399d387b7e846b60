"""``m2 train sft|dpo|judge``: LoRA adapters with TRL + peft (docs/TRAINING.md)."""

from __future__ import annotations

import click

from m2.cli._common import UserError, echo_json, store_option
from m2core.errors import M2Error
from m2store import Store
from trainer.train import LANGUAGE_LINEAR, Hyper
from trainer.train import train as run


@click.command("train")
@click.argument("kind", type=click.Choice(["sft", "dpo", "judge"]))
@click.option("--base", required=True, type=click.Path(file_okay=False), help="Base model directory (Qwen2.5-VL).")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Adapter directory (checkpoints inside).")
@store_option
@click.option("--data", default=None, type=click.Path(file_okay=False),
              help="An export directory (m2 export trl-sft|trl-dpo|judge) instead of exporting from the store.")
@click.option("--resume", is_flag=True, help="Continue from the latest checkpoint in OUT/checkpoints.")
@click.option("--r", "rank", type=click.IntRange(1), default=32, show_default=True, help="LoRA rank.")
@click.option("--alpha", type=click.IntRange(1), default=64, show_default=True, help="LoRA alpha.")
@click.option("--lr", type=float, default=3e-5, show_default=True, help="Learning rate.")
@click.option("--epochs", type=float, default=2.0, show_default=True)
@click.option("--max-steps", type=click.IntRange(1), default=None, help="Stop after this many steps.")
@click.option("--batch-size", type=click.IntRange(1), default=1, show_default=True)
@click.option("--grad-accum", type=click.IntRange(1), default=1, show_default=True)
@click.option("--target-modules", default=None,
              help="A regex or comma-separated module names [the language model's q/k/v/o/gate/up/down projections].")
@click.option("--max-pixels", type=click.IntRange(1), default=None, help="Image size limit (export and processor).")
@click.option("--save-steps", type=click.IntRange(1), default=200, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--include-simulated", is_flag=True,
              help="Also train on trees of the simulated backend (agents that read ground truth; left out by default).")
@click.option("--json", "as_json", is_flag=True)
def train(kind, base, out, store_dir, data, resume, rank, alpha, lr, epochs, max_steps, batch_size, grad_accum,
          target_modules, max_pixels, save_steps, seed, include_simulated, as_json) -> None:
    """Train a LoRA adapter: sft / dpo (the InferAgent) or judge (the process model)."""
    if lr <= 0 or epochs <= 0:
        raise UserError("--lr and --epochs must be positive")
    targets = LANGUAGE_LINEAR
    if target_modules:
        targets = [t.strip() for t in target_modules.split(",")] if "," in target_modules else target_modules
    hyper = Hyper(r=rank, alpha=alpha, lr=lr, epochs=epochs, max_steps=max_steps, batch_size=batch_size,
                  grad_accum=grad_accum, target_modules=targets, max_pixels=max_pixels, save_steps=save_steps,
                  seed=seed)
    try:
        with Store.open(store_dir, create=True) as store:
            res = run(kind, base, out, store=store, data=data, hyper=hyper, resume=resume,
                      include_simulated=include_simulated)
    except ValueError as err:  # peft: target modules that match nothing (an M2Error: the group prints it)
        if not isinstance(err, M2Error) and ("target modules" in str(err).lower() or "target_modules" in str(err)):
            raise UserError(f"--target-modules: {str(err).splitlines()[0]}") from None
        raise
    if as_json:
        echo_json({"adapter": res.adapter, "global_step": res.global_step, "metrics": res.metrics, "data": res.data})
        return
    click.echo(f"trained {kind} adapter in {res.adapter}: {res.global_step} steps, "
               f"loss {res.metrics.get('training_loss', float('nan')):.4f}, data sha256 {res.data['sha256'][:12]}")
