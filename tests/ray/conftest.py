"""A real local Ray cluster on 127.0.0.1: a head and a second worker node, each a
``ray start --block`` process group of its own, stopped by killing exactly those groups
(never ``ray stop``, which would stop every Ray instance on the machine)."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ports() -> list[str]:
    """Ports of its own for each node's services: two nodes share this machine."""
    names = ["--node-manager-port", "--object-manager-port", "--dashboard-agent-listen-port",
             "--dashboard-agent-grpc-port", "--metrics-export-port", "--runtime-env-agent-port"]
    return [a for n in names for a in (n, str(free_port()))] + ["--min-worker-port", "0", "--max-worker-port", "0"]


@dataclass
class RayCluster:
    address: str
    procs: list[subprocess.Popen]


def _env() -> dict[str, str]:
    return {**os.environ, "RAY_AUTH_MODE": "disabled", "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1",
            "MKL_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "RAY_USAGE_STATS_ENABLED": "0"}


def _wait_nodes(address: str, n: int, timeout: float) -> None:
    code = (f"import ray, time; ray.init(address='{address}', logging_level='ERROR', include_dashboard=False)\n"
            f"t = time.time()\nwhile len([x for x in ray.nodes() if x['Alive']]) < {n} and time.time() - t < {timeout}:"
            "\n    time.sleep(0.5)\nprint(len([x for x in ray.nodes() if x['Alive']]))")
    out = subprocess.run(["python", "-c", code], env=_env(), capture_output=True, text=True, timeout=timeout + 60)
    assert out.stdout.strip().endswith(str(n)), out.stdout + out.stderr


@pytest.fixture(scope="session")
def ray_cluster():
    pytest.importorskip("ray")
    if shutil.which("ray") is None:
        pytest.skip("the ray command is not installed (pip install 'm2[ray]')")
    os.environ["RAY_AUTH_MODE"] = "disabled"  # loopback only
    tmp = tempfile.mkdtemp(prefix="r")  # short: Ray's socket paths must stay under 108 bytes
    port = free_port()
    address = f"127.0.0.1:{port}"
    procs: list[subprocess.Popen] = []
    common = ["--node-ip-address", "127.0.0.1", "--num-cpus", "1", "--block", "--disable-usage-stats"]
    try:
        procs.append(subprocess.Popen(["ray", "start", "--head", "--port", str(port), "--temp-dir", tmp,
                                       "--include-dashboard", "false", *common, *_ports()],
                                      env=_env(), start_new_session=True,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert procs[0].poll() is None, "ray start --head exited"
                time.sleep(0.5)
        procs.append(subprocess.Popen(["ray", "start", "--address", address, *common, *_ports()],
                                      env=_env(), start_new_session=True,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        _wait_nodes(address, 2, 90)
        yield RayCluster(address, procs)
    finally:
        try:
            import ray

            ray.shutdown()
        except ImportError:
            pass
        for p in reversed(procs):
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                continue
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)
        shutil.rmtree(tmp, ignore_errors=True)
