"""The search, measured with simulated agents of known quality (the paper's figure 5, extended).

    python bench/bench_search.py                       # efficiency table + plot (docs/)
    python bench/bench_search.py --sweep               # also the K / c / initial-value sweep
    python bench/bench_search.py --widening            # also progressive widening at equal calls
    python bench/bench_search.py --tasks 4 --quick     # a smoke run, writes nothing

Every tree runs the real search (``miner.search``, ``miner.session.MiningSession``) on the
real virtual phone with the ``simulated`` agents (``miner.agents.simulated``: hit rate,
duplicates, ranking accuracy, judge precision/recall and process-reward separation set by
parameters).  Only the event log is kept in memory (the DuckDB store is measured in
bench_store.py), and the phone paints no screenshots (the simulated agents read none).
A trajectory counts as **mined** when the search stopped on a node the JudgeAgent called
success *and* the phone's ground truth confirms it; model calls and environment steps are
what the tree spent until it stopped (false successes and spent budgets included).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import random
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import DOC, command_line, write_section  # noqa: E402
from m2store import Store  # noqa: E402
from m2store.blobs import sha256  # noqa: E402
from miner import config as mconfig  # noqa: E402
from miner.actions import action_from_json  # noqa: E402
from miner.agents.simulated import Quality  # noqa: E402
from miner.phone import SolutionError, instantiate, list_templates  # noqa: E402
from miner.search import SearchConfig  # noqa: E402
from miner.session import MiningSession  # noqa: E402

VARIANTS = ("vanilla", "orchestra", "judge", "m2")
PLOT = DOC.parent / "search_efficiency.png"


class MemoryBlobs:
    def __init__(self) -> None:
        self._data: dict[str, bytes] = {}
        self.seconds = 0.0

    def put(self, data: bytes) -> str:
        digest = sha256(data)
        self._data.setdefault(digest, data)
        return digest

    def get(self, digest: str) -> bytes:
        return self._data[digest]


class MemoryLog:
    """What MiningSession needs of a store, in memory: sequence numbers and blobs."""

    def __init__(self) -> None:
        self.blobs = MemoryBlobs()
        self.store_seconds = 0.0
        self._seq = 1

    def append(self, stream_id, expected_version, events, run_id=None):
        first = self._seq
        self._seq += len(events)
        return SimpleNamespace(first_seq=first)


def tasks_of_length(length: int, n: int, seeds: int = 24) -> tuple[list, str]:
    """n instances (template + seed) whose reference solution has ``length`` steps, spread
    round-robin over templates; widened to length +- 1 when fewer than 4 templates have it."""
    by: dict[str, list] = defaultdict(list)
    for t in list_templates():
        for s in range(seeds):
            try:
                task = instantiate(t.id, seed=s)
            except SolutionError:  # a seed whose reference solution breaks (a template bug): skip it
                continue
            if task.length is not None and abs(task.length - length) <= 1:
                by[t.id].append(task)
    exact = {tid: [x for x in ts if x.length == length] for tid, ts in by.items()}
    exact = {tid: ts for tid, ts in exact.items() if ts}
    pool, note = (exact, f"length {length}") if len(exact) >= 4 else (by, f"length {length}±1")
    out: list = []
    queues = [list(ts) for _, ts in sorted(pool.items())]
    random.Random(length).shuffle(queues)
    while len(out) < n and any(queues):
        for q in queues:
            if q and len(out) < n:
                out.append(q.pop(0))
    return out, f"{note}: {len(out)} tasks from {len({t.template for t in out})} templates"


def agents_table(quality: Quality) -> dict:
    q = quality.to_dict()
    return {"infer": [{"backend": "simulated", "hit_rate": q["hit_rate"], "duplicate_rate": q["duplicate_rate"]}],
            "orchestra": {"backend": "simulated", "ranking_accuracy": q["ranking_accuracy"]},
            "judge": {"backend": "simulated", **{k: q[k] for k in ("outcome_precision", "outcome_recall",
                                                                  "reward_correct", "reward_wrong", "reward_noise")}}}


def run_trees(tasks, search: SearchConfig, quality: Quality, seed: int = 0, store=None) -> list[dict]:
    cfg = mconfig.MiningConfig(search=search, environment={"kind": "virtual-phone", "render": False},
                               agents=agents_table(quality), seed=seed)
    cfg.validate()
    env = mconfig.build_environment(cfg)
    agents = mconfig.build_agents(cfg, env)
    oracle = agents.judge.oracle
    session = MiningSession(store or MemoryLog(), env, agents, cfg.search, seed=seed)
    rows = []
    for task in tasks:
        t0 = time.perf_counter()
        tree, ctx = session.start(task)
        result = session.search(tree, ctx)
        wall = time.perf_counter() - t0
        claimed = result.successes
        mined = any(oracle.at([action_from_json(tree.nodes[n].action) for n in tree.path_to(nid)[1:]]).success
                    for nid in claimed)
        rows.append({"task": task.task_id, "length": task.length, "variant": search.variant, "mined": mined,
                     "claimed": bool(claimed), "calls": result.model_calls, "steps": result.env_steps,
                     "iterations": result.iterations, "wall_s": wall})
    env.close()
    return rows


# -- statistics -------------------------------------------------------------------
def per_mined(rows: list[dict], what: str, budget: int | None = None) -> tuple[float, bool]:
    """Total spent / trajectories mined.  When nothing was mined, every tree would have
    needed more than it spent, so the mean spend per tree is a lower bound (flagged)."""
    mined = sum(r["mined"] for r in rows)
    total = sum(r[what] for r in rows)
    return (total / mined, False) if mined else (total / len(rows), True)


def quantiles(rows: list[dict], what: str) -> tuple[float, float, float]:
    """Median and 95% interval over tasks of the cost to mine one (inf where not mined)."""
    vals = sorted(r[what] if r["mined"] else math.inf for r in rows)
    def q(p):
        i = min(len(vals) - 1, max(0, math.ceil(p * len(vals)) - 1))
        return vals[i]
    return q(0.5), q(0.025), q(0.975)


def fmt(v: float, bound: bool = False, budget: int | None = None) -> str:
    if math.isinf(v):
        return f">{budget:,}" if budget else "∞"
    return ("≥" if bound else "") + (f"{v:,.0f}" if v >= 10 else f"{v:.1f}")


# -- the parts of the bench ----------------------------------------------------------
def efficiency(args, task_sets) -> tuple[str, dict]:
    settings = [(h, args.precision[0]) for h in args.hit_rates] + [(0.5, p) for p in args.precision[1:]]
    results: dict = {}
    lines = ["| hit rate | judge precision | length | variant | success ratio | model calls / mined | "
             "calls: median [95% interval] | env steps / mined | steps: median [95% interval] | iterations/s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for hit, prec in settings:
        quality = dataclasses.replace(args.quality, hit_rate=hit, outcome_precision=prec)
        for length, (tasks, _) in task_sets.items():
            order = list(VARIANTS) if (length // 3) % 2 else list(reversed(VARIANTS))  # alternate the order
            for variant in order:
                search = dataclasses.replace(args.search, variant=variant, max_calls=args.budget,
                                             iterations=10 ** 7)
                rows = run_trees(tasks, search, quality, args.seed)
                results[(hit, prec, length, variant)] = rows
                print(f"hit={hit} prec={prec} L{length:<2} {variant:>9}: mined {sum(r['mined'] for r in rows)}/"
                      f"{len(rows)} calls {sum(r['calls'] for r in rows):>8,} "
                      f"it/s {sum(r['iterations'] for r in rows) / sum(r['wall_s'] for r in rows):6.0f}", flush=True)
        for length in task_sets:
            for variant in VARIANTS:
                rows = results[(hit, prec, length, variant)]
                c, cb = per_mined(rows, "calls")
                s, sb = per_mined(rows, "steps")
                cq, sq = quantiles(rows, "calls"), quantiles(rows, "steps")
                its = sum(r["iterations"] for r in rows) / sum(r["wall_s"] for r in rows)
                lines.append(
                    f"| {hit} | {prec} | {length} | {variant} | {sum(r['mined'] for r in rows) / len(rows):.0%} | "
                    f"{fmt(c, cb)} | {fmt(cq[0], budget=args.budget)} [{fmt(cq[1], budget=args.budget)}, "
                    f"{fmt(cq[2], budget=args.budget)}] | {fmt(s, sb)} | {fmt(sq[0], budget=args.budget)} "
                    f"[{fmt(sq[1], budget=args.budget)}, {fmt(sq[2], budget=args.budget)}] | {its:,.0f} |")
    return "\n".join(lines), results


def speedups(results: dict, task_sets) -> list[str]:
    out = []
    for (hit, prec, length, variant), rows in sorted(results.items()):
        if variant != "m2":
            continue
        van = results[(hit, prec, length, "vanilla")]
        (mc, mb), (vc, vb) = per_mined(rows, "calls"), per_mined(van, "calls")
        if mb:
            out.append(f"hit rate {hit}, precision {prec}, length {length}: M² mined nothing")
        else:
            out.append(f"hit rate {hit}, precision {prec}, length {length}: "
                       f"{'≥' if vb else ''}{vc / mc:,.0f}x fewer model calls per mined trajectory than vanilla")
    return out


def plot(results: dict, task_sets, path: Path, settings_shown) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(settings_shown), figsize=(4.2 * len(settings_shown), 3.8), sharey=True)
    lengths = sorted(task_sets)
    for ax, (hit, prec) in zip(axes, settings_shown):
        for variant, style in zip(VARIANTS, ("o-", "s-", "^-", "D-")):
            ys, bounds = [], []
            for L in lengths:
                v, b = per_mined(results[(hit, prec, L, variant)], "calls")
                ys.append(v)
                bounds.append(b)
            ax.plot(lengths, ys, style, label=variant)
            for L, y, b in zip(lengths, ys, bounds):
                if b:
                    ax.annotate("≥", (L, y), textcoords="offset points", xytext=(4, 4), fontsize=9)
        ax.set_yscale("log")
        ax.set_xticks(lengths)
        ax.set_xlabel("task length (reference steps)")
        ax.set_title(f"hit rate {hit}, judge precision {prec}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("model calls per mined trajectory")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def sweep(args, task_sets) -> tuple[str, SearchConfig]:
    """c, then K, then the initial values by rank, each around the best so far (M², hit
    rate 0.5): the setting with the fewest model calls per mined trajectory wins (more
    trajectories mined breaks a tie)."""
    best = dataclasses.replace(args.search, variant="m2", max_calls=args.sweep_budget, iterations=10 ** 7)
    quality = dataclasses.replace(args.quality, hit_rate=0.5)
    stages = [("c", [dict(c=c) for c in (0.05, 0.1, 0.2, 0.3, 0.5, 1.0)]),
              ("K", [dict(k=k) for k in (2, 3, 4, 5, 6)]),
              ("initial values", [dict(prior_top=t, prior_bottom=b) for t, b in
                                  ((0.5, 0.2), (0.3, 0.1), (0.7, 0.4), (0.9, 0.5), (0.5, 0.5))])]
    lines = ["| factor | setting | " + " | ".join(f"L{L}: success, calls / mined" for L in task_sets) +
             " | all: success, calls / mined |", "| --- | --- |" + " --- |" * (len(task_sets) + 1)]
    for name, changes in stages:
        scored = []
        for change in changes:
            search = dataclasses.replace(best, **change)
            cells, allrows = [], []
            for L, (tasks, _) in task_sets.items():
                rows = run_trees(tasks, search, quality, args.seed)
                allrows += rows
                c, b = per_mined(rows, "calls", args.sweep_budget)
                cells.append(f"{sum(r['mined'] for r in rows) / len(rows):.0%}, {fmt(c, b)}")
            c, b = per_mined(allrows, "calls", args.sweep_budget)
            mined = sum(r["mined"] for r in allrows)
            scored.append(((c if mined else math.inf, -mined), change))
            desc = ", ".join(f"{k}={v}" for k, v in change.items())
            lines.append(f"| {name} | {desc} | " + " | ".join(cells) +
                         f" | {mined / len(allrows):.0%}, {fmt(c, b)} |")
            print(lines[-1], flush=True)
        winner = min(scored, key=lambda x: x[0])[1]
        best = dataclasses.replace(best, **winner)
        lines.append(f"| **{name}: chosen** | {', '.join(f'{k}={v}' for k, v in winner.items())} |" +
                     " |" * (len(task_sets) + 1))
    return "\n".join(lines), best


def widening(args, task_sets) -> str:
    lines = ["| hit rate | length | widening | success ratio | model calls / mined | env steps / mined |",
             "| --- | --- | --- | --- | --- | --- |"]
    for hit in (0.3, 0.5):
        quality = dataclasses.replace(args.quality, hit_rate=hit)
        for L, (tasks, _) in task_sets.items():
            for widen in ((False, True) if L % 2 else (True, False)):
                search = dataclasses.replace(args.search, variant="m2", max_calls=args.sweep_budget,
                                             iterations=10 ** 7, widen=widen)
                rows = run_trees(tasks, search, quality, args.seed)
                c, cb = per_mined(rows, "calls")
                s, sb = per_mined(rows, "steps")
                lines.append(f"| {hit} | {L} | {'on' if widen else 'off'} | "
                             f"{sum(r['mined'] for r in rows) / len(rows):.0%} | {fmt(c, cb)} | {fmt(s, sb)} |")
                print(lines[-1], flush=True)
    return "\n".join(lines)


def store_speed(args, tasks) -> str:
    """The same trees with the DuckDB store (durable=False) beside the in-memory log."""
    import tempfile

    search = dataclasses.replace(args.search, variant="m2", max_calls=args.sweep_budget, iterations=10 ** 7)
    quality = dataclasses.replace(args.quality, hit_rate=0.5)
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for kind in ("memory", "duckdb", "memory", "duckdb"):  # warm-up round, then the measured one
            store = Store.open(Path(d) / f"s{len(out)}", durable=False) if kind == "duckdb" else None
            rows = run_trees(tasks, search, quality, args.seed, store=store)
            if store is not None:
                store.close()
            out[kind] = sum(r["iterations"] for r in rows) / sum(r["wall_s"] for r in rows)
    return (f"M² iterations per second with simulated agents: {out['memory']:,.0f} with the log in memory, "
            f"{out['duckdb']:,.0f} with the DuckDB store (one transaction per iteration, blobs not fsynced).")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lengths", type=int, nargs="+", default=[3, 6, 9, 12])
    ap.add_argument("--tasks", type=int, default=20, help="tasks per length")
    ap.add_argument("--hit-rates", type=float, nargs="+", default=[0.3, 0.5, 0.7])
    ap.add_argument("--precision", type=float, nargs="+", default=[0.999, 0.99],
                    help="judge outcome precision: the first at every hit rate, the others at hit rate 0.5")
    ap.add_argument("--budget", type=int, default=3000, help="model-call budget per tree (every variant)")
    ap.add_argument("--sweep-budget", type=int, default=1500)
    ap.add_argument("--sweep-tasks", type=int, default=20)
    ap.add_argument("--only", choices=["efficiency", "sweep", "widening"], default=None,
                    help="run one part (with --quick: print it)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sweep", action="store_true")
    ap.add_argument("--widening", action="store_true")
    ap.add_argument("--quick", action="store_true", help="do not write docs/")
    args = ap.parse_args()
    args.search = SearchConfig()
    args.quality = Quality()
    task_sets = {L: tasks_of_length(L, args.tasks) for L in args.lengths}
    for L, (_, note) in task_sets.items():
        print(note, flush=True)
    started = time.perf_counter()
    parts = [args.only] if args.only else ["efficiency"] + (["sweep"] if args.sweep else []) + \
        (["widening"] if args.widening else [])
    body = ""
    if "efficiency" in parts:
        speed = store_speed(args, task_sets[args.lengths[min(1, len(args.lengths) - 1)]][0][:5])
        print(speed, flush=True)
        table, results = efficiency(args, task_sets)
        ups = speedups(results, task_sets)
        body += efficiency_text(args, task_sets, table, ups, speed)
        if not args.quick:
            plot(results, task_sets, PLOT, [(h, args.precision[0]) for h in args.hit_rates] +
                 [(0.5, p) for p in args.precision[1:]])
    if "sweep" in parts:
        st, chosen = sweep(args, {L: (ts[:args.sweep_tasks], n) for L, (ts, n) in task_sets.items() if L >= 6})
        body += ("\n\n### Sweep: c, K and initial values (M², hit rate 0.5, "
                 f"{args.sweep_budget:,} calls per tree, {args.sweep_tasks} tasks per length)\n\n" + st +
                 f"\n\nChosen: c={chosen.c}, K={chosen.k}, initial values {chosen.prior_top}..{chosen.prior_bottom}.")
        print(f"chosen: c={chosen.c} k={chosen.k} priors {chosen.prior_top}..{chosen.prior_bottom}", flush=True)
    if "widening" in parts:
        body += ("\n\n### Progressive widening at equal calls (M², "
                 f"{args.sweep_budget:,} calls per tree)\n\n" + widening(args, {L: ts for L, ts in task_sets.items()
                                                                             if L >= 9}))
    body += f"\n\nWall time {time.perf_counter() - started:,.0f} s.\n\nCommand: `{command_line()}`\n"
    print(body)
    if not args.quick:
        title = "Search (simulated agents)" + ("" if parts == ["efficiency"] or "efficiency" in parts and
                                               len(parts) == 3 else ": " + ", ".join(parts))
        write_section(title, body)


def efficiency_text(args, task_sets, table, ups, speed) -> str:
    s, q = args.search, args.quality
    return ("Figure 5 of the paper, measured with simulated agents (`miner.agents.simulated`) on the virtual "
            "phone; every variant has the same model-call budget per tree.\n\n" + table +
            "\n\n![model calls per mined trajectory](search_efficiency.png)\n\n"
            "M² against vanilla MCTS:\n\n" + "\n".join(f"- {u}" for u in ups) +
            f"\n\n{speed}\n\nTasks: " + "; ".join(n for _, n in task_sets.values()) + ". "
            f"Budget: {args.budget:,} model calls per tree for every variant (a '≥' figure: nothing was mined "
            "within it, so the mean spend per tree is a lower bound; '>N' in a quantile: that share of "
            f"tasks was not mined within N calls). Search: K={s.k}, c={s.c}, initial values {s.prior_top}..{s.prior_bottom} by "
            f"rank ({s.random_prior} under random expansion), depth limit {s.max_depth}, widening "
            f"{'on' if s.widen else 'off'}. Agents: duplicate rate {q.duplicate_rate}, ranking accuracy "
            f"{q.ranking_accuracy}, outcome recall {q.outcome_recall}, process reward "
            f"N({q.reward_correct}, {q.reward_noise}) for a correct step and N({q.reward_wrong}, {q.reward_noise}) "
            "for a wrong one. Model calls per iteration of vanilla: K proposals when it expands, one outcome "
            "judgment of the new node, then (if intermediate) one InferAgent call per rollout step and one "
            "outcome judgment of the rollout's end.")


if __name__ == "__main__":
    main()
