"""The search, measured with simulated agents of known quality (the paper's figure 5, extended).

    python bench/bench_search.py                       # efficiency table + plot (docs/)
    python bench/bench_search.py --sweep               # also the K / c / initial-value sweep
    python bench/bench_search.py --widening            # also progressive widening at equal calls
    python bench/bench_search.py --tasks 4 --quick     # a smoke run, writes nothing

Every tree runs the real search (``miner.search``, ``miner.session.MiningSession``) on the
real virtual phone with the ``simulated`` agents (``m2agents.simulated``: hit rate,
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

from environments.phone import SolutionError, instantiate, list_templates  # noqa: E402
from m2agents.simulated import Quality  # noqa: E402
from m2store import Store  # noqa: E402
from m2store.blobs import sha256  # noqa: E402
from miner import config as mconfig  # noqa: E402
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
        mined = any(oracle.at([tree.nodes[n].action for n in tree.path_to(nid)[1:]]).success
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


def _binom_cdf(x: int, n: int, p: float) -> float:
    return sum(math.comb(n, i) * p ** i * (1 - p) ** (n - i) for i in range(x + 1))


def success_bounds(mined: int, n: int, alpha: float = 0.025) -> tuple[float, float]:
    """Exact (Clopper-Pearson) one-sided bounds on the chance that a tree is mined, each at
    confidence 1 - alpha: (lower, upper).  With 0 of 20 mined the upper bound is 0.17."""
    def solve(f) -> float:  # f is increasing in p; bisection to 1e-9
        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
        return (lo + hi) / 2
    upper = 1.0 if mined == n else solve(lambda p: alpha - _binom_cdf(mined, n, p))
    lower = 0.0 if mined == 0 else solve(lambda p: (1 - _binom_cdf(mined - 1, n, p)) - alpha)
    return lower, upper


def ratio_bound(m2_rows: list[dict], van_rows: list[dict], what: str = "calls") -> float:
    """A lower bound on (vanilla's cost per mined trajectory) / (M²'s), at >= 95% confidence
    jointly: cost per mined = mean spend per tree / chance a tree is mined, with vanilla's
    chance at its upper and M²'s at its lower 97.5% bound.  Defined when nothing was mined by
    vanilla too (that is what makes it useful: 0 of n mined is not an infinite ratio, nor the
    mean-spend bound, which assumes every unmined tree was about to succeed)."""
    def spend(rows):
        return sum(r[what] for r in rows) / len(rows)
    m_lo, _ = success_bounds(sum(r["mined"] for r in m2_rows), len(m2_rows))
    _, v_hi = success_bounds(sum(r["mined"] for r in van_rows), len(van_rows))
    return (spend(van_rows) / v_hi) / (spend(m2_rows) / m_lo) if m_lo > 0 else 0.0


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
def settings_of(args) -> list[tuple[float, float]]:
    if args.settings:
        return [tuple(float(x) for x in item.split(":")) for item in args.settings]
    return [(h, args.precision[0]) for h in args.hit_rates] + [(0.5, p) for p in args.precision[1:]]


def budget_of(args, length: int) -> int:
    for item in args.budgets or ():
        L, B = item.split(":")
        if int(L) == length:
            return int(B)
    return args.budget


def measure(args, task_sets) -> list[dict]:
    """Run every cell (setting x length x variant) and return its rows, each row tagged."""
    out = []
    for hit, prec in settings_of(args):
        quality = dataclasses.replace(args.quality, hit_rate=hit, outcome_precision=prec)
        for length, (tasks, _) in task_sets.items():
            variants = [v for v in VARIANTS if v in args.variants]
            order = variants if (length // 3) % 2 else variants[::-1]  # alternate the order
            budget = budget_of(args, length)
            for variant in order:
                search = dataclasses.replace(args.search, variant=variant, max_calls=budget, iterations=10 ** 7)
                rows = run_trees(tasks, search, quality, args.seed)
                for r in rows:
                    r.update(hit=hit, precision=prec, budget=budget, bucket=length, dup=quality.duplicate_rate,
                             tag=tag_of(quality))
                out += rows
                if args.json_out:  # after every cell, so that a stopped run keeps what it measured
                    Path(args.json_out).write_text(json.dumps({"rows": out, "tasks": [n for _, n in task_sets.values()],
                                                               "command": command_line(),
                                                               "search": args.search.to_dict()}))
                print(f"hit={hit} prec={prec} L{length:<2} {variant:>9} budget {budget:,}: mined "
                      f"{sum(r['mined'] for r in rows)}/{len(rows)} calls {sum(r['calls'] for r in rows):>8,} "
                      f"it/s {sum(r['iterations'] for r in rows) / sum(r['wall_s'] for r in rows):6.0f}", flush=True)
    return out


BASE_TAG = "ranking 0.8, reward 0.8/0.3 ± 0.15"


def tag_of(q: Quality) -> str:
    """The OrchestraAgent's and the process reward's parameters (vanilla uses neither)."""
    return f"ranking {q.ranking_accuracy}, reward {q.reward_correct}/{q.reward_wrong} ± {q.reward_noise}"


def cells(rows: list[dict]) -> dict:
    by = defaultdict(list)
    for r in rows:
        by[(r["hit"], r["precision"], r.get("dup", Quality().duplicate_rate), r.get("tag", BASE_TAG), r["bucket"],
            r["variant"], r["budget"])].append(r)
    return by


def table(grid: dict) -> str:
    lines = ["| hit rate | judge precision | duplicates | orchestra / process reward | length | variant | "
             "budget / tree | success ratio | model calls / mined | calls: median [95% interval] | env steps / mined | "
             "steps: median [95% interval] | iterations/s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    order = {v: i for i, v in enumerate(VARIANTS)}
    for (hit, prec, dup, tag, L, variant, budget), rows in sorted(grid.items(), key=lambda kv: (
            kv[0][2], kv[0][3] != BASE_TAG, kv[0][3], kv[0][0], -kv[0][1], kv[0][4], order[kv[0][5]], kv[0][6])):
        c, cb = per_mined(rows, "calls")
        s, sb = per_mined(rows, "steps")
        cq, sq = quantiles(rows, "calls"), quantiles(rows, "steps")
        its = sum(r["iterations"] for r in rows) / sum(r["wall_s"] for r in rows)
        q = lambda v: fmt(v, budget=budget)  # noqa: E731
        lines.append(f"| {hit} | {prec} | {dup} | {tag if variant not in ('vanilla', 'judge') else '—'} | {L} | "
                     f"{variant} | {budget:,} | "
                     f"{sum(r['mined'] for r in rows) / len(rows):.0%} | {fmt(c, cb)} | {q(cq[0])} [{q(cq[1])}, "
                     f"{q(cq[2])}] | {fmt(s, sb)} | {q(sq[0])} [{q(sq[1])}, {q(sq[2])}] | {its:,.0f} |")
    return "\n".join(lines)


def speedups(grid: dict) -> list[str]:
    """M² against vanilla per setting and length: at equal budget, and against vanilla's
    largest budget where it ran with more."""
    out = []
    for (hit, prec, dup, tag, L, variant, budget), rows in sorted(grid.items()):
        if variant != "m2":
            continue
        (mc, mb) = per_mined(rows, "calls")
        mined = sum(r["mined"] for r in rows)
        # vanilla asks no OrchestraAgent and no process reward: its rows serve every such setting
        vans = sorted((b, rs) for (h, p, d, t, length, v, b), rs in grid.items()
                      if (h, p, d, length, v) == (hit, prec, dup, L, "vanilla"))
        for vb_budget, van in vans:
            vc, vb = per_mined(van, "calls")
            vm = sum(r["mined"] for r in van)
            head = (f"hit rate {hit}, precision {prec}, duplicates {dup}, {tag}, length {L}, vanilla budget "
                    f"{vb_budget:,} (M² {budget:,})")
            if mb:
                out.append(f"{head}: M² mined nothing")
            else:
                out.append(f"{head}: {'≥' if vb else ''}{vc / mc:,.0f}x fewer model calls per mined trajectory "
                           f"(M² {mc:,.0f}, {mined}/{len(rows)} mined; vanilla {'≥' if vb else ''}{vc:,.0f}, "
                           f"{vm}/{len(van)} mined); at 95% confidence ≥{ratio_bound(rows, van):,.0f}x")
    return out


def plot(grid: dict, path: Path, settings_shown) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(settings_shown), figsize=(4.2 * len(settings_shown), 3.8), sharey=True,
                             squeeze=False)
    for ax, (hit, prec) in zip(axes[0], settings_shown):
        for variant, style in zip(VARIANTS, ("o-", "s-", "^-", "D-")):
            pts = {}
            for (h, p, d, t, L, v, b), rows in grid.items():
                if (h, p, d, t, v) == (hit, prec, Quality().duplicate_rate, BASE_TAG, variant) and \
                        (L not in pts or b > pts[L][2]):
                    c, bound = per_mined(rows, "calls")
                    pts[L] = (c, bound, b)
            Ls = sorted(pts)
            line, = ax.plot(Ls, [pts[L][0] for L in Ls], style, label=variant)
            for L in Ls:
                if pts[L][1]:  # nothing mined: a lower bound, drawn hollow with an arrow up
                    ax.plot([L], [pts[L][0]], style[0], markerfacecolor="white", color=line.get_color())
                    ax.annotate("", (L, pts[L][0] * 2.2), (L, pts[L][0]),
                                arrowprops={"arrowstyle": "->", "color": line.get_color()})
        ax.set_yscale("log")
        ax.set_xticks(sorted({k[4] for k in grid}))
        ax.set_xlabel("task length (reference steps)")
        ax.set_title(f"hit rate {hit}, judge precision {prec}\n(hollow, arrow: nothing mined, a lower bound)",
                     fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("model calls per mined trajectory")
    axes[0][0].legend()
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
        # the fewest calls per mined trajectory wins; a setting within 5% of it that comes
        # earlier in the list (a smaller K, the base initial values) is preferred, as noise
        top = min(scored, key=lambda x: x[0])[0]
        winner = next(ch for (calls, neg_mined), ch in scored if calls <= top[0] * 1.05 and neg_mined <= top[1])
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


def store_speed(args, tasks, rounds: int = 3) -> str:
    """M² iterations per second on the same trees: the log in memory and the DuckDB store
    (durable=False), after a warm-up round of each, order alternated, median of ``rounds``;
    wall time and CPU time of this process (the second is what a quiet core would give)."""
    import tempfile

    search = dataclasses.replace(args.search, variant="m2", max_calls=args.sweep_budget, iterations=10 ** 7)
    quality = dataclasses.replace(args.quality, hit_rate=0.5)
    wall, cpu = defaultdict(list), defaultdict(list)
    with tempfile.TemporaryDirectory() as d:
        plan = ["memory", "duckdb"] + [k for i in range(rounds) for k in (("memory", "duckdb") if i % 2 else
                                                                            ("duckdb", "memory"))]
        for i, kind in enumerate(plan):
            store = Store.open(Path(d) / f"s{i}", durable=False) if kind == "duckdb" else None
            c0 = time.process_time()
            rows = run_trees(tasks, search, quality, args.seed, store=store)
            c1 = time.process_time()
            if store is not None:
                store.close()
            if i >= 2:  # the first two are the warm-up
                its = sum(r["iterations"] for r in rows)
                wall[kind].append(its / sum(r["wall_s"] for r in rows))
                cpu[kind].append(its / (c1 - c0))
    m = {k: (statistics.median(wall[k]), statistics.median(cpu[k])) for k in wall}
    return (f"M² iterations per second with simulated agents ({len(tasks)} tasks of {tasks[0].length} steps, median "
            f"of {rounds} rounds after a warm-up, order alternated): {m['memory'][0]:,.0f} by wall clock "
            f"({m['memory'][1]:,.0f} per CPU-second) with the log in memory; {m['duckdb'][0]:,.0f} "
            f"({m['duckdb'][1]:,.0f} per CPU-second) with the DuckDB store, one transaction per iteration, "
            "blobs not fsynced (the store's own cost: the Event log section).")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lengths", type=int, nargs="+", default=[3, 6, 9, 12])
    ap.add_argument("--tasks", type=int, default=20, help="tasks per length")
    ap.add_argument("--hit-rates", type=float, nargs="+", default=[0.3, 0.5, 0.7])
    ap.add_argument("--precision", type=float, nargs="+", default=[0.999, 0.99],
                    help="judge outcome precision: the first at every hit rate, the others at hit rate 0.5")
    ap.add_argument("--settings", nargs="+", default=None, help="HIT:PRECISION pairs instead of the two above")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS))
    ap.add_argument("--budget", type=int, default=1500, help="model-call budget per tree (every variant)")
    ap.add_argument("--duplicate-rate", type=float, default=None, help="the InferAgent's duplicate rate [Quality's]")
    ap.add_argument("--k", type=int, default=None, help="K [SearchConfig's]")
    ap.add_argument("--slice", default=None, metavar="A:B", help="only tasks A..B-1 of each length (split a run)")
    ap.add_argument("--quality", nargs="+", default=[], metavar="KEY=VALUE",
                    help="other simulated-agent parameters, e.g. ranking_accuracy=0.9 reward_noise=0.1")
    ap.add_argument("--budgets", nargs="+", default=None, help="LENGTH:BUDGET pairs overriding --budget")
    ap.add_argument("--sweep-budget", type=int, default=1500)
    ap.add_argument("--sweep-tasks", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", choices=["efficiency", "sweep", "widening", "speed"], default="efficiency")
    ap.add_argument("--json-out", default=None, help="efficiency: write the rows here (and nothing to docs/)")
    ap.add_argument("--report", nargs="+", default=None, metavar="ROWS.json",
                    help="write the efficiency section from rows files of earlier runs")
    ap.add_argument("--quick", action="store_true", help="do not write docs/")
    args = ap.parse_args()
    args.search = SearchConfig() if args.k is None else SearchConfig(k=args.k)
    extra = {k: float(v) for k, v in (item.split("=", 1) for item in args.quality)}
    if args.duplicate_rate is not None:
        extra["duplicate_rate"] = args.duplicate_rate
    args.quality = Quality(**extra)
    started = time.perf_counter()
    if args.report:
        rows = [r for f in args.report for r in json.loads(Path(f).read_text())["rows"]]
        notes = sorted({n for f in args.report for n in json.loads(Path(f).read_text())["tasks"]})
        speed = next((json.loads(Path(f).read_text()).get("speed") for f in args.report
                      if json.loads(Path(f).read_text()).get("speed")), "")
        grid = cells(rows)
        searches = {json.dumps(json.loads(Path(f).read_text()).get("search"), sort_keys=True) for f in args.report}
        if len(searches) != 1 or "null" in searches:
            raise SystemExit("the rows files were measured with different (or unrecorded) search settings")
        args.search = SearchConfig(**json.loads(searches.pop()))
        body = efficiency_text(args, notes, table(grid), speedups(grid), speed, args.report)
        print(body)
        if not args.quick:
            shown = sorted({(k[0], k[1]) for k in grid if k[2] == Quality().duplicate_rate and k[3] == BASE_TAG},
                           key=lambda x: (x[1] != max(k[1] for k in grid), x[0]))
            plot(grid, PLOT, shown)
            write_section("Search (simulated agents)", body)
        return
    task_sets = {L: tasks_of_length(L, args.tasks) for L in args.lengths}
    if args.slice:
        a, b = (int(x) for x in args.slice.split(":"))
        task_sets = {L: (ts[a:b], note) for L, (ts, note) in task_sets.items()}
    for L, (_, note) in task_sets.items():
        print(note, flush=True)
    if args.only == "speed":
        print(store_speed(args, task_sets[args.lengths[0]][0][:5]))
        return
    if args.only == "efficiency":
        rows = measure(args, task_sets)
        payload = {"rows": rows, "tasks": [n for _, n in task_sets.values()], "command": command_line(),
                   "search": args.search.to_dict()}
        if args.json_out:
            payload["speed"] = (store_speed(args, task_sets[9][0][:5])
                                if 9 in task_sets and "m2" in args.variants else "")
            Path(args.json_out).write_text(json.dumps(payload))
            print(table(cells(rows)))
            print("\n".join(speedups(cells(rows))))
            return
        grid = cells(rows)
        body = efficiency_text(args, payload["tasks"], table(grid), speedups(grid), "", None)
    elif args.only == "sweep":
        st, chosen = sweep(args, {L: (ts[:args.sweep_tasks], n) for L, (ts, n) in task_sets.items() if L >= 6})
        body = (f"M², hit rate 0.5, {args.sweep_budget:,} calls per tree, {args.sweep_tasks} tasks per length; "
                "one factor at a time, each around the best so far (the fewest model calls per mined trajectory; "
                "within 5% of it, the earlier setting of the list).\n\n" + st +
                f"\n\nChosen: c={chosen.c}, K={chosen.k}, initial values {chosen.prior_top}..{chosen.prior_bottom}.")
        print(f"chosen: c={chosen.c} k={chosen.k} priors {chosen.prior_top}..{chosen.prior_bottom}", flush=True)
    else:
        s_ = args.search
        body = (f"M² at equal model calls ({args.sweep_budget:,} per tree), with and without progressive widening "
                f"(widen_below {s_.widen_below}, at most {s_.max_widenings} widenings; K={s_.k}, c={s_.c}, "
                f"initial values {s_.prior_top}..{s_.prior_bottom}; other agent parameters as in the efficiency "
                "section)."
                "\n\n" + widening(args, {L: ts for L, ts in task_sets.items() if L >= 9}))
    body += f"\n\nWall time {time.perf_counter() - started:,.0f} s.\n\nCommand: `{command_line()}`\n"
    print(body)
    if not args.quick:
        title = {"efficiency": "Search (simulated agents)", "sweep": "Search: the K, c and initial-value sweep",
                 "widening": "Search: progressive widening"}[args.only]
        write_section(title, body)


def efficiency_text(args, notes, table_text, ups, speed, sources) -> str:
    s, q = args.search, args.quality
    cmds = ""
    if sources:
        cmds = "Commands: " + "; ".join(f"`{json.loads(Path(f).read_text())['command']}`" for f in sources) + \
            f"; then `{command_line()}`."
    return ("The paper's figure 5, measured with simulated agents (`m2agents.simulated`) on the virtual "
            "phone. Within a row every variant had the same model-call budget per tree (`--max-calls`); vanilla "
            "also ran with larger budgets where noted, so that a figure it never reached is a meaningful lower "
            "bound.\n\n" + table_text +
            "\n\n![model calls per mined trajectory](search_efficiency.png)\n\n"
            "M² against vanilla MCTS (model calls per mined trajectory):\n\n" + "\n".join(f"- {u}" for u in ups) +
            (f"\n\n{speed}" if speed else "") + "\n\nTasks: " + "; ".join(notes) + ". "
            "A '≥' figure: nothing was mined, so the mean spend per tree is a lower bound; '>N' in a quantile: "
            "that share of tasks was not mined within the budget N. 'At 95% confidence ≥Rx': cost per mined "
            "trajectory is the mean spend per tree over the chance that a tree is mined; R puts vanilla's "
            "chance at its exact (Clopper-Pearson) upper 97.5% bound and M²'s at its lower one, so the ratio "
            "holds at >= 95% confidence even where vanilla mined nothing. "
            f"Search: K={s.k}, c={s.c}, initial values "
            f"{s.prior_top}..{s.prior_bottom} by rank ({s.random_prior} under random expansion), depth limit "
            f"{s.max_depth}, widening {'on' if s.widen else 'off'}. Agents: duplicate rate {q.duplicate_rate}, "
            f"ranking accuracy {q.ranking_accuracy}, outcome recall {q.outcome_recall}, process reward "
            f"N({q.reward_correct}, {q.reward_noise}) for a correct step and N({q.reward_wrong}, {q.reward_noise}) "
            "for a wrong one. Vanilla's model calls per iteration: K proposals when it expands, one outcome "
            "judgment of the new node, then (if intermediate) one InferAgent call per rollout step and one "
            "outcome judgment of the rollout's end. " + cmds)


if __name__ == "__main__":
    main()
