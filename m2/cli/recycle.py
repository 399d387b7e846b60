"""``m2 recycle``: intent recycling over finished trees (docs/RECYCLING.md)."""

from __future__ import annotations

import sys

import click

from evaluation.diversity import intent_sets, tsne_plot
from m2.cli._common import UserError, echo_json, format_table, store_option
from m2store import Store
from m2store.projections import refresh
from recycler.recycle import RecycleConfig, Recycler


@click.command()
@click.argument("tree_ids", nargs=-1)
@click.option("--all", "all_trees", is_flag=True, help="Every finished tree of the store.")
@store_option
@click.option("--min-score", type=float, default=None,
              help="Filter threshold, 0..1: a path scoring below it is not recycled [0.5].")
@click.option("--config", "config_file", type=click.Path(dir_okay=False), default=None,
              help="TOML file with a [recycle] section: min_score, filter / describer / judge backends.")
@click.option("--diversity-plot", "plot", type=click.Path(dir_okay=False), default=None,
              help="Also write a t-SNE picture (PNG) of the original and recycled intents of these trees.")
@click.option("--include-simulated", is_flag=True,
              help="Also trees mined with the simulated backend (agents that read ground truth; skipped by default).")
@click.option("--json", "as_json", is_flag=True, help="The summary as JSON.")
def recycle(tree_ids, all_trees, store_dir, min_score, config_file, plot, include_simulated, as_json):
    """Recycle intents from finished trees: filter each candidate path, describe it as a new
    intent, keep it if the JudgeAgent verifies it.  Idempotent: a rerun recycles nothing twice."""
    if bool(tree_ids) == all_trees:
        raise UserError("give tree ids (or unique prefixes) or --all, not both and not neither")
    if min_score is not None and not 0.0 <= min_score <= 1.0:
        raise UserError(f"--min-score must be between 0 and 1, not {min_score}")
    if config_file:  # --min-score (None: not given) over the file's min_score over the default
        cfg = RecycleConfig.load(config_file, min_score=min_score)
    elif min_score is not None:
        cfg = RecycleConfig(min_score=min_score)
    else:
        cfg = RecycleConfig()
    with Store.open(store_dir, create=False) as store:
        recycler = Recycler(store, cfg, include_simulated=include_simulated)
        ids = recycler.trees(None if all_trees else tree_ids)
        if not ids:
            raise UserError(f"no trees to recycle in {store.root}; mine some with 'm2 mine' (trees of the "
                            "simulated backend need --include-simulated)")
        with click.progressbar(length=len(ids), label="recycling", file=sys.stderr,
                               item_show_func=lambda s: s) as bar:
            def progress(tid, summary):
                bar.update(1, f"{tid}: {summary.recycled} recycled so far")

            summary = recycler.run(ids, progress=progress)
        diversity = None
        if plot:
            refresh(store)
            try:
                diversity = tsne_plot(intent_sets(store, ids), plot, seed=cfg.seed)
            except ValueError as err:
                raise UserError(f"--diversity-plot: {err}") from None
    out = summary.to_dict()
    if diversity is not None:
        out["diversity"] = {**diversity.to_dict(), "plot": plot}
    if as_json:
        echo_json(out)
        return
    rows = [("trees", out["trees"]), ("  not finished (skipped)", out["unfinished"]),
            ("candidate paths considered", out["candidates"]),
            ("  considered by an earlier run", out["already_considered"]),
            ("paths skipped" + (" (" + ", ".join(f"{k} {v}" for k, v in sorted(out["skipped"].items())) + ")"
                                if out["skipped"] else ""), sum(out["skipped"].values())),
            ("filtered out", out["filtered_out"]), ("intents generated", out["generated"]),
            ("verified = recycled", out["recycled"]),
            ("rejected" + (" (" + ", ".join(f"{k} {v}" for k, v in sorted(out["rejected_by_reason"].items())) + ")"
                           if out["rejected"] else ""), out["rejected"])]
    click.echo(format_table(["", "count"], rows, max_width=90))
    if diversity is not None:
        click.echo(f"\nintent dispersion (mean pairwise cosine distance): {diversity.dispersion_original:.3f} for "
                   f"{diversity.original} original intents, {diversity.dispersion_all:.3f} with "
                   f"{diversity.recycled} recycled; t-SNE picture: {plot}")
    click.echo(f"\n{out['recycled']} trajectories recycled from {out['trees']} trees in {out['wall_s']:.1f} s; "
               "see them with: m2 sql \"SELECT * FROM trajectories WHERE source = 'recycled'\"")
