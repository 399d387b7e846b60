"""Event-log benchmarks: append, fold, projection refresh, replay, aggregate query.

    python bench/bench_store.py            # full size (1e6 events for the aggregate)
    python bench/bench_store.py --quick    # small sizes, for a smoke run

Each figure is printed beside a baseline measured in the same run and written to the
"Event log" section of docs/BENCHMARKS.md with the command that produced it.
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import duckdb  # noqa: E402
from _report import command_line, write_section  # noqa: E402

from m2store import Store  # noqa: E402
from m2store.projections import refresh  # noqa: E402
from m2store.reducer import fold  # noqa: E402
from m2store.replay import frames  # noqa: E402
from m2store.store import Store as _Store  # noqa: E402
from m2store.store import _arrow_batch, known_migrations
from m2store.synthetic import tree_batches  # noqa: E402


def timed(fn, *a, **kw):
    t = time.perf_counter()
    out = fn(*a, **kw)
    return time.perf_counter() - t, out


def events_of(seed: int, iterations: int, k: int = 4):
    return [ev for b in tree_batches(random.Random(seed), iterations, k=k) for ev in b]


def chunk(seq, n):
    return [seq[i:i + n] for i in range(0, len(seq), n)]


def raw_db(path: Path) -> duckdb.DuckDBPyConnection:
    con = duckdb.connect(str(path))
    con.execute(known_migrations()[0].sql)
    return con


def raw_append(con, stream, batches):
    """Baseline: the same rows, the same table and constraints, one Arrow insert + commit per batch."""
    v, seq = 0, 1
    for b in batches:
        table = _arrow_batch(stream, v, seq, _Store.prepare(b), None)
        con.execute("BEGIN TRANSACTION")
        con.register("b", table)
        con.execute("INSERT INTO events SELECT seq, CAST(event_id AS UUID), stream_id, version, type, "
                    "schema_version, CAST(payload AS JSON), recorded_at, run_id FROM b")
        con.execute("COMMIT")
        con.unregister("b")
        v += len(b)
        seq += len(b)


def m2_append(store, stream, batches):
    v = 0
    for b in batches:
        v = store.append(stream, v, b).version


def _rounds(tmp: Path, name: str, batches, rounds: int) -> tuple[float, float]:
    """Median seconds (raw, m2) over ``rounds`` rounds, each on fresh files, after one
    warm-up round of each; the order of the two alternates from round to round, so neither
    is always the one that runs cold or second."""
    raw_times, m2_times = [], []

    def raw(i):
        return timed(raw_append, raw_db(tmp / f"{name}-raw{i}.duckdb"), "t", batches)[0]

    def ours(i):
        store = Store.open(tmp / f"{name}-m2-{i}")
        try:
            return timed(m2_append, store, "t", batches)[0]
        finally:
            store.close()

    raw("warm"), ours("warm")
    for i in range(rounds):
        if i % 2 == 0:
            raw_times.append(raw(i))
            m2_times.append(ours(i))
        else:
            m2_times.append(ours(i))
            raw_times.append(raw(i))
    return statistics.median(raw_times), statistics.median(m2_times)


def bench_append(tmp: Path, n_events: int, rounds: int, lines: list[str]) -> None:
    evs = events_of(1, n_events // 6)[:n_events]
    batches = chunk(evs, 10)
    raw_t, m2_t = _rounds(tmp, "batched", batches, rounds)
    n = len(evs)
    lines.append(f"| append, batches of 10 (durable commit each; median of {rounds} rounds, order alternated, "
                 f"both warmed up) | {n / m2_t:,.0f} events/s | raw Arrow insert, same rows and batches: "
                 f"{n / raw_t:,.0f} events/s | {raw_t / m2_t:.0%} of raw (target >= 50%) |")
    bulk = events_of(2, 20000)
    raw_t, m2_t = _rounds(tmp, "bulk", [bulk], rounds)
    lines.append(f"| append, one bulk batch of {len(bulk):,} (median of {rounds} rounds) | "
                 f"{len(bulk) / m2_t:,.0f} events/s | raw Arrow insert: {len(bulk) / raw_t:,.0f} events/s | "
                 f"{raw_t / m2_t:.0%} of raw |")


def build_tree(store: Store, tree_id: str, nodes: int, seed: int) -> int:
    """Append iterations until the tree has at least ``nodes`` nodes; returns events."""
    batches = []
    made = 1
    for b in tree_batches(random.Random(seed), 10**9, k=4, p_success=0.0, finish=False):
        batches.append(b)
        made += sum(len(e.children) for e in b if e.TYPE == "children_created")
        if made >= nodes:
            break
    flat = [e for b in batches for e in b]
    for part in chunk(flat, 50_000):
        store.append(tree_id, store.stream_version(tree_id), part)
    return len(flat)


def bench_fold_replay(tmp: Path, lines: list[str]) -> None:
    store = Store.open(tmp / "s3", durable=False)
    n = build_tree(store, "t-big", 10_000, 3)
    load_t, evs = timed(store.events, "t-big")
    fold_t, state = timed(fold, evs, "t-big")
    lines.append(f"| fold | {n / fold_t:,.0f} events/s ({n:,} events, {len(state.nodes):,} nodes) | "
                 f"reading them from DuckDB: {n / load_t:,.0f} events/s | target >= 200,000/s |")
    replay_t, fr = timed(lambda: sum(1 for _ in frames(store, "t-big")))
    lines.append(f"| replay of a {len(state.nodes):,}-node tree (state after every event) | "
                 f"{replay_t:.2f} s for {fr:,} frames | load + plain fold: {load_t + fold_t:.2f} s | target <= 1 s |")
    store.close()
    env = {**os.environ, "M2_STORE": str(tmp / "s3")}
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "m2", "replay", "t-big", "--json"], env=env, check=True,
                   stdout=subprocess.DEVNULL)
    cli_t = time.perf_counter() - t
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "m2", "sql", "select 1"], env=env, check=True, stdout=subprocess.DEVNULL)
    base_t = time.perf_counter() - t
    lines.append(f"| `m2 replay t-big --json` end to end (process start, snapshot-free open, JSON out) | "
                 f"{cli_t:.2f} s | `m2 sql 'select 1'` (start-up alone): {base_t:.2f} s | |")


def bench_refresh(tmp: Path, lines: list[str]) -> None:
    store = Store.open(tmp / "s4", durable=False)
    for i in range(20):
        build_tree(store, f"t-{i}", 500, 100 + i)
    full_t, res = timed(refresh, store)
    times = []
    for round_ in range(5):  # 1,000 new events each time, as a miner appends them
        more = []
        for b in tree_batches(random.Random(999 + round_), 10**9, k=4, finish=False):
            more.extend(b)
            if len(more) >= 1000:
                break
        store.append(f"t-new{round_}", 0, more[:1000])
        inc_t, inc = timed(refresh, store)
        assert inc.events == 1000
        times.append(inc_t)
    med = sorted(times)[len(times) // 2]
    lines.append(f"| projection refresh of 1,000 new events (median of 5; first {times[0] * 1000:.0f} ms) | "
                 f"{med * 1000:.1f} ms | full rebuild of {res.events:,} events: {full_t * 1000:.0f} ms | "
                 "target <= 50 ms |")
    store.close()


def bench_aggregate(tmp: Path, n_events: int, lines: list[str]) -> None:
    store = Store.open(tmp / "s5", durable=False)
    total, i = 0, 0
    t0 = time.perf_counter()
    while total < n_events:
        total += build_tree(store, f"t-{i}", 2000, 1000 + i)
        i += 1
    gen_t = time.perf_counter() - t0
    q = ("SELECT type, count(*) AS events, avg(CAST(payload ->> '$.reward' AS DOUBLE)) AS mean_reward "
         "FROM events GROUP BY type ORDER BY events DESC")
    agg_t, (_cols, rows) = timed(store.sql, q)
    judged_t, _ = timed(store.sql, "SELECT status, count(*), avg(reward) FROM judgments GROUP BY status")
    base_t, _ = timed(store.sql, "SELECT type, count(*) FROM events GROUP BY type")
    lines.append(f"| aggregate over {total:,} events (GROUP BY type, mean of a JSON field) | {agg_t * 1000:.0f} ms | "
                 f"GROUP BY type without touching the payload: {base_t * 1000:.0f} ms | "
                 f"`judgments` view aggregate: {judged_t * 1000:.0f} ms; generating + appending: {gen_t:.0f} s |")
    store.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--events", type=int, default=None, help="events for the aggregate query")
    ap.add_argument("--rounds", type=int, default=5, help="measured rounds of each append benchmark")
    args = ap.parse_args()
    n_agg = args.events or (50_000 if args.quick else 1_000_000)
    tmp = Path(tempfile.mkdtemp(prefix="m2-bench-"))
    lines = ["| what | m2 | baseline (same run) | note |", "| --- | --- | --- | --- |"]
    try:
        bench_append(tmp, 1000 if args.quick else 5_000, max(args.rounds, 1), lines)
        bench_fold_replay(tmp, lines)
        bench_refresh(tmp, lines)
        bench_aggregate(tmp, n_agg, lines)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    load = os.getloadavg()[0]
    body = "\n".join(lines) + (f"\n\nLoad average at the end of the run: {load:.1f} on {os.cpu_count()} cores "
                                "(other jobs share this machine: compare ratios, not absolute rates, across runs)."
                                f"\n\nCommand: `{command_line()}`\n")
    print(body)
    write_section("Event log", body)


if __name__ == "__main__":
    main()
