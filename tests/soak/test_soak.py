"""The soak bench at three minutes (issue 25): a pooled run under model-server faults, a
device lost mid-run, a SIGKILL of the whole run and ``--resume``, the viewer polled
throughout.  What it proves is behaviour — nothing committed is lost, the faults happened and
were survived (a tree ends only where one request failed on every attempt, a BackendError),
the lost device left the pool, the resumed run went on, the store verifies, the viewer
answered every poll — never a time (the rates and memory figures are the bench's
to report, in docs/BENCHMARKS.md)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_three_minutes_under_faults_lose_nothing(tmp_path):
    pytest.importorskip("psutil")
    pytest.importorskip("openai")
    if shutil.which("adb") is None:
        pytest.skip("the adb binary is not installed (apt-get install adb)")
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import bench_soak
    finally:
        sys.path.remove(str(ROOT / "bench"))
    r = bench_soak.main(["--minutes", "3", "--window-min", "0.5", "--sample-s", "5", "--tasks", "300",
                         "--no-write", "--workdir", str(tmp_path / "soak")])
    assert r["iterations_at_kill"] is not None, r["events"]  # the kill happened
    assert r["lost"] == {}, r["lost"]  # every iteration committed before the kill is in the log
    assert r["verify"][0] == 0, r["verify"][1]
    assert r["iterations"] > r["iterations_at_kill"], r["events"]  # --resume went on mining
    assert all(r["server"]["injected"][k] > 0 for k in ("http_500", "garbage", "hang")), r["server"]
    kinds = {row["type"]: row["n"] for row in r["by_kind"]}
    assert kinds.get("device_quarantined", 0) >= 1, (kinds, r["events"])  # the stopped ADB device left
    # a tree ends only where the model server failed one request on every attempt (retries = 2:
    # a 6% failure rate ends about one tree in 5,000 requests), never on an error of m2's own
    assert set(r["errored"]) <= {"m2core.errors.BackendError"}, r["errored"]
    assert sum(r["errored"].values()) == kinds.get("tree_errored", 0) < r["iterations"] / 50, r["errored"]
    assert r["latencies"] and not r["poll_failures"], r["poll_failures"][:3]
