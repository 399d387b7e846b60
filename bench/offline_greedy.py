"""Greedy success of the offline agents on the virtual phone, per reference-solution length.

Follows the offline InferAgent's top proposal at every step; the offline JudgeAgent stops the
episode when it says success (or failure); the phone's ground-truth check decides whether the
task was really done.  Not a test: a measurement.

    python bench/offline_greedy.py --seeds 3            # all templates, seeds 0..2
    python bench/offline_greedy.py --template messages.send_message --seeds 1 -v
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import defaultdict

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from environments.phone import TASKS, VirtualPhone, instantiate  # noqa: E402
from evaluation.greedy import run_episode  # noqa: E402
from m2agents.offline import offline_agents  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--template", action="append", help="only these template ids (repeatable)")
    ap.add_argument("--max-steps", type=int, default=0, help="default: 2 x reference length + 4")
    ap.add_argument("--json", help="write per-episode results here")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)

    infer, _orchestra, judge = offline_agents()  # steps carry their screens: no memory needed
    ids = args.template or list(TASKS)
    rows = []
    t0 = time.perf_counter()
    for tid in ids:
        for seed in range(args.seeds):
            task = instantiate(tid, seed)
            phone = VirtualPhone(seed=seed)
            limit = args.max_steps or 2 * (task.length or 5) + 4
            if args.verbose:
                print(f"{task.task_id} (length {task.length}): {task.intent}")
            try:
                row = run_episode(phone, task, infer, judge, limit, print if args.verbose else None)
            except Exception as err:  # a phone bug must not end the measurement
                row = {"task": task.task_id, "length": task.length, "steps": -1,
                       "judge": f"crash: {type(err).__name__}", "success": False}
            row["intent"] = task.intent
            rows.append(row)
            mark = "ok " if row["success"] else "-- "
            print(f"{mark}{task.task_id:40s} len={task.length} steps={row['steps']:2d} judge={row['judge']:12s} "
                  f"{task.intent}", flush=True)
    by_len: dict[int, list[bool]] = defaultdict(list)
    for r in rows:
        by_len[r["length"]].append(r["success"])
    print("\nlength  episodes  greedy success")
    for n in sorted(by_len):
        ok = by_len[n]
        print(f"{n:6d}  {len(ok):8d}  {sum(ok):4d}  ({100 * sum(ok) / len(ok):.0f}%)")
    total = sum(r["success"] for r in rows)
    judged = [r for r in rows if r["judge"] == "success"]
    precise = sum(r["success"] for r in judged)
    print(f"all     {len(rows):8d}  {total:4d}  ({100 * total / max(len(rows), 1):.0f}%)")
    print(f"judge said success {len(judged)} times, right {precise} times; {time.perf_counter() - t0:.0f} s")
    print(f"command: python bench/offline_greedy.py {' '.join(argv if argv is not None else sys.argv[1:])}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
