"""Export throughput: trajectories per second for 10,000 trajectories, against a baseline.

The store: a few trees mined on the virtual phone (offline agents, siblings explored so
that wrong branches exist), replicated under new tree ids until it holds at least 10,000
success trajectories (:func:`dataset.replicate.replicate_store`: the same events, the same
real screenshot and UI blobs).  Baseline, in the same run: ``SELECT * FROM trajectories``
(the success rows) fetched and written to a file with ``json.dumps``, one row a line —
what a hand-written export would do before it copies a single image or parses a UI tree.

    python bench/bench_export.py            # writes the "Export" section of docs/BENCHMARKS.md
    python bench/bench_export.py --target 2000 --no-write
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _report import command_line, write_section  # noqa: E402

TASKS = ("settings.wifi", "notes.pin_note", "settings.bluetooth")


def mine(store_dir: Path) -> None:
    from environments.phone import instantiate
    from m2store import Store
    from miner import config as mconfig
    from miner.search import SearchConfig
    from miner.session import MiningSession

    cfg = mconfig.MiningConfig(search=SearchConfig(k=3, iterations=12, stop_on_success=False), seed=1)
    with Store.open(store_dir, durable=False) as store:
        session = MiningSession(store, mconfig.build_environment(cfg), mconfig.build_agents(cfg), cfg.search, seed=1)
        for i, t in enumerate(TASKS):
            session.mine(instantiate(t, seed=1 + i))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--target", type=int, default=10_000, help="success trajectories to export")
    ap.add_argument("--no-write", action="store_true", help="print, do not update docs/BENCHMARKS.md")
    args = ap.parse_args()

    from dataset import ExportOptions
    from dataset.export import export
    from dataset.replicate import replicate_store
    from m2store import Store
    from m2store.projections import refresh

    tmp = Path(tempfile.mkdtemp(prefix="m2-bench-export-"))
    try:
        store_dir = tmp / "store"
        t0 = time.perf_counter()
        mine(store_dir)
        with Store.open(store_dir) as store:
            refresh(store)
            (per_copy,), = store.con.execute("SELECT count(*) FROM trajectories WHERE status = 'success'").fetchall()
        copies = max(0, -(-args.target // per_copy) - 1)
        replicate_store(store_dir, copies)
        with Store.open(store_dir) as store:
            refresh(store)
            store.make_read_only()
            (n,), = store.con.execute("SELECT count(*) FROM trajectories WHERE status = 'success'").fetchall()
            (trees,), = store.con.execute("SELECT count(*) FROM proj_trees").fetchall()
            setup_s = time.perf_counter() - t0

            t = time.perf_counter()
            cur = store.con.execute("SELECT * FROM trajectories WHERE status = 'success' ORDER BY tree_id, node_id")
            cols = [d[0] for d in cur.description]
            with open(tmp / "baseline.jsonl", "w") as f:
                for row in cur.fetchall():
                    f.write(json.dumps(dict(zip(cols, row)), default=str) + "\n")
            base_s = time.perf_counter() - t

            rows = []
            for fmt in ("jsonl", "trl-sft", "trl-dpo", "judge", "androidcontrol"):
                t = time.perf_counter()
                rep = export(store, fmt, tmp / fmt, ExportOptions())
                s = time.perf_counter() - t
                assert rep.trajectories == n, (rep.trajectories, n)
                recs = sum(rep.records.values())
                rows.append((fmt, s, recs))
                shutil.rmtree(tmp / fmt)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    lines = [f"Store: {trees:,} trees ({len(TASKS)} mined on the virtual phone, replicated), "
             f"{n:,} success trajectories; built in {setup_s:.0f} s.",
             "",
             "| what | time | trajectories / s | records | vs baseline |",
             "| --- | ---: | ---: | ---: | ---: |",
             f"| baseline: `SELECT * FROM trajectories` (success rows) + `json.dumps` to a file | {base_s:.2f} s | "
             f"{n / base_s:,.0f} | {n:,} | 1.00x |"]
    for fmt, s, recs in rows:
        lines.append(f"| `m2 export {fmt}` (library call; screenshots copied, UI parsed, prompts built) | {s:.2f} s | "
                     f"{n / s:,.0f} | {recs:,} | {base_s / s:.2f}x |")
    lines += ["", "Each export reads the log, joins thoughts and wrong branches, copies each distinct "
              "screenshot once, and writes in a temporary directory renamed into place.",
              "", f"Command: `{command_line()}`"]
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        write_section("Export", body)


if __name__ == "__main__":
    main()
