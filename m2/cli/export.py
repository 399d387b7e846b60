"""``m2 export FORMAT OUT``: datasets out of the log."""

from __future__ import annotations

from typing import Callable

import click

from dataset import ExportOptions, Split
from dataset.card import Quality
from dataset.export import export as run_export
from dataset.model import Trajectory
from evaluation import mining
from evaluation.recycling import check as recycling_check
from m2.cli._common import echo_json, store_option
from m2.cli._reading import open_for_reading
from m2store import Store
from viewer.cost import PriceTable, store_cost

_FORMATS = ("jsonl", "llamafactory", "swift", "trl-sft", "trl-dpo", "judge", "androidcontrol")


def _quality(store: Store) -> Callable[[list[Trajectory]], Quality]:
    """The dataset card's data quality: ``m2 eval quality`` over the trees the trajectories come
    from, and the recycled trajectories checked by the recycling rule (virtual-phone tasks)."""
    def measure(trajs: list[Trajectory]) -> Quality:
        o = mining.measure(store, sorted({t.tree_id for t in trajs})).overall
        checked = correct = 0
        states: dict[str, object] = {}
        for t in trajs:
            if t.source != "recycled":
                continue
            state = states.setdefault(t.tree_id, store.fold(t.tree_id))
            verdict = recycling_check(state, t.node_id, t.intent)
            if verdict is not None:
                checked += 1
                correct += verdict.correct
        return Quality(trees=o.trees, success_trees=o.success_trees, checked=o.checked, confirmed=o.confirmed,
                       reproduced=o.reproduced, recycled_checked=checked, recycled_correct=correct)

    return measure


def _cost(store: Store, prices: PriceTable) -> Callable[[list[str]], tuple[float, str]]:
    """What mining the trees cost, priced with the table (for the dataset card)."""
    return lambda tree_ids: (store_cost(store, prices, tree_ids).total.money, prices.currency)


@click.command("export")
@click.argument("fmt", metavar="FORMAT", type=click.Choice(_FORMATS))
@click.argument("out", type=click.Path(file_okay=False))
@store_option
@click.option("--trees", multiple=True,
              help="Only these trees (ids or unique prefixes; repeatable, or comma-separated).")
@click.option("--apps", multiple=True, help="Only trees of these apps (repeatable, or comma-separated).")
@click.option("--since", default=None, help="Only trajectories completed after this seq (an integer) or ISO timestamp.")
@click.option("--include-recycled", is_flag=True, help="Also the recycled trajectories (source = 'recycled').")
@click.option("--include-simulated", is_flag=True,
              help="Also trees mined with the simulated backend (agents that read ground truth; left out by default).")
@click.option("--split", "split_spec", default=None, help="Splits, e.g. train=0.9,test=0.1 (judge: 9:1 by default).")
@click.option("--split-by", type=click.Choice(["tree", "trajectory"]), default="tree", show_default=True,
              help="What a split keeps together.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the split (and the judge's sampling).")
@click.option("--link", is_flag=True, help="Hard-link screenshots from the store instead of copying them.")
@click.option("--no-terminate", is_flag=True, help="Do not close success trajectories with terminate(success).")
@click.option("--min-pixels", type=click.IntRange(1), default=None, help="The model's min_pixels [Qwen2.5-VL's].")
@click.option("--max-pixels", type=click.IntRange(1), default=None, help="The model's max_pixels [Qwen2.5-VL's].")
@click.option("--config", "config_file", type=click.Path(dir_okay=False), default=None,
              help="TOML file with a [prices] table: the dataset card says what an image cost ('m2 cost --help').")
@click.option("--no-quality", is_flag=True,
              help="Do not measure the data against ground truth for the dataset card (it replays every trajectory).")
@click.option("--force", is_flag=True, help="Replace OUT if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
def export(fmt, out, store_dir, trees, apps, since, include_recycled, include_simulated, split_spec, split_by, seed,
           link, no_terminate, min_pixels, max_pixels, config_file, no_quality, force, as_json) -> None:
    """Write the success trajectories as a dataset: FORMAT is one of jsonl, llamafactory,
    swift, trl-sft, trl-dpo, judge, androidcontrol (docs/DATASETS.md describes each)."""
    def many(values: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(v.strip() for vs in values for v in vs.split(",") if v.strip())

    opts = ExportOptions(trees=many(trees), apps=many(apps), since=since, include_recycled=include_recycled,
                         include_simulated=include_simulated,
                         split=Split.parse(split_spec), split_by=split_by, seed=seed, link=link,
                         terminate=not no_terminate, min_pixels=min_pixels, max_pixels=max_pixels, force=force)
    prices = PriceTable.load(config_file) if config_file else None
    with open_for_reading(store_dir) as store:
        report = run_export(store, fmt, out, opts, quality=None if no_quality else _quality(store),
                            cost=None if prices is None else _cost(store, prices))
    if as_json:
        echo_json(report.to_dict())
        return
    counts = ", ".join(f"{f}: {n}" for f, n in report.records.items()) or "no records"
    if report.empty:
        counts += f"; empty, not written: {', '.join(report.empty)}"
    click.echo(f"exported {report.trajectories} trajectories as {fmt} to {out} ({counts}); "
               f"store seq {report.last_seq} (pass --since {report.last_seq} next time for only newer data)")
