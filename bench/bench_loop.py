"""The model-in-the-loop on the virtual phone: held-out MSR and the JudgeAgent's accuracy by stage.

    python bench/bench_loop.py                                   # four stages, held-out tasks of >= 9 steps
    python bench/bench_loop.py --tasks-per-stage 40 --heldout 8 --heldout-seeds 3 --iterations 40   # the documented run
    python bench/bench_loop.py --tasks-per-stage 2 --heldout 2 --iterations 6    # a smoke run

Runs ``m2 loop``'s stages (trainer/loop.py) in a fresh store with the CPU scorers and writes
the "Model-in-the-loop" section of docs/BENCHMARKS.md: per stage, the held-out mining
success ratio (judge's verdict) on the held-out templates and on the held-out app's templates
apart, the ground-truth-confirmed success ratio, data quality,
the judge's accuracy on held-out valid / invalid samples (paper figure 6) and the action
scorer's step accuracy on held-out reference steps.  The warm-up row is the baseline,
measured in the same run.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import command_line, write_section  # noqa: E402

from m2store import Store  # noqa: E402
from trainer.loop import Loop, LoopConfig, plot, table  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--stages", default="warmup,basic,complex,recycled")
    ap.add_argument("--tasks-per-stage", type=int, default=6)
    ap.add_argument("--iterations", type=int, default=15)
    ap.add_argument("--heldout", type=int, default=5)
    ap.add_argument("--heldout-min-length", type=int, default=9)
    ap.add_argument("--warmup-templates", type=int, default=16)
    ap.add_argument("--heldout-seeds", type=int, default=1, help="instances of each held-out template")
    ap.add_argument("--heldout-apps", default="maps", help="comma-separated apps held out of the warm-up")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", default=None, help="Keep the store and models here.")
    ap.add_argument("--no-write", action="store_true", help="Do not write docs/BENCHMARKS.md.")
    args = ap.parse_args()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="m2-bench-loop-"))
    cfg = LoopConfig(stages=tuple(args.stages.split(",")), tasks_per_stage=args.tasks_per_stage,
                     iterations=args.iterations, heldout=args.heldout, heldout_min_length=args.heldout_min_length,
                     warmup_templates=args.warmup_templates, seed=args.seed,
                     heldout_seeds=args.heldout_seeds, heldout_apps=tuple(a for a in args.heldout_apps.split(",") if a))
    t0 = time.perf_counter()
    with Store.open(work / "store", create=True, durable=False) as store:
        results = Loop(store, work / "out", cfg, log=lambda m: print(m, flush=True)).run()
    wall = time.perf_counter() - t0
    png = plot(results, work / "out" / "loop.png")
    tab = table(results)
    print(tab)

    def msr(r, group):
        return r.evaluation.get("groups", {}).get(group, {}).get("msr")

    verdicts = []
    for group, name in (("templates", "held-out templates"), ("app", f"held-out app ({', '.join(cfg.heldout_apps)})")):
        series = [msr(r, group) for r in results]
        if not series or series[0] is None:
            continue
        rising = all(b > a for a, b in zip(series, series[1:]))
        gain = series[-1] - series[0]
        verdicts.append(f"* {name}, {results[0].evaluation['groups'][group]['tasks']} tasks: MSR "
                        f"{' → '.join(f'{100 * v:.1f}' for v in series)} % ({100 * gain:+.1f} points; target: rising "
                        f"at every stage and ≥ +15: {'met' if rising and gain >= 0.15 else 'not met'}).")
    lengths = sorted({t["length"] for t in results[0].evaluation["per_task"]})
    body = f"""`{command_line()}` — {wall / 60:.1f} min; held-out template tasks of
{lengths} steps, {cfg.tasks_per_stage} generated intents per mining stage, {cfg.iterations} MCTS
iterations per tree, K = {cfg.k}, CPU scorers (warm-up = the hand-set weights trained on the
reference solutions of {cfg.warmup_templates} disjoint templates, none touching \
{', '.join(cfg.heldout_apps) or 'a held-out app'}).

{tab}

{chr(10).join(verdicts)}
* judge acc + / − : the process scorer's accuracy on held-out valid / invalid samples
  (the screens after reference steps / after the agent's best wrong option), paper figure 6.
* step acc: the share of held-out reference steps whose action the scorer ranks first.
* plot: `{png}` (not committed).
"""
    if not args.no_write:
        write_section("Model-in-the-loop", body)
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
