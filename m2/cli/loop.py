"""``m2 loop``: the progressive model-in-the-loop (docs/TRAINING.md)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from m2.cli._common import UserError, echo_json, store_option
from m2store import Store
from trainer.loop import Loop, LoopConfig, plot, results_json, table


@click.command("loop")
@click.option("--stages", default="warmup,basic,complex,recycled", show_default=True,
              help="Comma-separated stages, in order: warmup, basic, complex, recycled.")
@store_option
@click.option("--out", "out_dir", default="m2loop", show_default=True, type=click.Path(file_okay=False),
              help="Where scorers, adapters, the feature cache and the plot go.")
@click.option("--loop-id", default="default", show_default=True, help="The loop's id (its stream is loop:<id>).")
@click.option("--tasks-per-stage", type=click.IntRange(1), default=8, show_default=True)
@click.option("--iterations", type=click.IntRange(1), default=20, show_default=True, help="MCTS iterations per tree.")
@click.option("--k", type=click.IntRange(1), default=4, show_default=True, help="Candidates per expansion.")
@click.option("--max-depth", type=click.IntRange(1), default=15, show_default=True)
@click.option("--heldout", type=click.IntRange(1), default=6, show_default=True, help="Held-out template tasks.")
@click.option("--heldout-min-length", type=click.IntRange(0), default=9, show_default=True,
              help="Held-out tasks have reference solutions of at least this many steps.")
@click.option("--warmup-templates", type=click.IntRange(1), default=16, show_default=True,
              help="Templates (disjoint from the held-out ones) whose reference solutions train the warm-up model.")
@click.option("--heldout-seeds", type=click.IntRange(1), default=1, show_default=True,
              help="Instances (seeds) of each held-out template.")
@click.option("--heldout-apps", default="maps", show_default=True,
              help="Comma-separated apps whose templates the warm-up never sees; evaluated as their own group "
                   "('' for none).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--train-models", "base", default=None, type=click.Path(file_okay=False),
              help="Also train LoRA adapters (SFT + judge) on this base model directory each stage.")
@click.option("--lora-max-steps", type=click.IntRange(1), default=None, help="Cap LoRA training steps (smoke runs).")
@click.option("--json", "as_json", is_flag=True, help="Print the per-stage results as JSON.")
def loop(stages, store_dir, out_dir, loop_id, tasks_per_stage, iterations, k, max_depth, heldout, heldout_min_length,
         warmup_templates, heldout_seeds, heldout_apps, seed, base, lora_max_steps, as_json) -> None:
    """Run the stages: generate intents, mine, retrain on all mined data, evaluate on held-out
    virtual-phone tasks.  Rerunning the same command after an interruption resumes it."""
    if base is not None and not (Path(base) / "config.json").is_file():
        raise UserError(f"--train-models {base}: not a model directory (no config.json)")
    cfg = LoopConfig(stages=tuple(s.strip() for s in stages.split(",") if s.strip()),
                     tasks_per_stage=tasks_per_stage, iterations=iterations, k=k, max_depth=max_depth,
                     heldout=heldout, heldout_min_length=heldout_min_length, warmup_templates=warmup_templates,
                     heldout_seeds=heldout_seeds,
                     heldout_apps=tuple(a.strip() for a in heldout_apps.split(",") if a.strip()),
                     seed=seed, train_models=str(Path(base).resolve()) if base else None,
                     lora_max_steps=lora_max_steps)
    with Store.open(store_dir, create=True) as store:
        results = Loop(store, out_dir, cfg, loop_id=loop_id,
                       log=lambda m: click.echo(m, err=as_json)).run()
    png = plot(results, Path(out_dir) / "loop.png")
    if as_json:
        echo_json(json.loads(results_json(results)))
        return
    click.echo(table(results))
    click.echo(f"plot: {png}")
