"""Intent recycling on the virtual phone: recycled trajectories per tree, their correctness
against the phone's ground truth, and intent diversity.

    python bench/bench_recycle.py                 # 40 tasks (20 templates x 2 seeds) over 9 apps
    python bench/bench_recycle.py --tasks 6       # a smoke run

Mines the tasks with the offline agents (M² variant) at the default search budget (K = 4,
40 iterations, depth 15, stop on success: the trees `m2 mine` gives, so recycling is
measured on what a user recycles; the offline agents mine a tree in ~3 s here, so 40 tasks
stay near two minutes on this 2-core machine), recycles every finished tree with the
offline filter, describer and judge, then replays each recycled path on a fresh phone and
applies the correctness rule of :mod:`evaluation.recycling`.  Baselines in the same run: the
trajectories the mining gives without recycling (one per successful tree), and the recycler
of an earlier commit (``--baseline-rev``, by default the one before issue 13's item 6) run on
a copy of the same mined trees (``git archive`` of that commit, in a subprocess; counts only,
no timing is compared).  Writes the
"Recycling" section of docs/BENCHMARKS.md and the t-SNE picture docs/recycling_tsne.png.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import command_line, write_section  # noqa: E402

from environments.phone import instantiate  # noqa: E402
from evaluation.diversity import IntentSets, intent_sets, measure, tsne_plot  # noqa: E402
from evaluation.recycling import check  # noqa: E402
from m2store import Store  # noqa: E402
from m2store.projections import refresh, verify  # noqa: E402
from miner import config as mconfig  # noqa: E402
from miner.session import MiningSession  # noqa: E402
from recycler import events as recycling_events  # noqa: E402
from recycler.recycle import RecycleConfig, Recycler  # noqa: E402

DOCS = Path(__file__).resolve().parent.parent / "docs"
TEMPLATES = (
    "settings.wifi", "settings.bluetooth", "settings.dark", "settings.font_size", "messages.send_message",
    "messages.delete_conversation", "contacts.favourite", "music.play_song", "music.like_song", "shop.add_to_cart",
    "shop.wishlist", "notes.pin_note", "notes.delete_note", "maps.save_place", "mail.archive", "calendar.delete_event",
    "settings.dnd", "music.pause", "contacts.delete_contact", "shop.remove_from_cart",
)


# the recycler as it was before issue 13 (item 6) made it keep multi-step paths: the baseline
# that runs on a copy of the same mined trees (git archive of that commit, in a subprocess)
PREVIOUS = "7007740"
_RECYCLE_CHILD = """
import json, sys
from m2store import Store
from recycler import events
from recycler.recycle import Recycler
with Store.open(sys.argv[1]) as store:
    Recycler(store).run()
    print(json.dumps([[t, n, i] for t in store.tree_ids()
                      for n, i in events.fold(store.events(t), t).recycled.items()]))
"""


def previous_recycler(rev: str, store_dir: Path, tmp: Path) -> list[tuple[str, int, str]] | str:
    """(tree, node, intent) of what the recycler of commit ``rev`` recycles from ``store_dir``, or
    the one line saying why it could not run."""
    code = tmp / f"recycler-{rev}"
    code.mkdir()
    root = Path(__file__).resolve().parent.parent
    try:
        archive = subprocess.run(["git", "-C", str(root), "archive", rev], capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(code)], input=archive, check=True)
        out = subprocess.run([sys.executable, "-c", _RECYCLE_CHILD, str(store_dir)], cwd=code, capture_output=True,
                             text=True, check=True, env={**os.environ, "PYTHONPATH": str(code)})
    except (OSError, subprocess.CalledProcessError) as e:
        err = getattr(e, "stderr", b"") or b""
        return (f"the recycler of {rev} did not run "
                f"({(err.decode() if isinstance(err, bytes) else err).strip()[-200:] or e})")
    return [(t, int(n), i) for t, n, i in json.loads(out.stdout.strip().splitlines()[-1])]


def _opening(row) -> bool:
    """A one-step recycled path whose intent opens an app ("Open Settings")."""
    return row[2] == 1 and row[3].casefold().startswith(("open ", "launch ", "start "))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", type=int, default=2 * len(TEMPLATES), help="templates in turn, seed + i each")
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--k", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--min-score", type=float, default=0.5)
    ap.add_argument("--keep", type=Path, default=None, help="keep the store here")
    ap.add_argument("--no-write", action="store_true", help="do not touch docs/")
    ap.add_argument("--baseline-rev", default=PREVIOUS,
                    help=f"also recycle a copy of the trees with the recycler of this commit (default {PREVIOUS}, "
                         "the one before issue 13's item 6; '' for none)")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="m2-bench-recycle-"))
    store_dir = args.keep or tmp / "store"
    tasks = [instantiate(TEMPLATES[i % len(TEMPLATES)], seed=args.seed + i) for i in range(args.tasks)]
    cfg = mconfig.MiningConfig(seed=args.seed)
    cfg.search = dataclasses.replace(cfg.search, k=args.k, iterations=args.iterations)
    env = mconfig.build_environment(cfg)
    agents = mconfig.build_agents(cfg)
    t0 = time.perf_counter()
    with Store.open(store_dir, durable=False) as store:
        session = MiningSession(store, env, agents, cfg.search, seed=cfg.seed)
        session.run(tasks, config_record=cfg.to_dict(),
                    progress=lambda i, r: print(f"mined {r.task.task_id:<36} {r.outcome:<9} "
                                                f"{r.iterations:>3} it {r.wall_s:6.1f}s", flush=True))
        mine_s = time.perf_counter() - t0
    baseline_dir = tmp / "baseline-store"
    if args.baseline_rev:
        shutil.copytree(store_dir, baseline_dir)  # the same mined trees, not recycled yet
    with Store.open(store_dir) as store:
        t1 = time.perf_counter()
        rs = Recycler(store, RecycleConfig(min_score=args.min_score)).run(
            progress=lambda tid, s: print(f"recycled {tid}: {s.recycled} so far", flush=True))
        recycle_s = time.perf_counter() - t1
        refresh(store)
        report = verify(store)
        assert report.ok, report.problems[:5]

        ids = store.tree_ids()
        states = {tid: store.fold(tid) for tid in ids}
        finished = [s for s in states.values() if s.finished]
        successful = [s for s in finished if s.successes]
        rows, why_bad, per_tree, by_tree = [], Counter(), Counter(), defaultdict(list)
        kinds = Counter()
        for tid, s in states.items():
            for nid, intent in sorted(recycling_events.load(store, s).recycled.items()):
                v = check(s, nid, intent)
                per_tree[tid] += 1
                kinds["effect" if v.effects else "navigation"] += 1
                rows.append((s.task.get("task_id"), nid, len(s.path_to(nid)) - 1, intent, v.correct, v.why))
                by_tree[tid].append(rows[-1])
                if not v.correct:
                    why_bad[v.why] += 1
        # every generated intent, including those the judge rejected (what the judge saves us from)
        gen_rows = store.sql("SELECT tree_id, node_id, generated_intent, stage FROM recycling "
                             "WHERE generated_intent IS NOT NULL AND generated_intent <> ''")[1]
        gen_ok = Counter()
        for tid, nid, intent, stage in gen_rows:
            v = check(states[tid], nid, intent)
            gen_ok[(stage, v.correct)] += 1
        sets = intent_sets(store)
        DOCS.mkdir(exist_ok=True)
        plot = DOCS / "recycling_tsne.png" if not args.no_write else tmp / "recycling_tsne.png"
        div = tsne_plot(sets, plot, seed=args.seed)
        seen = {x.casefold() for x in sets.original}
        distinct_rec = [x for x in dict.fromkeys(sets.recycled) if x.casefold() not in seen]
        ddiv = measure(IntentSets(list(dict.fromkeys(sets.original)), distinct_rec))[0]
        traj_rows = store.sql("SELECT source, count(*) FROM trajectories WHERE status = 'success' "
                              "GROUP BY 1 ORDER BY 1")[1]
    env.close()
    previous = previous_recycler(args.baseline_rev, baseline_dir, tmp) if args.baseline_rev else "no baseline asked"
    prev_rows = [] if isinstance(previous, str) else [
        (states[t].task.get("task_id"), n, len(states[t].path_to(n)) - 1, i, v.correct, v.why)
        for t, n, i in previous for v in [check(states[t], n, i)]]

    def per_tree_figures(rs_rows) -> tuple[str, str, str, str]:
        """recycled per tree, >= 2 steps per tree, one-step openings, correct."""
        n, f = len(rs_rows), max(len(finished), 1)
        two, op, ok = sum(r[2] >= 2 for r in rs_rows), sum(_opening(r) for r in rs_rows), sum(r[4] for r in rs_rows)
        return (f"{n / f:.2f} ({n})", f"{two / f:.2f} ({two})", f"{op}/{n} = {op / max(n, 1):.0%}",
                f"{ok}/{n} = {ok / max(n, 1):.0%}")

    prev = per_tree_figures(prev_rows) if not isinstance(previous, str) else ("",) * 4
    prev_head = (f"previous recycler ({args.baseline_rev}), same trees" if not isinstance(previous, str)
                 else f"previous recycler: {previous}")

    n_rec = len(rows)
    correct = sum(r[4] for r in rows)
    apps = sorted({t.app for t in tasks})
    lines = [
        f"Command: `{command_line()}`",
        "",
        f"{len(tasks)} tasks over {len(apps)} apps ({', '.join(apps)}), mined with the offline agents "
        f"(M², K = {args.k}, "
        f"{args.iterations} iterations, depth {cfg.search.max_depth}, stop on success) in {mine_s:.0f} s; recycled "
        f"with the offline filter (threshold {args.min_score}), describer and judge in {recycle_s:.0f} s.  The budget "
        "is the default search (what `m2 mine` does), so recycling is measured on the trees a user recycles; "
        "stopping on success keeps the trees small (a 2-step task's tree is its success path and the app opening "
        "before it), which is the hard case for these targets.",
        "",
        f"| measure | with recycling | baseline: mining alone (same run) | {prev_head} | target |",
        "| --- | --- | --- | --- | --- |",
        f"| trajectories with a verified intent | {len(successful) + n_rec} "
        f"({len(successful)} mined + {n_rec} recycled) "
        f"| {len(successful)} (one per successful tree, {len(successful)}/{len(finished)} trees) | | |",
        f"| per finished tree | {(len(successful) + n_rec) / max(len(finished), 1):.2f} | "
        f"{len(successful) / max(len(finished), 1):.2f} | | |",
        f"| recycled trajectories per finished tree | {n_rec / max(len(finished), 1):.2f} "
        f"(min {min((per_tree[s.tree_id] for s in finished), default=0)}, max {max(per_tree.values(), default=0)}) "
        f"| 0 | {prev[0]} | >= 1 (paper: 2) |",
        f"| recycled trajectories of >= 2 steps per finished tree | "
        f"{sum(r[2] >= 2 for r in rows) / max(len(finished), 1):.2f} ({sum(r[2] >= 2 for r in rows)}; trees with one: "
        f"{sum(any(r[2] >= 2 for r in by_tree[s.tree_id]) for s in finished)}/{len(finished)}) | 0 | "
        f"{prev[1]} | >= 1 |",
        "| recycled trajectories by length (steps) | "
        + ", ".join(f"{n}: {c}" for n, c in sorted(Counter(r[2] for r in rows).items())) + " | | "
        + ", ".join(f"{n}: {c}" for n, c in sorted(Counter(r[2] for r in prev_rows).items())) + " | |",
        f"| one-step app openings among the recycled | {sum(_opening(r) for r in rows)}/{n_rec} = "
        f"{sum(_opening(r) for r in rows) / max(n_rec, 1):.0%} | | {prev[2]} | <= 30% |",
        f"| recycled intents correct by the ground-truth rule | {correct}/{n_rec} = {correct / max(n_rec, 1):.0%} "
        f"({kinds['effect']} name an effect, {kinds['navigation']} a navigation; of >= 2 steps "
        f"{sum(r[4] for r in rows if r[2] >= 2)}/{sum(r[2] >= 2 for r in rows)}) | | {prev[3]} | >= 90% |",
        f"| intent dispersion (mean pairwise cosine distance) | {div.dispersion_all:.3f} over "
        f"{div.original + div.recycled} "
        f"intents | {div.dispersion_original:.3f} over {div.original} original intents | | |",
        f"| the same over distinct intents | {ddiv.dispersion_all:.3f} over {ddiv.original + ddiv.recycled} "
        f"({ddiv.recycled} distinct recycled) | {ddiv.dispersion_original:.3f} over {ddiv.original} | | |",
        f"| distinct intents | {div.distinct_all} | {div.distinct_original} | | |",
        "",
        f"Candidates: {rs.candidates} paths considered ({sum(rs.skipped.values())} skipped: "
        + ", ".join(f"{k} {v}" for k, v in sorted(rs.skipped.items())) + f"); {rs.filtered_out} filtered out, "
        f"{rs.generated} intents generated, {rs.recycled} verified by the judge, {sum(rs.rejected.values())} rejected ("
        + (", ".join(f"{k} {v}" for k, v in sorted(rs.rejected.items())) or "none") + ").",
        f"Of the generated intents the judge rejected, {gen_ok[('rejected', True)]} were correct and "
        f"{gen_ok[('rejected', False)]} wrong by the rule; `trajectories` view, status = 'success': "
        + ", ".join(f"{src} {n}" for src, n in traj_rows) + ".",
        "",
        "Correctness rule (docs/RECYCLING.md): the path is replayed on a fresh phone; with effects, the intent names "
        "the last effect's kind and key values and every earlier effect's key values; without, it is a navigation "
        "intent naming the app and screen reached.",
    ]
    if why_bad:
        lines += ["", "Wrong: " + "; ".join(f"{w} ({n})" for w, n in why_bad.most_common(5)) + "."]
    lines += ["", "| task | node | steps | recycled intent | correct |", "| --- | --- | --- | --- | --- |"]
    # the wrong ones first, then the longest (effects before navigation), then by task
    shown = sorted(rows, key=lambda r: (r[4], -r[2], not r[5].startswith("names"), r[0], r[1]))[:20]
    for task, nid, length, intent, ok, why in shown:
        lines.append(f"| {task} | {nid} | {length} | {intent} | {'yes' if ok else 'no: ' + why} |")
    lines += ["", "![t-SNE of original and recycled intents](recycling_tsne.png)"]
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        write_section("Recycling", body)
    if args.keep is None:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
