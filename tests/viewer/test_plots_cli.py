"""m2 plot (PNG files), and the one-line errors of m2 serve / m2 view / m2 plot."""

from __future__ import annotations

import random
import shutil
import socket
import struct

import pytest
from click.testing import CliRunner

from m2.cli import cli
from m2store import Store
from m2store.synthetic import tree_batches
from trainer.events import LoopStarted, StageFinished, StageStarted
from viewer import plots


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


@pytest.fixture(scope="module")
def variants_built(tmp_path_factory):
    """Finished trees of two variants and three task lengths, and a loop of two stages."""
    store = tmp_path_factory.mktemp("variants") / "store"
    with Store.open(store, durable=False) as s:
        for i in range(8):
            variant, length = ("m2", "vanilla")[i % 2], 2 + (i // 2) % 3
            batches = list(tree_batches(random.Random(i), 15, p_success=0.25 if variant == "m2" else 0.02))
            start = batches[0][0]
            batches[0][0] = start.model_copy(update={"config": {"variant": variant, "k": 3},
                                                     "task": {"task_id": f"x{i}", "length": length}})
            v = 0
            for b in batches:
                v = s.append(f"t-p{i}", v, b).version
        s.append("loop:l1", 0, [LoopStarted(loop_id="l1", stages=["warmup", "basic"])])
        for idx, (stage, msr) in enumerate((("warmup", 0.4), ("basic", 0.6))):
            s.append("loop:l1", s.stream_version("loop:l1"), [
                StageStarted(loop_id="l1", stage=stage, index=idx),
                StageFinished(loop_id="l1", stage=stage, index=idx, mined={"intents": 5},
                              evaluation={"msr": msr, "dqa": 0.8, "judge_accuracy": {"positive": 0.9, "negative": 0.7},
                                          "step_accuracy": 0.5})])
    return store



@pytest.fixture
def variants_store(variants_built, tmp_path):
    """A test's own copy of the variants store."""
    return shutil.copytree(variants_built, tmp_path / "store")

def test_the_figures_data_come_from_the_trees(variants_store):
    with Store.open(variants_store, create=False, snapshot=True) as s:
        rows = plots.tree_rows(s)
        by_length = plots.success_by_length(rows)
        stages = plots.loop_stages(s)
    assert sum(d["trees"] for d in by_length) == 8
    for d in by_length:
        same = [r for r in rows if r["variant"] == d["variant"] and r["length"] == d["length"]]
        assert d["successes"] == sum(r["success"] for r in same)
    per = plots.calls_per_success(rows)
    for d in per:
        if d["successes"]:
            assert d["calls_per_success"] == d["model_calls"] / d["successes"]
    assert [(d["stage"], d["msr"]) for d in stages] == [("warmup", 0.4), ("basic", 0.6)]


def test_m2_plot_writes_pngs(variants_store, tmp_path):
    out = tmp_path / "plots"
    r = CliRunner().invoke(cli, ["plot", "success", "calls", "stages", "--out", str(out),
                                 "--store", str(variants_store)])
    assert r.exit_code == 0, r.output
    for name in ("success", "calls", "stages"):
        w, h = _png_size((out / f"{name}.png").read_bytes())
        assert w >= 600 and h >= 400


def test_plot_errors_are_one_line(tmp_path, variants_store):
    empty = tmp_path / "empty"
    Store.open(empty).close()
    r = CliRunner().invoke(cli, ["plot", "stages", "--store", str(empty), "--out", str(tmp_path / "o")])
    assert r.exit_code == 1 and "no finished stage" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(cli, ["plot", "pie", "--store", str(variants_store)])
    assert r.exit_code == 2 and "pie" in r.output


def test_view_and_serve_errors_are_one_line(tmp_path, variants_store):
    r = CliRunner().invoke(cli, ["view", "t-nosuch", "--out", str(tmp_path / "x.html"), "--store", str(variants_store)])
    assert r.exit_code == 1 and "no tree 't-nosuch'" in r.output
    assert not (tmp_path / "x.html").exists()  # nothing half-written
    r = CliRunner().invoke(cli, ["view", "t-p1", "--out", str(tmp_path / "no" / "x.html"),
                                 "--store", str(variants_store)])
    assert r.exit_code == 1 and "not a directory" in r.output
    r = CliRunner().invoke(cli, ["serve", "--store", str(tmp_path / "none")])
    assert r.exit_code == 1 and "no m2 store" in r.output
    bad = tmp_path / "p.toml"
    bad.write_text("[prices]\ndevice_per_hour = -1\n")
    r = CliRunner().invoke(cli, ["serve", "--store", str(variants_store), "--config", str(bad)])
    assert r.exit_code == 1 and "device_per_hour" in r.output
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = CliRunner().invoke(cli, ["serve", "--store", str(variants_store), "--port", str(port)])
    assert r.exit_code == 1
    assert r.stderr.strip() == (f"m2: cannot listen on 127.0.0.1:{port}: Address already in use; "
                                "pick another with --port")


def test_view_writes_one_file(tmp_path, variants_store):
    out = tmp_path / "t.html"
    r = CliRunner().invoke(cli, ["view", "t-p3", "--out", str(out), "--store", str(variants_store)])
    assert r.exit_code == 0, r.output
    html = out.read_text()
    assert "Content-Security-Policy" in html and "default-src 'none'" in html.replace("&#39;", "'")
    assert ("http://" not in html.split("<script>")[0] and "<script src" not in html
            and "<link rel=\"stylesheet\"" not in html)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


@pytest.mark.slow
def test_the_intent_tsne(mined_viewer, tmp_path):
    r = CliRunner().invoke(cli, ["plot", "tsne", "--out", str(tmp_path), "--store", str(mined_viewer)])
    assert r.exit_code == 0, r.output
    w, h = _png_size((tmp_path / "tsne.png").read_bytes())
    assert w >= 600
