"""Past one writer (issue 11, docs/SCALING.md): how fast the pool's single writer commits,
and what reading sharded stores together with DuckDB ATTACH costs.

1. Commit rate: ``--producers`` threads hand realistic MCTS iteration batches
   (:func:`m2store.synthetic.tree_batches`, ~8 events each) to one writer over a durable
   store (one transaction and one WAL fsync per iteration), as many devices would: the
   writer thread (:class:`m2store.writer.Writer`) and the writer process
   (:class:`m2store.writer.WriterProcess`, what a pool uses); iterations/s is what one writer
   sustains with nothing else to do.  Baseline: the same batches appended from one thread
   straight to ``Store.append``.
2. Shards: the same events in one store, and split over ``--shards`` stores (one per
   writer), read together by ATTACHing them to one DuckDB connection: a count by event type
   and a per-tree iteration count, each the median of 5.

    python bench/bench_scaling.py
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import duckdb  # noqa: E402
from _report import command_line, write_section  # noqa: E402

from m2store import Store  # noqa: E402
from m2store.synthetic import tree_batches  # noqa: E402
from m2store.writer import Writer, WriterProcess  # noqa: E402


def _trees(n_trees: int, iterations: int, seed: int = 0):
    return [(f"t-bench{i:05d}", list(tree_batches(random.Random(seed + i), iterations, finish=True)))
            for i in range(n_trees)]


def commit_rate(root: Path, trees, producers: int, kind=Writer) -> tuple[float, int]:
    with Store.open(root) as store:
        writer = kind(store)
        writer.stream_version("warm")  # a writer process starts (imports, opens the store) before the clock
        jobs = list(trees)
        lock = threading.Lock()

        def produce():
            while True:
                with lock:
                    if not jobs:
                        return
                    tid, batches = jobs.pop()
                v = 0
                for b in batches:
                    v = writer.append(tid, v, b, None)[0].version

        threads = [threading.Thread(target=produce) for _ in range(producers)]
        t0 = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        wall = time.perf_counter() - t0
        writer.close()
        n = writer.appends
    return n / wall, n


def direct_rate(root: Path, trees) -> float:
    with Store.open(root) as store:
        n = 0
        t0 = time.perf_counter()
        for tid, batches in trees:
            v = 0
            for b in batches:
                v = store.append(tid, v, b).version
                n += 1
        return n / (time.perf_counter() - t0)


QUERIES = {
    "events by type": "SELECT type, count(*) FROM {events} GROUP BY type",
    "iterations per tree": "SELECT stream_id, count(*) FROM {events} WHERE type = 'node_selected' GROUP BY stream_id",
}


def _median_ms(con, sql: str) -> float:
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        con.execute(sql).fetchall()
        times.append((time.perf_counter() - t0) * 1000)
    return statistics.median(times)


def shards(root: Path, trees, n_shards: int) -> dict[str, tuple[float, float]]:
    one = root / "one"
    with Store.open(one, durable=False) as store:
        for tid, batches in trees:
            v = 0
            for b in batches:
                v = store.append(tid, v, b).version
    parts = [root / f"shard{i}" for i in range(n_shards)]
    for i, p in enumerate(parts):
        with Store.open(p, durable=False) as store:
            for tid, batches in trees[i::n_shards]:
                v = 0
                for b in batches:
                    v = store.append(tid, v, b).version
    out = {}
    single = duckdb.connect(str(one / "m2.duckdb"), read_only=True)
    joined = duckdb.connect()
    for i, p in enumerate(parts):
        joined.execute(f"ATTACH '{p / 'm2.duckdb'}' AS s{i} (READ_ONLY)")
    union = "(" + " UNION ALL ".join(f"SELECT * FROM s{i}.events" for i in range(n_shards)) + ")"
    for name, q in QUERIES.items():
        out[name] = (_median_ms(single, q.format(events="events")), _median_ms(joined, q.format(events=union)))
    single.close()
    joined.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trees", type=int, default=40)
    ap.add_argument("--iterations", type=int, default=25)
    ap.add_argument("--producers", type=int, default=16)
    ap.add_argument("--shards", type=int, default=4)
    ap.add_argument("--shard-trees", type=int, default=400, help="trees in the shard comparison [400]")
    args = ap.parse_args()
    trees = _trees(args.trees, args.iterations)
    with tempfile.TemporaryDirectory(prefix="m2-bench-scaling-") as tmp:
        tmp = Path(tmp)
        direct_rate(tmp / "warm", trees[:4])  # warm-up
        base1 = direct_rate(tmp / "direct1", trees)
        pooled, n = commit_rate(tmp / "writer", trees, args.producers)
        process, _ = commit_rate(tmp / "process", trees, args.producers, WriterProcess)
        base2 = direct_rate(tmp / "direct2", trees)
        base = (base1 + base2) / 2
        big = _trees(args.shard_trees, args.iterations, seed=1000)
        q = shards(tmp / "shards", big, args.shards)
    events = sum(len(b) for _, bs in big for b in bs)
    lines = [
        f"`{command_line()}`",
        "",
        f"Commit rate of the pool's one writer (durable store, one transaction + WAL fsync per MCTS iteration "
        f"of ~{sum(len(b) for _, bs in trees for b in bs) / sum(len(bs) for _, bs in trees):.1f} events): "
        f"**{process:.0f} iterations/s** for the writer process (what a pool uses), {pooled:.0f} iterations/s "
        f"for a writer thread, with {args.producers} threads handing it batches ({n} commits each); "
        f"baseline, the same batches appended from one thread without the writer: {base:.0f} iterations/s "
        f"(first {base1:.0f}, last {base2:.0f}).",
        "",
        f"Sharded stores read together ({args.shards} stores ATTACHed to one DuckDB connection, "
        f"{args.shard_trees} trees, {events} events; median of 5) vs the same events in one store:",
        "",
        "| query | one store ms | shards ATTACHed ms |",
        "| --- | --- | --- |",
        *[f"| {name} | {a:.1f} | {b:.1f} |" for name, (a, b) in q.items()],
    ]
    body = "\n".join(lines)
    print(body)
    write_section("Past one writer (bench_scaling.py)", body)


if __name__ == "__main__":
    main()
