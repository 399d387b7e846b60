"""The model-in-the-loop end to end in a small configuration, and its resume after SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from m2.cli import cli

ARGS = ["--stages", "warmup,basic", "--tasks-per-stage", "2", "--iterations", "3", "--heldout", "1",
        "--heldout-min-length", "3", "--warmup-templates", "2", "--max-depth", "6"]


def _loop_events(store_dir):
    from m2store import Store
    from trainer import events  # noqa: F401

    with Store.open(store_dir) as store:
        return [(e.type, e.payload) for e in store.events("loop:default")]


@pytest.mark.slow
def test_loop_runs_and_resumes_after_sigkill(tmp_path):
    store, out = tmp_path / "store", tmp_path / "out"
    cmd = [sys.executable, "-m", "m2", "loop", "--store", str(store), "--out", str(out), *ARGS]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                            cwd=Path(__file__).resolve().parents[2])
    killed = False
    for line in proc.stdout:  # kill it while the basic stage is mining
        if line.startswith("  default-basic ["):
            proc.send_signal(signal.SIGKILL)
            killed = True
            break
    proc.wait(timeout=600)
    assert killed, "the loop never reached the basic stage's mining"
    evs = _loop_events(store)
    types = [t for t, _ in evs]
    assert types.count("stage_finished") == 1 and types.count("stage_started") == 2  # warmup done, basic not

    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env,
                       cwd=Path(__file__).resolve().parents[2])
    assert r.returncode == 0, r.stderr[-2000:]
    assert "stage warmup: finished earlier, skipped" in r.stdout
    assert "stage basic: continuing" in r.stdout
    evs = _loop_events(store)
    types = [t for t, _ in evs]
    assert types[0] == "loop_started" and types.count("loop_started") == 1
    started = [p["stage"] for t, p in evs if t == "stage_started"]
    finished = [p for t, p in evs if t == "stage_finished"]
    assert started == ["warmup", "basic"] and [p["stage"] for p in finished] == ["warmup", "basic"]
    runs = [(p["kind"], p["stage"]) for t, p in evs if t == "training_run"]
    assert sorted(runs) == sorted(set(runs)) and len(runs) == 4  # infer + judge scorer per stage, none twice
    for p in finished:
        e = p["evaluation"]
        assert 0 <= e["msr"] <= 1 and e["tasks"] == 2  # one held-out template, one of the held-out app (maps)
        assert {g: v["tasks"] for g, v in e["groups"].items()} == {"templates": 1, "app": 1}
        assert e["judge_accuracy"]["n_positive"] > 0 and e["step_accuracy"] is not None
        assert Path(p["models"]["infer"]).is_file() and Path(p["models"]["judge"]).is_file()
    assert finished[1]["mined"]["intents"] == 2 and finished[1]["mined"]["trees"] == 2
    assert "| warmup |" in r.stdout and "| basic |" in r.stdout  # the per-stage table
    assert (out / "loop.png").stat().st_size > 1000

    # a third run does nothing new
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env,
                       cwd=Path(__file__).resolve().parents[2])
    assert r.returncode == 0 and len(_loop_events(store)) == len(evs)


def test_loop_user_errors(tmp_path):
    r = CliRunner().invoke(cli, ["loop", "--stages", "basic,warmup", "--store", str(tmp_path / "s")])
    assert r.exit_code == 1 and "order" in r.output
    r = CliRunner().invoke(cli, ["loop", "--stages", "warmup,nope", "--store", str(tmp_path / "s")])
    assert r.exit_code == 1 and "unknown stage 'nope'" in r.output
    r = CliRunner().invoke(cli, ["loop", "--train-models", str(tmp_path), "--store", str(tmp_path / "s")])
    assert r.exit_code == 1 and "not a model directory" in r.output
