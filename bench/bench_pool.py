"""Mining throughput on a pool of N virtual phones, in process and on Ray (issue 11).

Every agent is the OpenAI-compatible backend talking to a loopback model server
(:mod:`m2agents.loopback`) whose answers take ``--latency`` seconds, as a served model's
do, and are the simulated agents' answers for the request's intent, history and screen
(read from the real protocol: text and screenshot); the devices are virtual phones.  For
N = 1, 2, 4, 8, 16 devices the pool mines N trees (one per device) for ``--iterations``
iterations each; iterations/s is the committed
iterations over the run's wall time.  The baseline is N = 1, measured first and last in the
same run (after a warm-up) and averaged.  Target: >= 0.8 x N times the N = 1 rate up to
N = 8; the store's share of wall time (the writer's time in appends) <= 5%.

    python bench/bench_pool.py                  # writes its section of docs/BENCHMARKS.md
    python bench/bench_pool.py --quick          # a short check, nothing written
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _report import command_line, write_section  # noqa: E402

from environments.devices import DeviceSpec  # noqa: E402
from environments.phone import VirtualPhone, instantiate, list_templates  # noqa: E402
from m2agents.loopback import LoopbackProcess, SimulatedModel  # noqa: E402
from m2store import Store  # noqa: E402
from miner import config as mconfig  # noqa: E402
from miner.pool import Device, DevicePool  # noqa: E402
from miner.search import SearchConfig  # noqa: E402

SEED = 1  # the devices' and the simulated agents'


def _config(url: str, k: int, iterations: int, concurrency: int) -> mconfig.MiningConfig:
    spec = {"backend": "openai", "base_url": url, "model": "loopback", "max_concurrency": concurrency,
            "retries": 0, "timeout": 60.0}
    return mconfig.MiningConfig(search=SearchConfig(k=k, iterations=iterations, stop_on_success=False),
                                agents={"infer": [dict(spec)], "orchestra": dict(spec), "judge": dict(spec)}, seed=SEED)


def measure(cfg: mconfig.MiningConfig, n: int, tasks, engine: str = "threads", devices: int | None = None) -> dict:
    """One pooled run of ``n`` trees on ``devices`` (default ``n``) virtual phones: iterations/s,
    the store's share and each tree's (iterations, seconds).  On Ray the actors are started
    (and health-checked once) before the clock starts."""
    with tempfile.TemporaryDirectory(prefix="m2-bench-pool-") as tmp:
        with Store.open(Path(tmp) / "s") as store:  # durable: the commit rate is the real one
            specs = [DeviceSpec(f"phone-{i}", {"kind": "virtual-phone"}) for i in range(devices or n)]
            info = {"environment_info": lambda d: {"kind": "virtual-phone"}}
            if engine == "ray":
                import ray

                from miner.ray_engine import RayDevicePool

                pool = RayDevicePool(store, [Device(s, None, None) for s in specs], cfg.search, seed=cfg.seed,
                                     engine="ray", config_record=cfg.to_dict(), **info)
                ray.get([w.actor.health.remote() for w in pool._workers])
            else:
                pool = DevicePool(store, [Device(s, VirtualPhone(seed=cfg.seed), mconfig.build_agents(cfg))
                                          for s in specs], cfg.search, seed=cfg.seed, **info)
            try:
                t0 = time.perf_counter()
                summary = pool.run(tasks[:n], config_record=cfg.to_dict())
                wall = time.perf_counter() - t0
            finally:
                pool.close()
            its = sum(t.iterations for t in summary.trees)
            by_task = {t.task.task_id: (t.iterations, t.wall_s) for t in summary.trees}
            return {"n": n, "engine": engine, "trees": [by_task[t.task_id] for t in tasks[:n]], "iterations": its,
                    "wall_s": wall, "rate": its / wall,
                    "store_s": pool.writer.seconds, "appends": pool.writer.appends,
                    "store_share": pool.writer.seconds / wall, "wait_share": pool.writer.waited / (n * wall),
                    "load": os.getloadavg()[0]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--latency", type=float, default=1.0, help="seconds per model answer [1.0]")
    ap.add_argument("--k", type=int, default=2, help="candidates per expansion [2]")
    ap.add_argument("--iterations", type=int, default=3, help="iterations per tree [3]")
    ap.add_argument("--sizes", default="1,2,4,8,16")
    ap.add_argument("--concurrency", type=int, default=64, help="max_concurrency of the model server [64]")
    ap.add_argument("--no-ray", dest="ray", action="store_false", help="only the in-process pool")
    ap.add_argument("--no-write", dest="write", action="store_false", help="print, leave docs/BENCHMARKS.md alone")
    ap.add_argument("--quick", action="store_true", help="latency 0.2 s, sizes 1,2,4; nothing written")
    args = ap.parse_args()
    if args.quick:
        args.latency, args.sizes = 0.2, "1,2,4"
    sizes = [int(s) for s in args.sizes.split(",")]
    templates = [t.id for t in list_templates()]
    tasks = [instantiate(templates[(7 * i) % len(templates)], seed=i) for i in range(max(sizes))]
    engines = ["threads"] + (["ray"] if args.ray else [])
    if args.ray:
        import ray

        os.environ.setdefault("RAY_AUTH_MODE", "disabled")  # a loopback-only local instance
        ray.init(num_cpus=max(sizes) // 4 + 1, include_dashboard=False, log_to_driver=False, logging_level="ERROR",
                 runtime_env={"env_vars": {"PYTHONPATH": str(Path(__file__).resolve().parent.parent),
                                           "OMP_NUM_THREADS": "1"}})
    runs: dict[str, list[dict[str, float]]] = {e: [] for e in engines}
    # the model server in a process of its own, as a served model is: its work is not the miner's
    with LoopbackProcess(args.latency,
                         model=functools.partial(SimulatedModel, tasks, seed=SEED, agent_seed=SEED)) as server:
        cfg = _config(server.url, args.k, args.iterations, args.concurrency)
        warm = dataclasses.replace(cfg, search=dataclasses.replace(cfg.search, iterations=1))
        for e in engines:
            measure(warm, 1, tasks, e)  # warm-up: imports, fonts, the first screens, Ray's workers
        server.reset_counts()
        for e in engines:
            runs[e].append(measure(cfg, 1, tasks, e))
        # the trees differ (the simulated agents' answers depend on the task): the baseline of
        # N devices is one device mining the same N trees one after another
        one = measure(cfg, max(sizes), tasks, "threads", devices=1)
        # each tree's share of the run, the pool's own time (health checks, resets) spread over them
        scale = one["wall_s"] / sum(w for _, w in one["trees"])
        solo = [(i, w * scale) for i, w in one["trees"]]
        for j, n in enumerate([n for n in sizes if n != 1]):
            for e in (engines if j % 2 == 0 else engines[::-1]):  # order alternated
                runs[e].append(measure(cfg, n, tasks, e))
                print(f"{e} N={n}: {runs[e][-1]['rate']:.3f} it/s, max in flight {server.max_in_flight}", flush=True)
        for e in engines[::-1]:
            runs[e].append(measure(cfg, 1, tasks, e))
        calls, placed, fallbacks, unplaced = server.requests, server.placed, server.fallbacks, server.unplaced
    if args.ray:
        ray.shutdown()
    base = {e: (r[0]["rate"] + r[-1]["rate"]) / 2 for e, r in runs.items()}
    lines = ["| engine | devices N | iterations | wall s | iterations/s | x N=1 (threads, tree 0) | "
             "one device, same N trees: it/s | x that | target (0.8 x N, up to 8) | store share | "
             "devices' wait for the store | load average |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    met = True
    for e in engines:
        for r in runs[e]:
            same = sum(i for i, _ in solo[:r["n"]]) / sum(w for _, w in solo[:r["n"]])
            speedup = r["rate"] / same
            target = 0.8 * r["n"] if r["n"] <= 8 else None
            ok = target is None or speedup >= target
            if e == "threads" and r["n"] <= 8:
                met = met and ok and r["store_share"] <= 0.05
            lines.append(f"| {e} | {r['n']} | {r['iterations']} | {r['wall_s']:.1f} | {r['rate']:.3f} | "
                         f"{r['rate'] / base['threads']:.2f} | {same:.3f} | {speedup:.2f} | "
                         f"{'%.1f %s' % (target, 'met' if ok else 'NOT met') if target else '-'} | "
                         f"{100 * r['store_share']:.2f}% ({r['appends']} appends, {r['store_s']:.2f} s) | "
                         f"{100 * r['wait_share']:.2f}% | {r['load']:.1f} |")
    overhead = []
    if args.ray:
        for rt, rr in zip(runs["threads"], runs["ray"]):
            # a device's time per iteration on Ray minus in process (same N, same run)
            overhead.append((rt["n"], rr["n"] / rr["rate"] - rt["n"] / rt["rate"]))
    first, last = runs["threads"][0], runs["threads"][-1]
    body = "\n".join([
        f"`{command_line()}`",
        "",
        "Every agent is the OpenAI-compatible backend on a loopback model server (a process of its own) answering "
        f"after {args.latency} s "
        f"(max_concurrency {args.concurrency}); K = {args.k}, {args.iterations} iterations per tree, one tree per "
        f"virtual phone; durable store (fsync per commit). `threads`: one process, a thread per device, the one writer "
        f"a process of its own (m2store.writer.WriterProcess); `ray`: a local Ray instance, an actor per device, the "
        f"driver's writer process the one writer. Baseline N = 1 "
        f"in process measured first and last in the same run ({first['rate']:.3f} and {last['rate']:.3f} it/s; "
        f"mean {base['threads']:.3f}). The trees differ in cost (the simulated agents' answers depend on the task: how "
        f"many candidates merge, how many rankings follow), so the target is read against one device mining the same "
        f"N trees one after another (measured once, {sum(w for _, w in solo):.0f} s for the {len(solo)} trees: "
        f"{', '.join(f'{w:.1f}' for _, w in solo)} s); with one tree per device the wall time is the slowest tree's. "
        f"{calls} model calls in all, {placed} answered by the simulated agents "
        f"(default quality) from what the request carries, {fallbacks} by the fallback"
        f"{f' (last: {unplaced})' if fallbacks else ''}. Store share = the writer's time in appends / wall "
        "(the target's figure); devices' wait = the time "
        f"the device threads spent from handing a batch to the writer to its result, over N x wall (what the "
        f"store cost the devices).",
        "",
        *lines,
        "",
        f"Targets in process (>= 0.8 x N up to N = 8, store <= 5% of wall time up to N = 8): "
        f"{'met' if met else 'NOT all met'}.  An iteration is {args.k} proposals + a merge + {args.k - 1} ranking "
        f"queries + the outcome and process judgments, each {args.latency} s: the model's latency sets the N = 1 rate.",
        "",
        "The store's share of wall time at the largest N (target <= 5%): " + "; ".join(
            f"{e} N={runs[e][-2]['n']}: {100 * runs[e][-2]['store_share']:.2f}% "
            f"({'met' if runs[e][-2]['store_share'] <= 0.05 else 'NOT met'})" for e in engines) + ".",
        "",
        ("Ray's overhead per iteration (a device's seconds per iteration on Ray minus in process, same N): "
         + ", ".join(f"N={n}: {o:+.2f} s" for n, o in overhead)) if overhead else "Ray: not measured (--no-ray).",
    ])
    print(body)
    if args.write and not args.quick:
        write_section("Mining on a pool of devices (bench_pool.py)", body)


if __name__ == "__main__":
    main()
