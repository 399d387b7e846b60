"""ADB benchmark: one step (tap + screencap, and tap + full observation) through
AdbEnvironment -> adbutils -> the real adb server -> the virtual ADB device, against the
in-process baseline (execute + observe on the same virtual phone) measured in the same run.
Writes the ``## ADB`` section of docs/BENCHMARKS.md.

    python bench/bench_adb.py            # ~1 min on 2 cores (needs the adb binary)
    python bench/bench_adb.py --quick
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import statistics
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench._report import command_line, write_section  # noqa: E402
from environments.adb import AdbEnvironment  # noqa: E402
from environments.phone import VirtualPhone, instantiate, reference_solution  # noqa: E402
from environments.phone.adbd import VirtualAdbDevice, virtual_packages  # noqa: E402

TEMPLATES = ["settings.wifi", "notes.create_note", "maps.route", "shop.add_to_cart", "messages.send_message",
             "calendar.create_event"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def workload(seeds):
    return [(t, reference_solution(t, VirtualPhone())) for t in (instantiate(x, s) for s in seeds for x in TEMPLATES)]


def timed_steps(work, reset, step) -> list[float]:
    """Seconds per step (resets are not timed)."""
    out = []
    for task, actions in work:
        reset(task)
        for a in actions:
            t0 = time.perf_counter()
            step(a)
            out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-write", action="store_true", help="print only; leave docs/BENCHMARKS.md alone")
    args = ap.parse_args()
    adb = shutil.which("adb")
    if adb is None:
        sys.exit("bench_adb: the adb binary is not installed (apt-get install adb)")
    work = workload(range(1 if args.quick else 3))
    n_steps = sum(len(a) for _, a in work)

    phone = VirtualPhone(image_format="png")
    inproc = timed_steps(work, phone.reset, lambda a: (phone.execute(a), phone.observe()))
    jpeg = VirtualPhone()
    inproc_jpeg = timed_steps(work, jpeg.reset, lambda a: (jpeg.execute(a), jpeg.observe()))

    port = free_port()
    env_vars = dict(os.environ, ANDROID_ADB_SERVER_PORT=str(port))
    subprocess.run([adb, "start-server"], env=env_vars, capture_output=True, timeout=30, check=True)
    dev = VirtualAdbDevice(idle_timeout=120).start()
    try:
        subprocess.run([adb, "connect", dev.serial], env=env_vars, capture_output=True, timeout=30, check=True)
        deadline = time.monotonic() + 10
        while f"{dev.serial}\tdevice" not in subprocess.run([adb, "devices"], env=env_vars, capture_output=True,
                                                             text=True, timeout=30).stdout:
            if time.monotonic() > deadline:
                sys.exit("bench_adb: the virtual device never came up in `adb devices`")
            time.sleep(0.1)
        env = AdbEnvironment(dev.serial, port=port, packages=virtual_packages())
        d = env._device
        shot = timed_steps(work, env.reset, lambda a: (env.execute(a), d.shell(["screencap", "-p"], encoding=None)))
        full = timed_steps(work, env.reset, lambda a: (env.execute(a), env.observe()))
        echo = []
        for _ in range(50 if args.quick else 200):
            t0 = time.perf_counter()
            d.shell("echo ok")
            echo.append(time.perf_counter() - t0)
    finally:
        dev.stop()
        subprocess.run([adb, "kill-server"], env=env_vars, capture_output=True, timeout=30)

    def ms(xs):
        return f"{statistics.median(xs) * 1e3:.1f} ms median, {statistics.mean(xs) * 1e3:.1f} ms mean"

    base = statistics.median(inproc)
    rows = [
        ("in-process: execute + observe (PNG), baseline", inproc, 1.0),
        ("in-process: execute + observe (JPEG, the default)", inproc_jpeg, statistics.median(inproc_jpeg) / base),
        ("ADB: tap + `screencap -p`", shot, statistics.median(shot) / base),
        ("ADB: tap + observe (screencap, uiautomator dump + sync, dumpsys window)", full,
         statistics.median(full) / base),
        ("ADB: one `shell echo ok` round trip", echo, statistics.median(echo) / base),
    ]
    lines = [f"Command: `{command_line()}`", "",
             f"{n_steps} steps: the reference solutions of {len(work)} tasks ({', '.join(TEMPLATES)}), "
             "1080x2400, through Debian's adb server "
             f"({subprocess.run([adb, 'version'], capture_output=True, text=True).stdout.splitlines()[0]}) "
             "and adbutils 2.12.0 to the virtual ADB device on loopback.", "",
             "| step | per step | vs baseline |", "| --- | --- | --- |"]
    lines += [f"| {name} | {ms(xs)} | {ratio:.1f}x |" for name, xs, ratio in rows]
    lines += ["", "A step is the action plus what the search reads next. Over ADB every shell command is a new "
              "connection to the adb server and a new stream to the device; the PNG encoding is the same work in "
              "both (the device serves the phone's own PNG), so the difference is the transport."]
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        write_section("ADB", body)


if __name__ == "__main__":
    main()
