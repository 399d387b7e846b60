"""Mining throughput on a pool of N virtual phones (issue 11).

Every agent is the OpenAI-compatible backend talking to a loopback model server
(:mod:`miner.agents.loopback`) whose answers take ``--latency`` seconds, as a served model's
do; the devices are virtual phones.  For N = 1, 2, 4, 8, 16 devices the pool mines N trees
(one per device) for ``--iterations`` iterations each; iterations/s is the committed
iterations over the run's wall time.  The baseline is N = 1, measured first and last in the
same run (after a warm-up) and averaged.  Target: >= 0.8 x N times the N = 1 rate up to
N = 8; the store's share of wall time (the writer's time in appends) <= 5%.

    python bench/bench_pool.py                  # writes its section of docs/BENCHMARKS.md
    python bench/bench_pool.py --quick          # a short check, nothing written
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _report import command_line, write_section  # noqa: E402

from m2store import Store  # noqa: E402
from miner import config as mconfig  # noqa: E402
from miner.agents.loopback import LoopbackModelServer  # noqa: E402
from miner.devices import DeviceSpec  # noqa: E402
from miner.phone import VirtualPhone, instantiate, list_templates  # noqa: E402
from miner.pool import Device, DevicePool  # noqa: E402
from miner.search import SearchConfig  # noqa: E402


def _config(url: str, k: int, iterations: int, concurrency: int) -> mconfig.MiningConfig:
    spec = {"backend": "openai", "base_url": url, "model": "loopback", "max_concurrency": concurrency,
            "retries": 0, "timeout": 60.0}
    return mconfig.MiningConfig(search=SearchConfig(k=k, iterations=iterations, stop_on_success=False),
                                agents={"infer": [dict(spec)], "orchestra": dict(spec), "judge": dict(spec)}, seed=1)


def measure(cfg: mconfig.MiningConfig, n: int, tasks) -> dict[str, float]:
    """One pooled run of ``n`` trees on ``n`` virtual phones: iterations/s and the store's share."""
    with tempfile.TemporaryDirectory(prefix="m2-bench-pool-") as tmp:
        with Store.open(Path(tmp) / "s") as store:  # durable: the commit rate is the real one
            devices = [Device(DeviceSpec(f"phone-{i}", {"kind": "virtual-phone"}), VirtualPhone(seed=cfg.seed),
                              mconfig.build_agents(cfg)) for i in range(n)]
            pool = DevicePool(store, devices, cfg.search, seed=cfg.seed,
                              environment_info=lambda d: {"kind": "virtual-phone"})
            t0 = time.perf_counter()
            summary = pool.run(tasks[:n], config_record=cfg.to_dict())
            wall = time.perf_counter() - t0
            its = sum(t.iterations for t in summary.trees)
            return {"n": n, "iterations": its, "wall_s": wall, "rate": its / wall,
                    "store_s": pool.writer.seconds, "appends": pool.writer.appends,
                    "store_share": pool.writer.seconds / wall}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--latency", type=float, default=1.0, help="seconds per model answer [1.0]")
    ap.add_argument("--k", type=int, default=2, help="candidates per expansion [2]")
    ap.add_argument("--iterations", type=int, default=3, help="iterations per tree [3]")
    ap.add_argument("--sizes", default="1,2,4,8,16")
    ap.add_argument("--concurrency", type=int, default=64, help="max_concurrency of the model server [64]")
    ap.add_argument("--quick", action="store_true", help="latency 0.2 s, sizes 1,2,4; nothing written")
    args = ap.parse_args()
    if args.quick:
        args.latency, args.sizes = 0.2, "1,2,4"
    sizes = [int(s) for s in args.sizes.split(",")]
    templates = [t.id for t in list_templates()]
    tasks = [instantiate(templates[(7 * i) % len(templates)], seed=i) for i in range(max(sizes))]
    with LoopbackModelServer(latency_s=args.latency) as server:
        cfg = _config(server.url, args.k, args.iterations, args.concurrency)
        warm = dataclasses.replace(cfg, search=dataclasses.replace(cfg.search, iterations=1))
        measure(warm, 1, tasks)  # warm-up: imports, fonts, the first screens
        server.reset_counts()
        first = measure(cfg, 1, tasks)
        rows = [first]
        for n in sizes:
            if n != 1:
                rows.append(measure(cfg, n, tasks))
                print(f"N={n}: {rows[-1]['rate']:.3f} it/s, max in flight {server.max_in_flight}", flush=True)
        last = measure(cfg, 1, tasks)
        calls = server.requests
    base = (first["rate"] + last["rate"]) / 2
    lines = ["| devices N | iterations | wall s | iterations/s | x N=1 | target (0.8 x N, up to 8) | store share |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    met = True
    for r in [first] + [r for r in rows if r["n"] != 1] + [last]:
        speedup = r["rate"] / base
        target = 0.8 * r["n"] if r["n"] <= 8 else None
        ok = target is None or speedup >= target
        met = met and ok and r["store_share"] <= 0.05
        lines.append(f"| {r['n']} | {r['iterations']} | {r['wall_s']:.1f} | {r['rate']:.3f} | {speedup:.2f} | "
                     f"{'%.1f %s' % (target, 'met' if ok else 'NOT met') if target else '-'} | "
                     f"{100 * r['store_share']:.2f}% ({r['appends']} appends, {r['store_s']:.2f} s) |")
    per_call = args.latency
    body = "\n".join([
        f"`{command_line()}`",
        "",
        f"In process (threads, one writer): every agent is the OpenAI-compatible backend on a loopback model "
        f"server answering after {args.latency} s (max_concurrency {args.concurrency}); K = {args.k}, "
        f"{args.iterations} iterations per tree, one tree per virtual phone; durable store (fsync per commit). "
        f"Baseline N = 1 measured first and last in the same run (rates {first['rate']:.3f} and "
        f"{last['rate']:.3f} it/s; their mean {base:.3f} it/s); {calls} model calls in all.",
        "",
        *lines,
        "",
        f"Targets (>= 0.8 x N up to N = 8, store <= 5% of wall time): {'met' if met else 'NOT all met'}. "
        f"An iteration here is {args.k} proposals + a merge + {args.k - 1} ranking queries + the outcome and "
        f"process judgments, each {per_call} s: the model's latency, not m2, sets the N = 1 rate.",
        "",
        "Ray: not measured (the Ray engine of issue 11 is not built on this branch).",
    ])
    print(body)
    if not args.quick:
        write_section("Mining on a pool of devices (bench_pool.py)", body)


if __name__ == "__main__":
    main()
