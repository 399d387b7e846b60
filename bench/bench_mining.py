"""Mining on the virtual phone with the embedded offline agents: the new agents against the
agents of a baseline revision, side by side, and a leave-apps-out split.

    python bench/bench_mining.py                         # every template x seeds 0 1 2, both agent sets
    python bench/bench_mining.py --templates 12 --quick  # a smoke run (not written to the docs)

Per task-length band (1-3, 4-6, 7-9, 10-12, 13-15): the mining success ratio (a tree that
found a success within the budget), the data quality (mined successes the phone's ground
truth confirms), the JudgeAgent's success precision, model calls and environment steps per
mined trajectory; and the agents' own cost per MCTS iteration (median, one torch thread).
The two agent sets run in one process, task by task in alternating order, after the
embedding model is loaded and warmed once.  The search is ``miner.search`` exactly as
``m2 mine`` runs it, kept in memory (``miner.scratch``: no event log, no painted
screenshots: the offline agents read the UI tree only).

Leave-apps-out (``--leave-out``): the action scorer is warm-started on the reference solutions
of every template that touches none of the held-out apps, and mining success is measured on
the templates of the held-out apps, against the hand-set weights and the shipped weights.
Writes the "Mining" section of docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import command_line, write_section  # noqa: E402

from evaluation.ground_truth import confirmed  # noqa: E402
from miner import scratch  # noqa: E402
from miner.search import Agents, SearchConfig  # noqa: E402

BANDS = ((1, 3), (4, 6), (7, 9), (10, 12), (13, 15))
BASELINE = "dd0e6a8"  # the agents before this change (the package m2agents/offline/)


def band_of(length: int) -> str:
    return next(f"{lo}-{hi}" for lo, hi in BANDS if lo <= length <= hi)


def baseline_module(rev: str):
    """The offline agents of revision ``rev``, imported from git under another name: the one
    module ``m2agents/offline.py`` of older revisions, or the package ``m2agents/offline/``
    (its modules copied with their imports of one another renamed, and its ``weights.json``)."""
    def show(path: str) -> subprocess.CompletedProcess:
        return subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"], capture_output=True)

    tmp = Path(tempfile.mkdtemp(prefix="m2-baseline-"))
    single = show("m2agents/offline.py")
    if single.returncode == 0:
        path = tmp / "offline_baseline.py"
        path.write_bytes(single.stdout)
    else:
        names = subprocess.run(["git", "-C", str(ROOT), "ls-tree", "--name-only", f"{rev}:m2agents/offline"],
                               check=True, capture_output=True, text=True).stdout.split()
        pkg = tmp / "offline_baseline"
        pkg.mkdir()
        for name in names:
            data = show(f"m2agents/offline/{name}").stdout
            if name.endswith(".py"):
                data = data.replace(b"m2agents.offline.", b"offline_baseline.")
            (pkg / name).write_bytes(data)
        path = pkg / "__init__.py"
    sys.path.insert(0, str(tmp))
    spec = importlib.util.spec_from_file_location(
        "offline_baseline", path,
        submodule_search_locations=None if single.returncode == 0 else [str(path.parent)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up while it is being defined
    spec.loader.exec_module(mod)
    return mod


def agents_of(module, k: int, *, learned: dict | None = None) -> Agents:
    """The agents of ``module`` with its shipped weights, or with ``learned`` ones (as
    ``trainer.scorers.warm_start`` returns them: linear weights and hidden layers)."""
    if learned is None:
        infer, orchestra, judge = module.offline_agents()
    else:
        from m2agents.embedding import get_embedder

        inf, jud = learned["infer"], learned["judge"]
        scorer = module.ResidualScorer(dict(zip(inf["features"], inf["weights"])), inf.get("hidden"))
        emb = get_embedder()
        infer = module.OfflineInferAgent(0, scorer=scorer, embedder=emb)
        orchestra = module.OfflineOrchestraAgent(scorer=scorer, embedder=emb)
        judge = module.OfflineJudgeAgent(embedder=emb, scorer=scorer,
                                         weights=dict(zip(jud["features"], jud["weights"])),
                                         hidden=jud.get("hidden"))
    return Agents(infer=[(infer, k)], orchestra=orchestra, judge=judge)


def mine_one(task, agents: Agents, config: SearchConfig) -> dict:
    from environments.phone import VirtualPhone

    phone = VirtualPhone(seed=task.seed)
    phone.renderer.encode = lambda ops: b""  # the offline agents never look at pixels
    t0 = time.perf_counter()
    got = scratch.mine(task, phone, agents, config, seed=0)
    tree = got.tree
    ok = [bool(confirmed(tree, nid, task)) for nid in tree.successes]
    return {"task": task.task_id, "app": task.app, "length": task.length, "success": bool(tree.successes),
            "confirmed": sum(ok), "mined": len(ok), "model_calls": tree.model_calls, "env_steps": tree.env_steps,
            "iterations": tree.iterations, "agent_s": got.agent_s, "wall_s": time.perf_counter() - t0}


def per(total: float, n: int) -> str:
    return f"{total / n:,.0f}" if n else f"∞ (≥{total:,.0f})"


def band_table(rows_by_set: dict[str, list[dict]]) -> list[str]:
    out = ["| band | agents | trees | mining success | data quality | judge precision | model calls / mined | "
           "env steps / mined |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for lo, hi in BANDS:
        for name, rows in rows_by_set.items():
            rs = [r for r in rows if lo <= r["length"] <= hi]
            if not rs:
                continue
            wins = sum(r["success"] for r in rs)
            good = sum(r["success"] and r["confirmed"] > 0 for r in rs)
            mined, conf = sum(r["mined"] for r in rs), sum(r["confirmed"] for r in rs)
            out.append(f"| {lo}-{hi} | {name} | {len(rs)} | {wins / len(rs):.0%} ({wins}) | "
                       f"{f'{conf / mined:.0%} ({conf}/{mined})' if mined else 'n/a'} | "
                       f"{f'{good / wins:.0%}' if wins else 'n/a'} | "
                       f"{per(sum(r['model_calls'] for r in rs), good)} | "
                       f"{per(sum(r['env_steps'] for r in rs), good)} |")
    return out


def summary_line(name: str, rows: list[dict]) -> str:
    short = [r for r in rows if r["length"] <= 9]
    long = [r for r in rows if r["length"] >= 10]
    mined = sum(r["mined"] for r in rows)
    conf = sum(r["confirmed"] for r in rows)
    cost = [s for r in rows for s in r["agent_s"]]
    return (f"{name}: mining success {sum(r['success'] for r in short)}/{len(short)} "
            f"({sum(r['success'] for r in short) / max(len(short), 1):.0%}) on <= 9 steps, "
            f"{sum(r['success'] for r in long)}/{len(long)} "
            f"({sum(r['success'] for r in long) / max(len(long), 1):.0%}) "
            f"on >= 10 steps; data quality {conf}/{mined} ({conf / max(mined, 1):.0%}); agents' cost per iteration "
            f"median {statistics.median(cost) * 1000:.0f} ms (mean {statistics.fmean(cost) * 1000:.0f} ms, "
            f"{len(cost)} iterations)")


def targets_line(rows: list[dict]) -> str:
    """Issue 13's targets against the new agents' figures, each met or not."""
    short = [r for r in rows if r["length"] <= 9]
    long = [r for r in rows if r["length"] >= 10]
    wins = [r for r in rows if r["success"]]
    mined, conf = sum(r["mined"] for r in rows), sum(r["confirmed"] for r in rows)
    figures = [("mining success <= 9 steps", sum(r["success"] for r in short) / max(len(short), 1), 0.90),
               ("mining success >= 10 steps", sum(r["success"] for r in long) / max(len(long), 1), 0.60),
               ("data quality", conf / max(mined, 1), 0.97),
               ("judge precision", sum(r["confirmed"] > 0 for r in wins) / max(len(wins), 1), 0.97)]
    return "Targets (issue 13): " + "; ".join(
        f"{name} {v:.0%} (target >= {t:.0%}: {'met' if v >= t else 'not met'})" for name, v, t in figures) + "."


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--templates", type=int, default=0, help="only the first N templates (0: all)")
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--k", type=int, default=4)
    ap.add_argument("--max-depth", type=int, default=15)
    ap.add_argument("--c", type=float, default=SearchConfig().c, help="UCT exploration constant (the search default)")
    ap.add_argument("--baseline", default=BASELINE, help="git revision of the agents to compare with ('' : none)")
    ap.add_argument("--leave-out", nargs="*", default=["maps", "music"], help="apps held out of the warm start")
    ap.add_argument("--quick", action="store_true", help="do not write docs/BENCHMARKS.md")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from environments.phone import TASKS, instantiate
    from m2agents import offline
    from m2agents.embedding import get_embedder

    emb = get_embedder()
    emb.similarity("warm up", ["the model", "loads once, before any timing"])
    config = SearchConfig(k=args.k, iterations=args.iterations, max_depth=args.max_depth, c=args.c)
    templates = list(TASKS)[: args.templates or None]
    tasks = [instantiate(t, s) for t in templates for s in args.seeds]
    sets = {"new": agents_of(offline, args.k)}
    if args.baseline:
        sets[f"baseline {args.baseline}"] = agents_of(baseline_module(args.baseline), args.k)
    rows: dict[str, list[dict]] = defaultdict(list)
    t0 = time.perf_counter()
    for i, task in enumerate(tasks):
        order = list(sets.items()) if i % 2 == 0 else list(sets.items())[::-1]
        for name, agents in order:
            r = mine_one(task, agents, config)
            rows[name].append(r)
            print(f"{name:>18} {'ok' if r['success'] and r['confirmed'] else 'FP' if r['success'] else '--'} "
                  f"{task.task_id:40s} L{task.length:<2} it={r['iterations']}", flush=True)
    body = "\n".join(band_table(rows)) + "\n\n" + "\n\n".join(summary_line(n, rs) for n, rs in rows.items())
    body += "\n\n" + targets_line(rows["new"])

    if args.leave_out:
        from trainer.scorers import reference_tasks, warm_start

        held = [t for t in tasks if TASKS[t.template].touched & set(args.leave_out)]
        learned = warm_start(reference_tasks([3, 4, 5], exclude_apps=args.leave_out))
        F = offline.features
        hand = {"infer": {"features": list(F.FEATURES), "weights": [F.HAND_WEIGHTS[n] for n in F.FEATURES]},
                "judge": {"features": list(F.JUDGE_FEATURES),
                          "weights": [F.HAND_JUDGE_WEIGHTS[n] for n in F.JUDGE_FEATURES]}}
        lao = {"warm-started without the held-out apps": agents_of(offline, args.k, learned=learned),
               "hand-set weights (linear)": agents_of(offline, args.k, learned=hand),
               "shipped weights (all apps, seeds 3-5)": sets["new"]}
        lrows: dict[str, list[dict]] = defaultdict(list)
        for task in held:
            for name, agents in lao.items():
                if name.startswith("shipped"):
                    lrows[name].append(next(r for r in rows["new"] if r["task"] == task.task_id))
                else:
                    lrows[name].append(mine_one(task, agents, config))
        lines = ["| held-out apps | weights | trees | mining success <= 9 steps | >= 10 steps | data quality |",
                 "| --- | --- | --- | --- | --- | --- |"]
        for name, rs in lrows.items():
            short = [r for r in rs if r["length"] <= 9]
            long = [r for r in rs if r["length"] >= 10]
            mined, conf = sum(r["mined"] for r in rs), sum(r["confirmed"] for r in rs)
            lines.append(f"| {', '.join(args.leave_out)} | {name} | {len(rs)} | "
                         f"{sum(r['success'] for r in short)}/{len(short)} | "
                         f"{sum(r['success'] for r in long)}/{len(long)} | "
                         f"{f'{conf}/{mined}' if mined else 'n/a'} |")
        body += ("\n\nLeave-apps-out: the action scorer and the process model warm-started on the reference "
                 "solutions (seeds 3-5; the process model also on search trees of seed 3) of the "
                 f"{learned['trained_on']['templates']} templates that touch none of {', '.join(args.leave_out)}; "
                 f"mining measured on the {len(held)} held-out trees.\n\n" + "\n".join(lines))
    body += (f"\n\nSettings: K={args.k}, c={args.c}, {args.iterations} iterations, depth limit {args.max_depth}, "
             f"{len(templates)} templates x seeds {' '.join(map(str, args.seeds))}; one torch thread; "
             f"{time.perf_counter() - t0:.0f} s.\n\nCommand: `{command_line()}`\n")
    print(body)
    if not args.quick:
        write_section("Mining", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
