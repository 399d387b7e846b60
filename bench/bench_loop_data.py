"""What the model-in-the-loop's data can teach the CPU scorers: the same learner trained on the
warm-up data alone, on the warm-up data plus everything a loop mined, and on the warm-up data
plus in-distribution demonstrations (the ceiling), measured on the loop's held-out tasks.

    python bench/bench_loop_data.py --iterations 40                        # the documented run
    python bench/bench_loop_data.py --tasks-per-stage 10 --seeds 1         # a smoke run

It runs the loop's mining stages (trainer/loop.py, ``basic,complex,recycled``) in a fresh store,
then trains the action and process scorers exactly as the loop retrains them (from the hand-set
weights, warm start's recipe) on:

* **warm-up**: the reference solutions of the warm-up templates (the loop's warm-up model);
* **warm-up + mined**: plus every tree the loop mined (success paths and the trajectories the
  recycler verified in them, loop-erased) — what the loop's last stage trains on;
* **warm-up + ceiling**: plus the reference solutions of the held-out templates at *other*
  seeds than the evaluated ones — the demonstrations an ideal loop would have mined; no loop
  can do better with this learner, so this row says whether the learner or the data limits it.

Per variant: the share of held-out reference steps whose action the scorer ranks first, and
the mining success ratio confirmed by ground truth, on the held-out templates and the held-out
app's templates (each at ``--seeds`` seeds from 1000), at the loop's search budget.  Written
to the "Model-in-the-loop: what the data teaches" section of docs/BENCHMARKS.md.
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

from environments.phone import instantiate  # noqa: E402
from evaluation.ground_truth import confirmed  # noqa: E402
from m2agents.offline.features import HAND_JUDGE_WEIGHTS, HAND_WEIGHTS  # noqa: E402
from m2store import Store  # noqa: E402
from trainer import scorers as S  # noqa: E402
from trainer.loop import Loop, LoopConfig, group_of, heldout_tasks, warmup_tasks  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks-per-stage", type=int, default=40)
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--heldout", type=int, default=8)
    ap.add_argument("--warmup-templates", type=int, default=16)
    ap.add_argument("--heldout-apps", default="maps")
    ap.add_argument("--seeds", type=int, default=3, help="evaluated seeds per held-out template (from 1000)")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    cfg = LoopConfig(stages=("basic", "complex", "recycled"), tasks_per_stage=args.tasks_per_stage,
                     iterations=args.iterations, heldout=args.heldout, warmup_templates=args.warmup_templates,
                     heldout_apps=tuple(a for a in args.heldout_apps.split(",") if a))
    work = Path(tempfile.mkdtemp(prefix="m2-bench-loop-data-"))
    t0 = time.perf_counter()
    try:
        with Store.open(work / "store", create=True, durable=False) as store:
            loop = Loop(store, work / "out", cfg, log=lambda m: None)
            results = loop.run()
            held = heldout_tasks(cfg)
            evaluated = [instantiate(t.template, 1000 + s) for t in held for s in range(args.seeds)]
            ceiling = [instantiate(t.template, s) for t in held for s in range(3)]
            warm = loop._warmup_data(held)
            n_warm = len(warmup_tasks(cfg, held))
            mined = S.Dataset()
            for tid in loop._mined_trees():
                mined.extend(loop._tree_data(tid))
            ref = {g: S.from_reference([t for t in evaluated if group_of(t, cfg) == g], reader=loop.reader,
                                       judge=False).decisions for g in ("templates", "app")}
            variants = {"warm-up": S.Dataset().extend(warm),
                        "warm-up + mined": S.Dataset().extend(warm).extend(mined),
                        "warm-up + ceiling": S.Dataset().extend(warm).extend(
                            S.from_reference(ceiling, reader=loop.reader, max_negatives=40, judge_negatives=3))}
            rows = []
            for name, data in variants.items():
                inf, _ = S.train_infer(data.decisions, HAND_WEIGHTS, loop._hyper(64))
                jud, _ = S.train_judge(data.judge, HAND_JUDGE_WEIGHTS, loop._hyper(0))
                slug = name.replace(" + ", "-").replace(" ", "")
                models = {"infer": str(S.save(inf, "infer", work / slug / "infer.pt")),
                          "judge": str(S.save(jud, "judge", work / slug / "judge.pt"))}
                summary = loop._mine(f"data-{slug}-eval", evaluated, models)
                row = {"variant": name, "decisions": len(data.decisions)}
                for group in ("templates", "app"):
                    trees = [tr for tr in summary.trees if group_of(tr.task, cfg) == group]
                    folded = [(store.fold(tr.tree_id), tr.task) for tr in trees]
                    ok = sum(any(confirmed(state, n, task) for n in state.successes) for state, task in folded)
                    row[group] = (S.decision_accuracy(inf, ref[group]), ok, len(trees))
                rows.append(row)
                print(row, flush=True)
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(work, ignore_errors=True)
    mined_n = sum(r.mined.get("trees", 0) for r in results)
    lines = ["| trained on | decisions | step acc, templates | MSR, templates | step acc, app | MSR, app |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        (sa, oa, na), (sb, ob, nb) = r["templates"], r["app"]
        lines.append(f"| {r['variant']} | {r['decisions']:,} | {100 * sa:.1f}% | {oa}/{na} | "
                     f"{100 * sb:.1f}% | {ob}/{nb} |")
    body = f"""`{command_line()}` — {wall / 60:.1f} min; the loop mined {mined_n} trees
({cfg.tasks_per_stage} intents per stage, {cfg.iterations} iterations); held-out: {cfg.heldout} templates
× {args.seeds} seeds and the templates of {', '.join(cfg.heldout_apps)} × {args.seeds} seeds \
(>= {cfg.heldout_min_length} steps),
mined at {cfg.iterations} iterations, K = {cfg.k}; warm-up = reference solutions of
{n_warm} disjoint templates; the same learner (from the hand-set weights,
64 hidden units) in every row.

{chr(10).join(lines)}
"""
    print(body)
    if not args.no_write:
        write_section("Model-in-the-loop: what the data teaches", body)


if __name__ == "__main__":
    main()
