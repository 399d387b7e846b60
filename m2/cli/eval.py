"""``m2 eval steps | run | quality``: step-level evaluation and data quality."""

from __future__ import annotations

from pathlib import Path

import click

from evaluation import mining as mining_quality
from evaluation import steps as step_metrics
from m2.cli._common import UserError, echo_json, store_option
from m2.cli._reading import open_for_reading
from miner import config as mconfig


@click.group("eval")
def eval_() -> None:
    """Evaluate agents step by step, and measure the mined data against the ground truth."""


@eval_.command("steps")
@click.argument("predictions", type=click.Path(dir_okay=False))
@click.argument("gold", type=click.Path(dir_okay=False))
@click.option("--rules", type=click.Choice(["androidcontrol", "aitw", "aitz"]), default="androidcontrol",
              show_default=True, help="Which published matching rules to apply.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def steps(predictions: str, gold: str, rules: str, as_json: bool) -> None:
    """Action-type accuracy (TP), step success rate (SR) and episode success of PREDICTIONS
    (JSONL: id, step, action or output) against GOLD (an 'm2 export jsonl' or
    'm2 export androidcontrol' file)."""
    report = step_metrics.evaluate(predictions, gold, rules)
    if as_json:
        echo_json(report.to_dict())
    else:
        click.echo(step_metrics.format_report(report))


@eval_.command("run")
@click.option("--backend", type=click.Choice(["offline", "config"]), default="offline", show_default=True,
              help="offline: the offline InferAgent; config: the InferAgent of --config.")
@click.option("--config", "config_file", type=click.Path(dir_okay=False), default=None,
              help="Mining config TOML whose first [[agents.infer]] is asked.")
@click.option("--data", "data_dir", required=True, type=click.Path(file_okay=False),
              help="An 'm2 export jsonl' directory.")
@click.option("--split", default=None, help="Which split file of the export [test if present, else data].")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False),
              help="Where to write the predictions (JSONL).")
def run(backend: str, config_file: str | None, data_dir: str, split: str | None, out: str) -> None:
    """Predict every step of an exported split with an agent backend (its top proposal)."""
    data = Path(data_dir)
    if not data.is_dir():
        raise UserError(f"{data} is not a directory; export one with 'm2 export jsonl {data}'")
    if split is None:
        split = "test" if (data / "test.jsonl").is_file() else "data"
    f = data / f"{split}.jsonl"
    if not f.is_file():
        have = ", ".join(sorted(p.stem for p in data.glob("*.jsonl"))) or "none"
        raise UserError(f"{data} has no split {split!r} ({f.name}); splits there: {have}")
    if backend == "config" and not config_file:
        raise UserError("--backend config needs --config FILE")
    try:
        cfg = mconfig.load(config_file)  # no file: the defaults
        agents = mconfig.build_agents(cfg)
    except ValueError as err:  # a bad value a backend refuses (a ConfigError says the same)
        raise UserError(str(err)) from None
    agent = agents.infer[0][0]
    try:
        n = step_metrics.predict(agent, f, out)
    except FileNotFoundError as err:
        raise UserError(f"{err.filename} is missing; the export directory is incomplete (export it again)") from None
    click.echo(f"{n} predictions by {getattr(agent, 'name', backend)} for {f} written to {out}")


@eval_.command("quality")
@store_option
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def quality(store_dir: str, as_json: bool) -> None:
    """Mining success ratio, data quality (ground-truth check of replayed success
    trajectories) and reproducibility (same final screen), per app and task length."""
    with open_for_reading(store_dir) as store:
        report = mining_quality.measure(store)
    if as_json:
        echo_json(report.to_dict())
    elif not report.groups:
        click.echo("no trees yet; 'm2 mine' mines some")
    else:
        click.echo(mining_quality.format_report(report))
