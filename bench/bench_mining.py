"""Mining on the virtual phone: success ratio, data quality, and the efficiency ablation.

    python bench/bench_mining.py                      # lengths 3 6 9 12, all four variants
    python bench/bench_mining.py --tasks 2 --quick    # a smoke run

For every variant (vanilla, +OrchestraAgent, +JudgeAgent, M²) on the same tasks and seeds,
per task length: the mining success ratio within the budget, model calls / environment
steps (restores and replays counted) / wall time per successfully mined trajectory, the
data quality (share of mined successes the phone's ground truth confirms), and the share of
wall time spent in the store.  Writes the "Mining" section of docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import random
import shutil
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import command_line, write_section  # noqa: E402
from m2store import Store  # noqa: E402
from miner import config as mconfig  # noqa: E402
from miner.phone import instantiate, list_templates  # noqa: E402
from miner.quality import confirmed  # noqa: E402
from miner.session import MiningSession  # noqa: E402

VARIANTS = ("vanilla", "orchestra", "judge", "m2")


def tasks_of_length(length: int, n: int, seed: int):
    """n tasks (distinct templates where possible) whose reference solution has ``length`` steps."""
    found = []
    for t in list_templates():
        for s in range(4):
            task = instantiate(t.id, seed=s)
            if task.length == length:
                found.append(task)
                break
    if len(found) < n:  # widen to +-1 step
        for t in list_templates():
            for s in range(4):
                task = instantiate(t.id, seed=s)
                if abs((task.length or 0) - length) == 1 and all(f.template != task.template for f in found):
                    found.append(task)
                    break
    random.Random(seed + length).shuffle(found)
    return found[:n]


def run_variant(store_dir: Path, variant: str, tasks, args) -> list[dict]:
    cfg = mconfig.MiningConfig(seed=args.seed)
    cfg.search = dataclasses.replace(cfg.search, variant=variant, k=args.k, iterations=args.iterations,
                                     max_depth=args.max_depth, **({"c": args.c} if args.c is not None else {}))
    env = mconfig.build_environment(cfg)
    agents = mconfig.build_agents(cfg)
    rows = []
    with Store.open(store_dir) as store:
        session = MiningSession(store, env, agents, cfg.search, seed=cfg.seed)
        for task in tasks:
            s0, b0 = store.store_seconds, store.blobs.seconds
            t0 = time.perf_counter()
            result = session.mine(task)
            wall = time.perf_counter() - t0
            state = store.fold(result.tree_id)
            ok = [confirmed(state, nid, task) for nid in state.successes]
            rows.append({"variant": variant, "length": task.length, "task": task.task_id,
                         "success": bool(state.successes), "confirmed": sum(bool(x) for x in ok),
                         "mined": len(ok), "model_calls": state.model_calls, "env_steps": state.env_steps,
                         "wall_s": wall, "store_s": (store.store_seconds - s0) + (store.blobs.seconds - b0)})
            print(f"{variant:>9} L{task.length:<2} {task.task_id:<34} success={rows[-1]['success']!s:<5} "
                  f"calls={state.model_calls:<5} steps={state.env_steps:<5} {wall:6.1f}s", flush=True)
    env.close()
    return rows


def per_success(total: float, successes: int) -> str:
    return f"{total / successes:,.0f}" if successes else f"∞ (≥{total:,.0f})"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lengths", type=int, nargs="+", default=[3, 6, 9, 12])
    ap.add_argument("--tasks", type=int, default=4, help="tasks per length")
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--k", type=int, default=4)
    ap.add_argument("--max-depth", type=int, default=15)
    ap.add_argument("--c", type=float, default=None, help="UCT exploration constant (default: SearchConfig's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS))
    ap.add_argument("--quick", action="store_true", help="do not write docs/BENCHMARKS.md")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="m2-bench-mining-"))
    rows: list[dict] = []
    try:
        for length in args.lengths:
            tasks = tasks_of_length(length, args.tasks, args.seed)
            for variant in args.variants:
                rows += run_variant(tmp / variant, variant, tasks, args)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    by = defaultdict(list)
    for r in rows:
        by[(r["variant"], r["length"])].append(r)
    lines = ["| length | variant | trees | success ratio | model calls / success | env steps / success | "
             "wall s / success | data quality | store share |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    calls_per = {}
    for length in sorted({r["length"] for r in rows}):
        for variant in args.variants:
            rs = by.get((variant, length), [])
            if not rs:
                continue
            wins = sum(r["success"] for r in rs)
            mined, conf = sum(r["mined"] for r in rs), sum(r["confirmed"] for r in rs)
            calls = sum(r["model_calls"] for r in rs)
            calls_per[(variant, length)] = (calls, wins)
            wall = sum(r["wall_s"] for r in rs)
            lines.append(
                f"| {length} | {variant} | {len(rs)} | {wins / len(rs):.0%} | {per_success(calls, wins)} | "
                f"{per_success(sum(r['env_steps'] for r in rs), wins)} | {per_success(wall, wins)} | "
                f"{(f'{conf / mined:.0%} ({conf}/{mined})' if mined else 'n/a')} | "
                f"{sum(r['store_s'] for r in rs) / wall:.1%} |")
    ratios = []
    for length in sorted({r["length"] for r in rows}):
        if ("vanilla", length) in calls_per and ("m2", length) in calls_per:
            (vc, vw), (mc, mw) = calls_per[("vanilla", length)], calls_per[("m2", length)]
            if mw:
                if vw:
                    ratios.append(f"length {length}: {(vc / vw) / (mc / mw):.1f}x fewer model calls per success")
                else:
                    ratios.append(f"length {length}: vanilla mined nothing; at least {vc / (mc / mw):.1f}x")
    short = [r for r in rows if r["variant"] == "m2" and r["length"] <= 9]
    body = "\n".join(lines)
    body += "\n\nEfficiency of M² over vanilla MCTS (model calls per successfully mined trajectory): " + \
        ("; ".join(ratios) if ratios else "n/a") + "."
    if short:
        body += f"\n\nM² success ratio on tasks of <= 9 steps: {sum(r['success'] for r in short) / len(short):.0%} " \
                f"({sum(r['success'] for r in short)}/{len(short)})."
    body += (f"\n\nSettings: K={args.k}, c={args.c if args.c is not None else mconfig.SearchConfig().c}, {args.iterations} iterations per tree, depth limit {args.max_depth}, "
             f"{args.tasks} tasks per length, seed {args.seed}, offline agents, virtual phone 1080x2400."
             f"\n\nCommand: `{command_line()}`\n")
    print(body)
    if not args.quick:
        write_section("Mining", body)


if __name__ == "__main__":
    main()
