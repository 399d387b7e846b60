"""Mining on a pool of devices (issue 11): several trees at once through one writer give,
tree by tree, the trees of a sequential run; a device that starts failing is quarantined and
its tree goes on on another device from the log; losing every device stops the run in one
line and --resume finishes it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

from environments.devices import DeviceSpec, DeviceSpecError, device_specs, virtual_phones
from environments.phone import VirtualPhone, instantiate
from m2.cli import cli
from m2core.environment import DeviceError
from m2store import Store
from m2store.projections import verify
from m2store.runs import fold as fold_run
from miner import config as mconfig
from miner.pool import Device, DevicePool, PoolExhausted
from miner.search import SearchConfig
from miner.session import MiningSession, unfinished_run
from miner.status import run_status

from .canon import canonical_trees

TEMPLATES = ["settings.wifi", "notes.create_note", "calendar.create_event", "music.add_to_playlist"]


def _cfg() -> mconfig.MiningConfig:
    return mconfig.MiningConfig(search=SearchConfig(k=3, iterations=5, max_depth=6), seed=3)


def _tasks():
    return [instantiate(t, seed=3 + i) for i, t in enumerate(TEMPLATES)]


class FailingPhone(VirtualPhone):
    """A virtual phone that stops answering after ``fail_after`` actions (every call then
    raises DeviceError), as a device that crashes or hangs up does."""

    def __init__(self, fail_after: int, **kw):
        super().__init__(**kw)
        self.fail_after = fail_after
        self.actions = 0

    def _check(self):
        if self.actions >= self.fail_after:
            raise DeviceError("the phone stopped answering")

    def reset(self, task):
        self._check()
        return super().reset(task)

    def observe(self):
        self._check()
        return super().observe()

    def execute(self, action):
        self._check()
        self.actions += 1
        return super().execute(action)

    def restore(self, snapshot):
        self._check()
        return super().restore(snapshot)


def _pool(store, cfg, envs) -> DevicePool:
    devices = [Device(DeviceSpec(f"phone-{i}", {"kind": "virtual-phone"}), env, mconfig.build_agents(cfg))
               for i, env in enumerate(envs)]
    return DevicePool(store, devices, cfg.search, seed=cfg.seed, health_delay_s=0.0,
                      environment_info=lambda d: mconfig.describe_environment(cfg))


@pytest.fixture(scope="module")
def sequential(tmp_path_factory):
    cfg = _cfg()
    d = tmp_path_factory.mktemp("seq") / "store"
    with Store.open(d, durable=False) as store:
        session = MiningSession(store, mconfig.build_environment(cfg), mconfig.build_agents(cfg), cfg.search,
                                seed=cfg.seed, environment_info=mconfig.describe_environment(cfg))
        session.run(_tasks(), config_record=cfg.to_dict())
        return canonical_trees(store)


@pytest.mark.slow
def test_a_pooled_run_equals_the_sequential_run_tree_by_tree(tmp_path, sequential):
    cfg = _cfg()
    with Store.open(tmp_path / "s", durable=False) as store:
        summary = _pool(store, cfg, [VirtualPhone(seed=cfg.seed) for _ in range(3)]).run(
            _tasks(), config_record=cfg.to_dict())
        assert len(summary.trees) == len(TEMPLATES)
        assert canonical_trees(store) == sequential
        assert verify(store).ok
        run = fold_run(store.events(f"run:{summary.run_id}"))
        assert run.finished and set(run.devices) == {"phone-0", "phone-1", "phone-2"}
        # every tree was assigned once, and more than one device did the work
        assert sorted(t for _, t, _ in run.assignments) == sorted(t.tree_id for t in summary.trees)
        assert len({d for _, _, d in run.assignments}) > 1


@pytest.mark.slow
def test_a_phone_that_starts_failing_is_quarantined_and_its_tree_goes_on_elsewhere(tmp_path, sequential):
    cfg = _cfg()
    failing = FailingPhone(3, seed=cfg.seed)
    with Store.open(tmp_path / "s", durable=False) as store:
        summary = _pool(store, cfg, [failing, VirtualPhone(seed=cfg.seed)]).run(_tasks(), config_record=cfg.to_dict())
        assert not summary.errored
        run = fold_run(store.events(f"run:{summary.run_id}"))
        assert run.devices["phone-0"].quarantined == "DeviceError: the phone stopped answering"
        lost = [e.payload for e in store.events(f"run:{summary.run_id}") if e.type == "device_quarantined"]
        assert len(lost) == 1 and lost[0]["tree_id"] is not None
        moved = lost[0]["tree_id"]
        assert [d for _, t, d in run.assignments if t == moved] == ["phone-0", "phone-1"]
        # the iteration the failing phone was in was dropped, and redone identically elsewhere
        assert not store.sql("SELECT 1 FROM events WHERE type = 'environment_failed'")[1]
        assert canonical_trees(store) == sequential
        assert verify(store).ok
        st = run_status(store)
        assert st.state == "finished" and st.trees_finished == len(TEMPLATES) and st.trees_errored == 0
        lost, good = st.devices
        assert lost.quarantined and lost.last_error == "DeviceError: the phone stopped answering"
        assert not good.quarantined and good.last_error is None
        assert lost.iterations + good.iterations == st.iterations == sum(t.iterations for t in summary.trees)
        assert good.trees == len(TEMPLATES) - lost.trees + 1  # it finished the tree the lost phone had


@pytest.mark.slow
def test_losing_every_device_stops_the_run_and_resume_finishes_it(tmp_path, sequential):
    cfg = _cfg()
    d = tmp_path / "s"
    with Store.open(d, durable=False) as store:
        with pytest.raises(PoolExhausted, match="every device of the pool was quarantined .* m2 mine --resume"):
            _pool(store, cfg, [FailingPhone(2, seed=cfg.seed), FailingPhone(4, seed=cfg.seed)]).run(
                _tasks(), config_record=cfg.to_dict())
        run_id, started = unfinished_run(store)
        summary = _pool(store, cfg, [VirtualPhone(seed=cfg.seed)]).resume(run_id, _tasks())
        assert len(summary.trees) == len(TEMPLATES) and not summary.errored
        assert canonical_trees(store) == sequential
        assert verify(store).ok


def test_device_entries_over_the_environment_table():
    env = {"kind": "adb", "port": 5038, "settle_s": 0.1}
    specs = device_specs([{"serial": "emulator-5554"}, {"console_port": 5556}, {"kind": "virtual-phone"},
                          {"serial": "127.0.0.1:6000", "name": "lab-1"}], env)
    assert [s.name for s in specs] == ["emulator-5554", "emulator-5556", "phone-2", "lab-1"]
    assert specs[1].environment == {"kind": "adb", "port": 5038, "settle_s": 0.1, "serial": "emulator-5556"}
    assert specs[2].environment == {"kind": "virtual-phone"}  # another kind: the adb options do not apply
    with pytest.raises(DeviceSpecError, match="listed twice"):
        device_specs([{"serial": "a"}, {"serial": "a"}], env)
    with pytest.raises(DeviceSpecError, match="console_port must be a port number"):
        device_specs([{"console_port": "x"}], env)
    with pytest.raises(DeviceSpecError, match="list the devices to mine on in \\[\\[devices\\]\\]"):
        virtual_phones(2, env)


def test_devices_needs_virtual_phones_or_a_device_list(tmp_path):
    cfg = tmp_path / "m2.toml"
    cfg.write_text('[environment]\nkind = "adb"\nserial = "emulator-5554"\n')
    r = CliRunner().invoke(cli, ["mine", "--store", str(tmp_path / "s"), "--config", str(cfg), "--devices", "2"])
    assert r.exit_code == 1
    assert r.stderr.strip().splitlines()[-1].startswith("m2: --devices 2 makes N virtual phones")
    cfg.write_text('[[devices]]\nconsole_port = "a"\n')
    r = CliRunner().invoke(cli, ["mine", "--store", str(tmp_path / "s"), "--config", str(cfg)])
    assert r.exit_code == 1 and "console_port must be a port number" in r.stderr


def _mine(store_dir, *args):
    return [sys.executable, "-m", "m2", "mine", "--store", str(store_dir), *args]


POOLED = [a for t in TEMPLATES for a in ("--task", t)] + ["--seed", "5", "--iterations", "8", "--k", "3",
                                                          "--devices", "2"]
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def pooled_base(tmp_path_factory):
    """The trees of an uninterrupted pooled run (a real m2 mine process)."""
    base = tmp_path_factory.mktemp("pooled") / "base"
    subprocess.run(_mine(base, *POOLED), check=True, env=ENV, capture_output=True)
    with Store.open(base) as store:
        return canonical_trees(store)


def _start_and_stop(d, sig) -> subprocess.Popen:
    """Start a pooled m2 mine and send ``sig`` once its first iterations are committed."""
    proc = subprocess.Popen(_mine(d, *POOLED), env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
        if not (d / "m2.duckdb").exists():
            continue
        try:
            # a private snapshot: the file itself, opened between its creation and the miner's open,
            # would be this reader's, and the miner would stop on "in use by another m2 process"
            with Store.open(d, create=False, snapshot=True) as store:
                n = store.sql("SELECT count(*) FROM events WHERE type = 'node_selected'")[1][0][0]
        except Exception:  # noqa: BLE001 - not created yet
            continue
        if n >= 2:
            break
    proc.send_signal(sig)
    proc.out, proc.err = proc.communicate(timeout=120)
    return proc


@pytest.mark.slow
def test_sigkill_of_a_pooled_run_then_resume_equals_the_uninterrupted_pooled_run(tmp_path, pooled_base):
    d = tmp_path / "killed"
    _start_and_stop(d, signal.SIGKILL)
    with Store.open(d) as store:
        assert unfinished_run(store) is not None, "the run finished before the kill: the test proves nothing"
    done = subprocess.run(_mine(d, "--resume"), env=ENV, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    with Store.open(d) as store:
        assert canonical_trees(store) == pooled_base
        assert verify(store).ok


@pytest.mark.slow
def test_sigterm_stops_a_pooled_run_cleanly_and_resume_finishes_it(tmp_path, pooled_base):
    d = tmp_path / "stopped"
    proc = _start_and_stop(d, signal.SIGTERM)
    assert proc.returncode == 128 + signal.SIGTERM, proc.err[-3000:]
    assert not (d / "m2.duckdb.wal").exists()  # every device stopped, the writer drained, the store closed
    with Store.open(d) as store:
        assert unfinished_run(store) is not None and verify(store).ok
    done = subprocess.run(_mine(d, "--resume", "--devices", "3"), env=ENV, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr  # resumed on another pool: the same trees
    with Store.open(d) as store:
        assert canonical_trees(store) == pooled_base
        assert verify(store).ok


@pytest.mark.slow
def test_m2_status_on_a_live_pooled_run(tmp_path):
    d = tmp_path / "live"
    proc = subprocess.Popen(_mine(d, *POOLED), env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    live = None
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            if not (d / "m2.duckdb").exists():
                continue
            r = CliRunner().invoke(cli, ["status", "--store", str(d), "--json"])
            if r.exit_code == 0:
                st = json.loads(r.stdout)
                if st["state"] == "running" and st["iterations"] > 0:
                    live = st
                    break
    finally:
        proc.wait(timeout=300)
    assert live is not None, "never saw the run live"
    assert [x["device"] for x in live["devices"]] == ["phone-0", "phone-1"]
    assert any(x["tree"] for x in live["devices"]) and not any(x["quarantined"] for x in live["devices"])
    assert sum(x["iterations"] for x in live["devices"]) == live["iterations"]
    r = CliRunner().invoke(cli, ["status", "--store", str(d)])
    assert r.exit_code == 0
    with Store.open(d) as store:
        total = store.sql("SELECT count(*) FROM events WHERE type = 'node_selected'")[1][0][0]
    assert f"finished (threads): {len(TEMPLATES)} of {len(TEMPLATES)} trees done" in r.stdout
    assert f" {total} iterations" in r.stdout


def test_an_error_in_one_tree_errors_that_tree_only_and_its_device_goes_on(tmp_path):
    """The session's per-tree rule holds on every device: an unexpected exception is the
    tree's tree_errored, the device is healthy, so it is not quarantined and mines on."""
    from .test_errors import CONFIG, STOP_SETTINGS, TASKS, _agents

    class Raising:
        name = "raising-infer"

        def __init__(self, inner):
            self.inner = inner

        def propose(self, intent, observation, history, previous):
            if intent == STOP_SETTINGS:
                raise RuntimeError("the model server sent nonsense")
            return self.inner.propose(intent, observation, history, previous)

    def agents():
        a = _agents()
        a.infer = [(Raising(a.infer[0][0]), 1)]
        return a

    devices = [Device(DeviceSpec(f"phone-{i}", {"kind": "virtual-phone"}), VirtualPhone(), agents()) for i in range(2)]
    with Store.open(tmp_path / "s", durable=False) as store:
        pool = DevicePool(store, devices, CONFIG, seed=1, health_delay_s=0.0)
        summary = pool.run(TASKS, config_record={})
        assert [t.outcome == "errored" for t in summary.trees] == [t.intent == STOP_SETTINGS for t in TASKS]
        assert "RuntimeError: the model server sent nonsense (propose" in summary.errored[0].error
        st = run_status(store)
        assert not any(d.quarantined for d in st.devices) and st.trees_errored == 1
        assert st.tasks == len(TASKS) and st.trees_finished == len(TASKS) - 1  # the task list of run_started
        assert [d.last_error for d in st.devices if d.last_error] == ["RuntimeError: the model server sent nonsense"]
        assert verify(store).ok
