"""Mining success of the offline agents over task templates, fast, in one process.

The search runs exactly as ``m2 mine`` runs it (:func:`miner.search.iteration`, folded with
the one reducer) but keeps blobs and observations in memory and does not paint
screenshots (the offline agents read the UI tree only), so all templates x 3 seeds take
minutes.  Data quality: each mined success is replayed on a fresh phone and checked
against the template's ground truth.  A measurement, not a test.

    python bench/mine_templates.py                        # every template, seeds 0 1 2
    python bench/mine_templates.py --template maps.route --seeds 0 -v
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from evaluation.ground_truth import confirmed  # noqa: E402
from miner import scratch  # noqa: E402
from miner.search import Agents, SearchConfig  # noqa: E402

BANDS = ((1, 3), (4, 6), (7, 9), (10, 12), (13, 15))


def band_of(length: int) -> str:
    for lo, hi in BANDS:
        if lo <= length <= hi:
            return f"{lo}-{hi}"
    return f"{length}"


def no_paint(phone) -> None:
    """The offline agents never look at pixels: skip painting (a measurement shortcut)."""
    phone.renderer.encode = lambda ops: b""


def mine_tree(task, env, agents: Agents, config: SearchConfig, seed: int = 0) -> dict:
    t0 = time.perf_counter()
    got = scratch.mine(task, env, agents, config, seed)
    tree, why = got.tree, got.rationale
    wall = time.perf_counter() - t0
    ok = [bool(confirmed(tree, nid, task)) for nid in tree.successes]
    # where ground truth says the task is done but the judge did not say success (judge recall)
    missed = [] if tree.successes else [nid for nid, n in tree.nodes.items()
                                        if nid and n.expanded and n.ok is not False and confirmed(tree, nid, task)]
    return {"task": task.task_id, "template": task.template, "length": task.length, "intent": task.intent,
            "success": bool(tree.successes), "confirmed": sum(ok), "mined": len(ok),
            "iterations": tree.iterations, "model_calls": tree.model_calls, "env_steps": tree.env_steps,
            "wall_s": wall, "missed": len(missed), "tree": tree, "why": why}


def summarise(rows: list[dict]) -> list[str]:
    out = ["| band | trees | success ratio | data quality | calls / success | env steps / success |",
           "| --- | --- | --- | --- | --- | --- |"]
    by = defaultdict(list)
    for r in rows:
        by[band_of(r["length"])].append(r)
    for lo, hi in BANDS:
        rs = by.get(f"{lo}-{hi}", [])
        if not rs:
            continue
        wins = sum(r["success"] for r in rs)
        mined, conf = sum(r["mined"] for r in rs), sum(r["confirmed"] for r in rs)
        calls, steps = sum(r["model_calls"] for r in rs), sum(r["env_steps"] for r in rs)
        out.append(f"| {lo}-{hi} | {len(rs)} | {wins / len(rs):.0%} ({wins}/{len(rs)}) | "
                   f"{f'{conf / mined:.0%} ({conf}/{mined})' if mined else 'n/a'} | "
                   f"{calls / wins if wins else float('inf'):,.0f} | {steps / wins if wins else float('inf'):,.0f} |")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--template", action="append")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--k", type=int, default=4)
    ap.add_argument("--c", type=float, default=None)
    ap.add_argument("--max-depth", type=int, default=15)
    ap.add_argument("--hand-judge", action="store_true",
                    help="the process model's hand-set weights, not the learned ones")
    ap.add_argument("--judge-bias", type=float, default=0.0, help="added to the process model's bias (calibration)")
    ap.add_argument("--json")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from environments.phone import TASKS, VirtualPhone, instantiate
    from m2agents.embedding import get_embedder
    from m2agents.offline import offline_agents

    get_embedder()
    infer, orchestra, judge = offline_agents()
    if args.hand_judge or args.judge_bias:
        from m2agents.offline import JUDGE_WEIGHTS, OfflineJudgeAgent
        from m2agents.offline.features import HAND_JUDGE_WEIGHTS

        w = dict(HAND_JUDGE_WEIGHTS if args.hand_judge else JUDGE_WEIGHTS)
        w["bias"] += args.judge_bias
        judge = OfflineJudgeAgent(weights=w, embedder=infer.embedder)
    cfg = SearchConfig(k=args.k, iterations=args.iterations, max_depth=args.max_depth,
                       **({"c": args.c} if args.c is not None else {}))
    rows = []
    t0 = time.perf_counter()
    for tid in args.template or list(TASKS):
        for seed in args.seeds:
            task = instantiate(tid, seed)
            phone = VirtualPhone(seed=seed)
            no_paint(phone)
            r = mine_tree(task, phone, Agents(infer=[(infer, args.k)], orchestra=orchestra, judge=judge), cfg)
            tree, why = r.pop("tree"), r.pop("why")
            mark = "ok" if r["success"] and r["confirmed"] else "FP" if r["success"] else "MS" if r["missed"] else "--"
            print(f"{mark} {r['task']:38s} L{r['length']:<2} it={r['iterations']:<3} "
                  f"{r['wall_s'] / max(r['iterations'], 1) * 1000:4.0f}ms/it  {r['intent']}", flush=True)
            if args.verbose:
                best = tree.successes[0] if tree.successes else tree.best_path()[-1]
                for nid in tree.path_to(best)[1:]:
                    n = tree.nodes[nid]
                    print(f"      {n.description}  q={n.q:.2f} n={n.n} {n.status or ''}")
                if tree.successes:
                    print(f"      judge: {why.get(tree.successes[0], '')}")
            rows.append(r)
    print("\n".join(summarise(rows)))
    short = [r for r in rows if r["length"] <= 9]
    long = [r for r in rows if r["length"] >= 10]
    judged = sum(r["mined"] for r in rows)
    print(f"<=9 steps: {sum(r['success'] for r in short)}/{len(short)}; >=10 steps: "
          f"{sum(r['success'] for r in long)}/{len(long)}; judge precision "
          f"{sum(r['confirmed'] for r in rows)}/{judged}; judge missed a done task in "
          f"{sum(bool(r['missed']) for r in rows)} "
          f"trees; {time.perf_counter() - t0:.0f} s; c={cfg.c}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
