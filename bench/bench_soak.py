"""An hour of mining under faults (issue 25): what a long run meets.

One ``m2 mine`` run on a pool of devices — ``--devices - 1`` virtual phones and one virtual
ADB device behind the real adb server — whose agents talk to a loopback OpenAI-compatible
model server (:mod:`m2agents.loopback`, the simulated agents' answers) that injects faults:
HTTP 500 on ``--http-500`` of the requests, a garbage answer on ``--garbage``, a request held
past the client's timeout on ``--hang``.  Meanwhile:

* the virtual ADB device is stopped at ``--device-fails-at`` of the run (it then fails its
  health check and leaves the pool);
* the whole run (its process group: the coordinator and its writer process) is SIGKILLed at
  a random moment (seeded) and continued with ``m2 mine --resume``; every iteration committed
  before the kill must still be in the log afterwards (each tree's stream version, read from
  a snapshot just before the kill);
* ``m2 serve`` is polled every ``--poll-s`` seconds (the run list and the store version);
* every ``--sample-s`` the RSS of every process, the store's size; every window
  (``--window-min``) the committed iterations (from a snapshot of the store).

At the end the run is stopped with SIGTERM and ``m2 db verify`` checks the store.  Targets:
nothing lost; RSS growth <= 10% over the last two thirds of the run (the last 40 minutes of
an hour) for m2's processes (the miner, its writer, the viewer; the loopback server and the
virtual ADB device stand in for vLLM and a phone, and are reported, not judged); every
window's rate within 10% of the first window's (reported both raw and per live device, since
a device leaves the pool on purpose); every poll of the viewer answered within 2 s.

    python bench/bench_soak.py                   # one hour; writes its section of docs/BENCHMARKS.md
    python bench/bench_soak.py --minutes 3 --window-min 0.5 --no-write     # the slow test's size
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import psutil  # noqa: E402  (a dependency of ray, installed with m2[all])
from _report import command_line, write_section  # noqa: E402

from environments.phone import instantiate, list_templates  # noqa: E402
from m2agents.loopback import Faults, LoopbackProcess, SimulatedModel  # noqa: E402

M2 = [sys.executable, "-m", "m2"]
STAND_INS = ("loopback", "adbd")  # the model server's and the phone's processes, not m2's
CHILD_ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


def free_port() -> int:
    """A TCP port on 127.0.0.1 nobody listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def choose_tasks(n: int, seed: int) -> tuple[list[str], list]:
    """``n`` template ids, every template in turn (shuffled per round, seeded), and their tasks as
    ``m2 mine --task ... --seed SEED`` instantiates them (the i-th at seed ``SEED + i``); a task
    whose intent an earlier one already has is passed over (the model server tells tasks apart
    by their intents)."""
    ids, rng = [t.id for t in list_templates()], random.Random(seed)
    templates, tasks, intents, queue = [], [], set(), []
    for _ in range(50 * n):
        if len(templates) == n:
            break
        if not queue:
            queue = list(ids)
            rng.shuffle(queue)
        t = queue.pop()
        task = instantiate(t, seed=seed + len(templates))
        if task.intent not in intents:
            intents.add(task.intent)
            templates.append(t)
            tasks.append(task)
    return templates, tasks


def config_toml(url: str, adb_serial: str | None, phones: int, iterations: int, timeout_s: float) -> str:
    """The run's TOML: the OpenAI backend on the loopback server for every role, the pool's devices."""
    agent = (f'backend = "openai"\nbase_url = "{url}"\nmodel = "loopback"\ntimeout = {timeout_s}\n'
             'retries = 2\nbackoff_s = 0.1\nmax_concurrency = 64\n')
    devices = '[[devices]]\nkind = "virtual-phone"\n' * phones
    if adb_serial is not None:
        devices += f'[[devices]]\nkind = "adb"\nserial = "{adb_serial}"\n'
    return (f"[search]\nvariant = \"m2\"\nk = 4\niterations = {iterations}\n\n"
            "[environment]\nkind = \"virtual-phone\"\n\n"
            f"[[agents.infer]]\n{agent}\n[agents.orchestra]\n{agent}\n[agents.judge]\n{agent}\n{devices}")


def m2(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """One m2 command to its end (output captured)."""
    return subprocess.run([*M2, *args], capture_output=True, text=True, timeout=timeout, env=CHILD_ENV)


def committed(store: Path) -> dict[str, int]:
    """Each tree stream's version in a snapshot of the store (what is committed now)."""
    done = m2("sql", "SELECT stream_id, max(version) AS v FROM events WHERE stream_id LIKE 't-%' GROUP BY 1",
              "--json", "--store", str(store))
    if done.returncode != 0:
        raise RuntimeError(f"m2 sql failed: {done.stderr.strip()[-500:]}")
    return {row["stream_id"]: int(row["v"]) for row in json.loads(done.stdout or "[]")}


def iterations_in(store: Path) -> int:
    """Committed MCTS iterations: one ``backpropagated`` event each."""
    done = m2("sql", "SELECT count(*) AS n FROM events WHERE type = 'backpropagated'", "--json",
              "--store", str(store))
    if done.returncode != 0:
        raise RuntimeError(f"m2 sql failed: {done.stderr.strip()[-500:]}")
    return int(json.loads(done.stdout)[0]["n"])


def store_bytes(store: Path) -> int:
    """The store directory's size on disk (database, WAL, blobs)."""
    return sum(p.stat().st_size for p in store.rglob("*") if p.is_file())


@dataclass
class Poller:
    """Polls ``m2 serve`` every ``every_s`` from a thread: latency of each answer, failures."""

    url: str
    every_s: float
    latencies: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)

    def start(self) -> None:
        """Start polling in a daemon thread."""
        threading.Thread(target=self._run, daemon=True, name="viewer-poller").start()

    def stop(self) -> None:
        """Stop after the poll in progress."""
        self._stop.set()

    def _run(self) -> None:
        paths = ("/", "/api/version")
        i = 0
        while not self._stop.wait(self.every_s):
            t0 = time.perf_counter()
            try:
                with urllib.request.urlopen(self.url + paths[i % 2], timeout=30) as r:
                    r.read()
                self.latencies.append(time.perf_counter() - t0)
            except Exception as err:  # noqa: BLE001 - whatever went wrong, the poll failed
                self.failures.append(f"{time.strftime('%H:%M:%S')} {paths[i % 2]}: {type(err).__name__}: {err}")
            i += 1


def rss_by_role(procs: dict[str, psutil.Process | None], mine: psutil.Process | None) -> dict[str, int]:
    """Resident memory of every process of the run, by role (the miner's children included)."""
    out: dict[str, int] = {}
    every = dict(procs)
    if mine is not None:
        every["mine"] = mine
        try:
            for i, child in enumerate(mine.children(recursive=True)):
                every[f"mine-child-{i}:{child.name()}"] = child
        except psutil.Error:
            pass
    for role, p in every.items():
        if p is None:
            continue
        try:
            out[role] = p.memory_info().rss
        except psutil.Error:
            pass
    return out


def start_mine(args: list[str], log: Path) -> subprocess.Popen:
    """``m2 mine ARGS`` in a process group of its own (so the kill reaches its writer too)."""
    return subprocess.Popen([*M2, "mine", *args], stdout=open(log, "ab"), stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, env=CHILD_ENV, start_new_session=True)


def wait_for_http(url: str, deadline_s: float) -> None:
    """Until ``url`` answers, at most ``deadline_s``."""
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        try:
            with urllib.request.urlopen(url, timeout=5):
                return
        except Exception:  # noqa: BLE001 - not up yet
            time.sleep(0.5)
    raise RuntimeError(f"{url} did not answer within {deadline_s} s")


def growth(series: list[tuple[float, int]], since_s: float) -> float | None:
    """RSS at the end over RSS at the first sample at or after ``since_s``, minus one."""
    later = [(t, v) for t, v in series if t >= since_s]
    if len(later) < 2 or later[0][1] == 0:
        return None
    return later[-1][1] / later[0][1] - 1


def soak(a: argparse.Namespace, work: Path) -> dict:
    """The whole soak in ``work``; returns its figures."""
    rng = random.Random(a.seed)
    total_s, window_s = a.minutes * 60, a.window_min * 60
    kill_at = rng.uniform(0.2, 0.7) * total_s
    device_fails_at = a.device_fails_at * total_s
    store = work / "store"
    templates, tasks = choose_tasks(a.tasks, a.seed)
    faults = Faults(http_500=a.http_500, garbage=a.garbage, hang=a.hang, hang_s=a.timeout * 1.6, seed=a.seed)
    server = LoopbackProcess(a.latency, lifetime_s=total_s + 900, model=functools.partial(SimulatedModel, tasks),
                             faults=faults)
    procs: dict[str, psutil.Process | None] = {"loopback": psutil.Process(server._proc.pid)}
    adbd = None
    serial = None
    if a.adb:
        port = free_port()
        adbd = subprocess.Popen([*M2, "sim", "adbd", "--port", str(port), "--idle-timeout", str(total_s + 600)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=CHILD_ENV)
        procs["adbd"] = psutil.Process(adbd.pid)
        serial = f"127.0.0.1:{port}"
        for _ in range(60):
            if subprocess.run(["adb", "connect", serial], capture_output=True, text=True).stdout.startswith(
                    "connected"):
                break
            time.sleep(0.5)
        else:
            raise RuntimeError(f"adb could not connect to the virtual ADB device at {serial}")
    phones = a.devices - (1 if a.adb else 0)
    (work / "soak.toml").write_text(config_toml(server.url, serial, phones, a.iterations, a.timeout))
    log = work / "mine.log"
    first = ["--store", str(store), "--config", str(work / "soak.toml"), "--seed", str(a.seed)]
    for t in templates:
        first += ["--task", t]
    events: list[str] = []
    t0 = time.monotonic()
    mine = start_mine(first, log)
    while not (store / "m2.duckdb").exists() and not list(store.glob("*.duckdb")):
        if mine.poll() is not None:
            raise RuntimeError(f"m2 mine ended at once: {log.read_text()[-2000:]}")
        time.sleep(0.2)
    view_port = free_port()
    serve = subprocess.Popen([*M2, "serve", "--store", str(store), "--port", str(view_port)],
                             stdout=subprocess.DEVNULL, stderr=open(work / "serve.log", "ab"), env=CHILD_ENV)
    procs["serve"] = psutil.Process(serve.pid)
    wait_for_http(f"http://127.0.0.1:{view_port}/api/version", 120)
    poller = Poller(f"http://127.0.0.1:{view_port}", a.poll_s)
    poller.start()

    rss: dict[str, list[tuple[float, int]]] = {}
    sizes: list[tuple[float, int]] = []
    windows: list[dict] = []
    injected_before = server.counts()["injected"]
    killed = failed_device = False
    lost: dict[str, tuple[int, int]] = {}
    at_kill = None
    restart_s = None
    next_window, next_sample = window_s, 0.0
    last_its, last_t = 0, 0.0
    mine_ps = psutil.Process(mine.pid)
    while True:
        now = time.monotonic() - t0
        if now >= total_s:
            break
        if mine.poll() is not None and not (killed and restart_s is None):
            events.append(f"{now / 60:.1f} min: m2 mine ended by itself (status {mine.returncode})")
            break
        if not failed_device and adbd is not None and now >= device_fails_at:
            adbd.kill()
            adbd.wait()
            procs["adbd"] = None
            failed_device = True
            events.append(f"{now / 60:.1f} min: the virtual ADB device {serial} stopped (its health checks fail)")
        if not killed and now >= kill_at:
            before = committed(store)
            os.killpg(mine.pid, signal.SIGKILL)
            mine.wait()
            killed = True
            after = committed(store)
            lost = {s: (v, after.get(s, 0)) for s, v in before.items() if after.get(s, 0) < v}
            at_kill = iterations_in(store)
            events.append(f"{now / 60:.1f} min: SIGKILL of the run's process group; {len(before)} trees, "
                          f"{sum(before.values())} events committed before it; lost after it: {len(lost)} trees")
            mine = start_mine(["--resume", "--store", str(store)], log)
            mine_ps = psutil.Process(mine.pid)
            restart_s = time.monotonic() - t0
            events.append(f"{restart_s / 60:.1f} min: m2 mine --resume")
        if now >= next_sample:
            for role, v in rss_by_role(procs, mine_ps if mine.poll() is None else None).items():
                rss.setdefault(role.split(":")[0] if role.startswith("mine-child") else role, []).append((now, v))
            sizes.append((now, store_bytes(store)))
            next_sample += a.sample_s
        if now >= next_window:
            its = iterations_in(store)
            inj = server.counts()["injected"]
            live = a.devices - (1 if failed_device else 0)
            windows.append({"end_min": now / 60, "iterations": its - last_its,
                            "rate": (its - last_its) / (now - last_t),
                            "live_devices": live, "store_mb": store_bytes(store) / 2**20,
                            "injected": {k: inj[k] - injected_before[k] for k in inj},
                            "killed_in_window": killed and last_t <= kill_at < now,
                            "load": os.getloadavg()[0]})
            windows[-1]["rate_per_device"] = windows[-1]["rate"] / live
            injected_before, last_its, last_t = inj, its, now
            next_window += window_s
        time.sleep(0.5)

    poller.stop()
    if mine.poll() is None:
        mine.send_signal(signal.SIGTERM)
        try:
            mine.wait(timeout=300)
        except subprocess.TimeoutExpired:
            os.killpg(mine.pid, signal.SIGKILL)
            mine.wait()
            events.append("m2 mine did not stop within 300 s of SIGTERM: killed")
    serve.terminate()
    serve.wait(timeout=30)
    counts = server.counts()
    server.stop()
    if adbd is not None and adbd.poll() is None:
        adbd.kill()
    verify = m2("db", "verify", "--store", str(store), timeout=1800)
    kinds = m2("sql", "SELECT type, count(*) AS n FROM events WHERE type IN ('environment_failed', 'tree_errored', "
               "'device_quarantined', 'tree_assigned') GROUP BY 1 ORDER BY 1", "--json", "--store", str(store))
    parse_errors = m2("sql", "SELECT count(*) AS n FROM candidates WHERE NOT valid", "--json",
                      "--store", str(store))
    errored = m2("sql", "SELECT error_kind AS kind, count(*) AS n FROM trees WHERE outcome = 'errored' GROUP BY 1",
                 "--json", "--store", str(store))
    return {"windows": windows, "rss": rss, "sizes": sizes, "events": events, "lost": lost,
            "kill_at_min": kill_at / 60, "restart_s": restart_s, "iterations_at_kill": at_kill, "total_s": total_s,
            "latencies": poller.latencies, "poll_failures": poller.failures, "server": counts,
            "verify": (verify.returncode, (verify.stdout + verify.stderr).strip()[-600:]),
            "by_kind": json.loads(kinds.stdout or "[]") if kinds.returncode == 0 else kinds.stderr.strip(),
            "parse_errors": (json.loads(parse_errors.stdout)[0]["n"] if parse_errors.returncode == 0
                             else parse_errors.stderr.strip()),
            "errored": ({row["kind"]: row["n"] for row in json.loads(errored.stdout or "[]")}
                        if errored.returncode == 0 else errored.stderr.strip()),
            "iterations": iterations_in(store), "store_mb": store_bytes(store) / 2**20}


def verdicts(r: dict) -> dict[str, tuple[bool, str]]:
    """Each target: (met, the figure that says so)."""
    out: dict[str, tuple[bool, str]] = {}
    out["nothing lost"] = (not r["lost"] and r["verify"][0] == 0,
                           f"{len(r['lost'])} trees lost iterations; m2 db verify exit {r['verify'][0]}")
    since = r["total_s"] / 3
    worst = []
    # m2's own processes: the miner, its children (the writer) and the viewer; the loopback model
    # server stands in for vLLM and the virtual ADB device for a phone, whose memory is theirs
    for role, series in r["rss"].items():
        if role in STAND_INS:
            continue
        start = max(since, (r["restart_s"] or 0) + 60) if role.startswith("mine") else since
        g = growth(series, start)
        if g is not None:
            worst.append((g, role))
    top = max(worst) if worst else (0.0, "-")
    others = [(growth(series, since), role) for role, series in r["rss"].items() if role in STAND_INS]
    out["RSS growth <= 10%"] = (top[0] <= 0.10, f"largest of m2's processes: {top[1]} {top[0]:+.1%}; "
                                + ", ".join(f"{role} {g:+.1%}" for g, role in sorted(worst, reverse=True))
                                + "; stand-ins (not judged): "
                                + ", ".join(f"{role} {g:+.1%}" for g, role in others if g is not None))
    ws = [w for w in r["windows"] if not w["killed_in_window"]]
    if ws:
        base = ws[0]
        raw = min(w["rate"] for w in ws) / base["rate"] - 1 if base["rate"] else -1.0
        per = min(w["rate_per_device"] for w in ws) / base["rate_per_device"] - 1 if base["rate"] else -1.0
        out["rate within 10% of the first window"] = (
            raw >= -0.10,
            f"lowest window {raw:+.1%} raw, {per:+.1%} per live device (the window of the kill left out)")
    slow = [x for x in r["latencies"] if x > 2.0]
    out["viewer answers every poll within 2 s"] = (
        not slow and not r["poll_failures"],
        f"{len(r['latencies'])} polls, max {max(r['latencies'], default=0):.2f} s, {len(slow)} over 2 s, "
        f"{len(r['poll_failures'])} failed")
    return out


def report(r: dict, a: argparse.Namespace) -> str:
    """The markdown section."""
    lines = [f"`{command_line()}` — {a.devices} devices ({a.devices - 1 if a.adb else a.devices} virtual phones"
             f"{', one virtual ADB device through the adb server' if a.adb else ''}), the OpenAI backend on a loopback "
             f"server ({a.latency:.2f} s a request) injecting HTTP 500 on {a.http_500:.0%}, "
             f"garbage on {a.garbage:.0%}, "
             f"a hang past the {a.timeout:.0f} s timeout on {a.hang:.0%} of requests; {a.minutes:g} minutes.", "",
             "| window ends (min) | iterations/s | per live device | live devices | store (MB) | HTTP 500 | garbage "
             "| hang | load (1 min) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for w in r["windows"]:
        inj = w["injected"]
        mark = " (kill)" if w["killed_in_window"] else ""
        lines.append(f"| {w['end_min']:.1f}{mark} | {w['rate']:.2f} | {w['rate_per_device']:.3f} | {w['live_devices']} "
                     f"| {w['store_mb']:.1f} | {inj['http_500']} | {inj['garbage']} | {inj['hang']} "
                     f"| {w.get('load', 0):.1f} |")
    lines += ["", "RSS (MB) by process, first sample / last sample:", ""]
    for role, series in sorted(r["rss"].items()):
        lines.append(f"- {role}: {series[0][1] / 2**20:.0f} / {series[-1][1] / 2**20:.0f}")
    lines += ["", "What happened:", ""] + [f"- {e}" for e in r["events"]]
    lines += [f"- errors in the log by kind: {r['by_kind']}; candidates that did not parse: {r['parse_errors']}; "
              f"errored trees by cause: {r.get('errored', {})}",
              f"- the model server: {r['server']['requests']} requests, injected {r['server']['injected']}",
              f"- at the end: {r['iterations']} iterations committed, store {r['store_mb']:.1f} MB; "
              f"m2 db verify: {r['verify'][1].splitlines()[-1] if r['verify'][1] else ''}"]
    if r["poll_failures"]:
        lines.append(f"- viewer poll failures (first 3): {r['poll_failures'][:3]}")
    lines += ["", "| target | met | figure |", "| --- | --- | --- |"]
    for name, (ok, fig) in verdicts(r).items():
        lines.append(f"| {name} | {'yes' if ok else '**no**'} | {fig} |")
    return "\n".join(lines)


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=60.0)
    p.add_argument("--window-min", type=float, default=5.0, help="length of a reporting window")
    p.add_argument("--sample-s", type=float, default=10.0, help="seconds between RSS and size samples")
    p.add_argument("--poll-s", type=float, default=3.0, help="seconds between polls of m2 serve")
    p.add_argument("--devices", type=int, default=8)
    p.add_argument("--no-adb", dest="adb", action="store_false", help="no virtual ADB device (no adb server here)")
    p.add_argument("--device-fails-at", type=float, default=0.4, help="fraction of the run when the ADB device stops")
    p.add_argument("--latency", type=float, default=0.2, help="seconds per model request")
    p.add_argument("--timeout", type=float, default=5.0, help="the client's timeout per request")
    p.add_argument("--http-500", type=float, default=0.05)
    p.add_argument("--garbage", type=float, default=0.02)
    p.add_argument("--hang", type=float, default=0.01)
    p.add_argument("--iterations", type=int, default=40)
    p.add_argument("--tasks", type=int, default=2000, help="more than the run can mine: it is stopped at the end")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--workdir", type=Path, default=None, help="keep the store and logs here")
    p.add_argument("--no-write", dest="write", action="store_false")
    p.add_argument("--json", type=Path, default=None, help="also write the raw figures here")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> dict:
    """Run the soak, print its report, write it (unless --no-write); return the raw figures."""
    a = parse(argv)
    with tempfile.TemporaryDirectory(prefix="m2-soak-") as tmp:
        work = a.workdir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        r = soak(a, work)
    text = report(r, a)
    print(text)
    if a.json is not None:
        a.json.write_text(json.dumps({**r, "verdicts": verdicts(r)}, default=str))
    if a.write:
        write_section("Soak: an hour under faults", text)
    return r


if __name__ == "__main__":
    main()
