"""Mining end to end on the virtual phone with the offline agents."""

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from m2.cli import cli
from m2store import Store
from m2store.projections import refresh, verify

from .canon import canonical_trees, tree_differences

GOLDEN = Path(__file__).with_name("golden")
MINE = ["--task", "settings.wifi", "--task", "messages.send_message", "--seed", "3",
        "--iterations", "8", "--k", "3"]


def _mine(store_dir, *args):
    return CliRunner().invoke(cli, ["mine", "--store", str(store_dir), *MINE, *args])


@pytest.fixture(scope="module")
def mined(tmp_path_factory):
    store_dir = tmp_path_factory.mktemp("mined") / "store"
    result = _mine(store_dir)
    assert result.exit_code == 0, result.output + (result.stderr or "")
    return store_dir, result


def test_mine_prints_a_summary_table(mined):
    _, result = mined
    assert "mining success ratio" in result.output and "model calls" in result.output
    assert "settings.wifi#s3" in result.output


def test_every_mined_tree_folds_to_its_projections(mined):
    store_dir, _ = mined
    with Store.open(store_dir) as store:
        refresh(store)
        report = verify(store)
        assert report.ok, report.problems
        assert report.trees == 2
        # one transaction per iteration: every selection's batch ends with a backpropagation
        for tid in store.tree_ids():
            types = [e.type for e in store.events(tid)]
            assert types[0] == "tree_started" and types[-1] == "tree_finished"
            assert types.count("node_selected") == store.fold(tid).iterations


def test_golden_trees(mined):
    """A seeded search on fixed tasks reproduces the stored trees (M2_REGEN_GOLDEN=1 rewrites them).

    Every decision exactly: the events and their order, the node each iteration selects, the
    candidates, actions, merges, children, statuses and texts.  Floats (rewards, logits, UCT
    values) to ``canon.FLOAT_REL``/``FLOAT_ABS`` (1e-5): another CPU's kernels move them by up to
    2e-6 (see canon.py).  Such a difference flips a decision only at a near tie, and the golden
    tasks have none (measured): the smallest gap between the UCT values of the chosen child and
    the next is 0.022, between the InferAgent's or the OrchestraAgent's best option and the next
    0.025; the ties there are exact ones between options with the same features (two taps on
    'Wi-Fi'), which score the same on any CPU (``features.row_sums``: each row on its own, so
    also the JudgeAgent's "was it the best option" compares a score with itself); the process
    judgment's logits are at least 0.054 from the sign that names it valid, and the three terms
    its rationale names are at least 3.5e-3 apart, and from the fourth (their printed digits are
    6e-5 or more from a rounding boundary, and compared to one unit of the last digit anyway).
    Every decision stays the same with every embedding perturbed by 1e-2 relative, 10^5 times
    what a kernel changes; test_golden_trees_under_other_cpu_kernels mines under other kernels."""
    store_dir, _ = mined
    with Store.open(store_dir) as store:
        got = canonical_trees(store)
    path = GOLDEN / "settings_wifi_messages_send.json"
    if os.environ.get("M2_REGEN_GOLDEN"):
        GOLDEN.mkdir(exist_ok=True)
        path.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
    expected = json.loads(path.read_text())
    problems = tree_differences(json.loads(json.dumps(got)), expected)
    assert not problems, "\n".join(problems[:20])


SURE_WIN = ('[search]\nk = 3\niterations = 20\n[environment]\nrender = false\n'
            '[[agents.infer]]\nbackend = "simulated"\nhit_rate = 1.0\nduplicate_rate = 0.0\n'
            '[agents.orchestra]\nbackend = "simulated"\nranking_accuracy = 1.0\n'
            '[agents.judge]\nbackend = "simulated"\noutcome_precision = 1.0\noutcome_recall = 1.0\n')


@pytest.fixture(scope="module")
def won(tmp_path_factory):
    """A store whose one tree certainly has a success: agents that always know the next step."""
    d = tmp_path_factory.mktemp("won")
    (d / "win.toml").write_text(SURE_WIN)
    r = CliRunner().invoke(cli, ["mine", "--store", str(d / "s"), "--config", str(d / "win.toml"),
                                 "--task", "settings.wifi"])
    assert r.exit_code == 0, r.output + r.stderr
    return d / "s"


def test_show_prints_any_tree(mined):
    store_dir, _ = mined
    with Store.open(store_dir) as store:
        any_tree = store.tree_ids()[0]
    r = CliRunner().invoke(cli, ["show", any_tree, "--store", str(store_dir)])
    assert r.exit_code == 0 and "[0] root" in r.output
    data = json.loads(CliRunner().invoke(cli, ["show", any_tree, "--json", "--store", str(store_dir)]).output)
    assert data["nodes"][0]["node_id"] == 0 and data["tree_id"] == any_tree


def test_show_marks_the_success_path(won):
    with Store.open(won) as store:
        tree = store.sql("SELECT tree_id FROM trees WHERE success")[1]
    assert len(tree) == 1
    tid = tree[0][0]
    data = json.loads(CliRunner().invoke(cli, ["show", tid, "--json", "--store", str(won)]).output)
    marked = [n["node_id"] for n in data["nodes"] if n["on_success_path"]]
    assert len(marked) >= 2 and marked == data["best_path"] and data["nodes"][marked[-1]]["status"] == "success"
    assert all(not n["on_success_path"] for n in data["nodes"] if n["node_id"] not in marked)
    text = CliRunner().invoke(cli, ["show", tid, "--store", str(won)]).output
    assert "* the success path" in text and "*[0] root" in text


@pytest.mark.parametrize("args,needle", [
    (["--app", "nope"], "unknown app 'nope'; the virtual phone has: calendar"),
    (["--task", "nope.nothing"], "unknown task 'nope.nothing'; choose from: launcher.open_app"),
    (["--intent", "do it"], "--intent needs --app"),
    (["--resume"], "nothing to resume"),
])
def test_bad_choices_give_one_line_listing_the_choices(tmp_path, args, needle):
    r = CliRunner().invoke(cli, ["mine", "--store", str(tmp_path / "s"), *args])
    assert r.exit_code != 0
    assert len(r.stderr.strip().splitlines()) == 1 and needle in r.stderr


def test_bad_config_file(tmp_path):
    cfg = tmp_path / "m2.toml"
    cfg.write_text("[search]\nk = 4\nbudget = 3\n")
    r = CliRunner().invoke(cli, ["mine", "--store", str(tmp_path / "s"), "--config", str(cfg)])
    assert r.exit_code == 1 and "unknown key search.budget" in r.stderr
    cfg.write_text("[search\n")
    r = CliRunner().invoke(cli, ["mine", "--store", str(tmp_path / "s"), "--config", str(cfg)])
    assert r.exit_code == 1 and "not valid TOML" in r.stderr


def _cli(store_dir, *args):
    return [sys.executable, "-m", "m2", "mine", "--store", str(store_dir), *args]


def _other_cpu_kernels() -> dict[str, str]:
    """Settings that make this CPU compute as another x86-64 one would: torch's kernels without
    SIMD, MKL's and OpenBLAS's most portable code paths, numpy without its dispatched SIMD loops."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy < 2
        from numpy.core import _multiarray_umath as umath
    return {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "COMPATIBLE", "OPENBLAS_CORETYPE": "Prescott",
            "NPY_DISABLE_CPU_FEATURES": " ".join(umath.__cpu_dispatch__)}


@pytest.mark.slow
def test_golden_trees_under_other_cpu_kernels(tmp_path):
    """Mined with another CPU's kernels, the golden tasks give the golden trees: every decision
    the same, the floats within the tolerance (they do differ: the test says so if they do not)."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1", **_other_cpu_kernels()}
    done = subprocess.run(_cli(tmp_path / "s", *MINE), env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    with Store.open(tmp_path / "s") as store:
        got = json.loads(json.dumps(canonical_trees(store)))
    expected = json.loads((GOLDEN / "settings_wifi_messages_send.json").read_text())
    problems = tree_differences(got, expected)
    assert not problems, "\n".join(problems[:20])
    if got == expected:
        pytest.skip("these kernel settings give this CPU's floats bit for bit: the tolerance was not exercised")


@pytest.mark.slow
def test_sigkill_at_random_moments_then_resume_equals_the_uninterrupted_run(tmp_path):
    args = ["--task", "settings.wifi", "--task", "notes.create_note", "--seed", "5", "--iterations", "6", "--k", "3"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    base = tmp_path / "base"
    t0 = time.perf_counter()
    subprocess.run(_cli(base, *args), check=True, env=env, capture_output=True)
    total = time.perf_counter() - t0
    with Store.open(base) as store:
        expected = canonical_trees(store)
    rng = random.Random(42)
    for trial in range(3):
        d = tmp_path / f"trial{trial}"
        proc = subprocess.Popen(_cli(d, *args), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.35, 0.9) * total)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        done = subprocess.run(_cli(d, "--resume"), env=env, capture_output=True, text=True)
        if done.returncode != 0:  # killed after the run finished, or before it was recorded
            assert "nothing to resume" in done.stderr, done.stderr
            with Store.open(d) as store:
                recorded_run = bool(store.sql("SELECT 1 FROM events WHERE type = 'run_started'")[1])
            if not recorded_run:
                subprocess.run(_cli(d, *args), check=True, env=env, capture_output=True)
        with Store.open(d) as store:
            got = canonical_trees(store)
            assert verify(store).ok
        assert got == expected, f"trial {trial}: the resumed run differs from the uninterrupted one"
