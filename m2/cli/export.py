"""``m2 export FORMAT OUT``: datasets out of the log."""

from __future__ import annotations

import click

from dataset import ExportOptions, Split
from dataset.export import export as run_export
from m2.cli._common import echo_json, store_option
from m2.cli._reading import open_for_reading

_FORMATS = ("jsonl", "llamafactory", "swift", "trl-sft", "trl-dpo", "judge", "androidcontrol")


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
@click.option("--force", is_flag=True, help="Replace OUT if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
def export(fmt, out, store_dir, trees, apps, since, include_recycled, include_simulated, split_spec, split_by, seed,
           link, no_terminate, min_pixels, max_pixels, force, as_json) -> None:
    """Write the success trajectories as a dataset: FORMAT is one of jsonl, llamafactory,
    swift, trl-sft, trl-dpo, judge, androidcontrol (docs/DATASETS.md describes each)."""
    def many(values: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(v.strip() for vs in values for v in vs.split(",") if v.strip())

    opts = ExportOptions(trees=many(trees), apps=many(apps), since=since, include_recycled=include_recycled,
                         include_simulated=include_simulated,
                         split=Split.parse(split_spec), split_by=split_by, seed=seed, link=link,
                         terminate=not no_terminate, min_pixels=min_pixels, max_pixels=max_pixels, force=force)
    with open_for_reading(store_dir) as store:
        report = run_export(store, fmt, out, opts)
    if as_json:
        echo_json(report.to_dict())
        return
    counts = ", ".join(f"{f}: {n}" for f, n in report.records.items()) or "no records"
    if report.empty:
        counts += f"; empty, not written: {', '.join(report.empty)}"
    click.echo(f"exported {report.trajectories} trajectories as {fmt} to {out} ({counts}); "
               f"store seq {report.last_seq} (pass --since {report.last_seq} next time for only newer data)")
