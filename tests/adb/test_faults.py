"""A faulty device (issue 12): the virtual ADB device's fault modes, through the real adb
server and adbutils.  Each becomes a DeviceError after bounded retries (or is retried away),
then an `environment_failed` event and a retry or a failed node — never a crashed run,
never a hang."""

from __future__ import annotations

import threading

import pytest

from environments.phone import instantiate
from environments.phone.adbd.faults import Fault, FaultError, Faults, parse_spec
from m2core.actions import Action
from m2core.environment import DeviceError
from m2store import Store
from m2store.projections import verify
from miner.search import Agents, SearchConfig
from miner.session import MiningSession

from ..miner.scripted import ScriptedInfer, ScriptedJudge, ScriptedOrchestra

# (fault, the command it hits): every one of them lands in an observation
FAULTS = [("truncated_png", None), ("malformed_xml", None), ("drop", "screencap"), ("drop", "sync:RECV"),
          ("hang", "screencap"), ("hang", "uiautomator")]
IDS = [f"{k}-{c or 'default'}" for k, c in FAULTS]
FAST = {"retries": 2, "retry_delay_s": 0.05, "timeout_s": 2}


def _bounded(fn, limit_s=90.0):
    """Run ``fn`` in a thread; a hang fails the test instead of stalling the suite."""
    out: dict = {}

    def run():
        try:
            out["value"] = fn()
        except BaseException as err:  # handed back to the test below
            out["error"] = err

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(limit_s)
    assert not t.is_alive(), f"{fn} did not return within {limit_s} s: a hang"
    if "error" in out:
        raise out["error"]
    return out["value"]


# a hang costs its full timeout before the retry: the two hang kinds run in the slow tier
# (the fast tier keeps test_a_tap_that_hangs_is_a_device_error_and_is_not_sent_twice)
@pytest.mark.parametrize("kind,command", [pytest.param(k, c, marks=pytest.mark.slow) if k == "hang" else (k, c)
                                          for k, c in FAULTS], ids=IDS)
def test_a_passing_fault_is_retried_away(make_device, kind, command):
    dev, env = make_device(task=instantiate("settings.wifi", seed=1), env_kw=FAST)
    good = env.observe()
    dev.faults.add(kind, command=command)
    again = _bounded(env.observe)
    assert dev.faults.fired[kind] == 1
    assert again.ui_hash() == good.ui_hash() and again.screenshot == good.screenshot


@pytest.mark.slow  # fast siblings stay in the fast tier
@pytest.mark.parametrize("kind,command", FAULTS, ids=IDS)
def test_a_lasting_fault_is_one_device_error(make_device, kind, command):
    dev, env = make_device(task=instantiate("settings.wifi", seed=1), env_kw={**FAST, "retries": 1})
    good = env.observe()
    dev.faults.add(kind, command=command, times=None)
    with pytest.raises(DeviceError, match=r"(screencap|uiautomator dump) on 127\.0\.0\.1:\d+ failed .* after 2 "
                                          r"attempts; check `adb devices`"):
        _bounded(env.observe)
    assert dev.faults.fired[kind] >= 2
    dev.faults.clear()  # and the device is usable again
    assert _bounded(env.observe).ui_hash() == good.ui_hash()


def test_a_tap_that_hangs_is_a_device_error_and_is_not_sent_twice(make_device):
    dev, env = make_device(env_kw=FAST)
    dev.faults.add("hang", command="input tap", times=None)
    with pytest.raises(DeviceError, match=r"tap on 127\.0\.0\.1:\d+ failed \(adb read timeout\) after 1 attempt"):
        _bounded(lambda: env.execute(Action(action="click", coordinate=(540, 1200))))
    assert [c for c in dev.commands if c.startswith("input tap")] == ["input tap 540 1200"]  # delivered: no retry


def _mine(tmp_path, env, task, config):
    infer = ScriptedInfer(['{"action": "click", "coordinate": [540, 1900]}',
                           '{"action": "system_button", "button": "Back"}',
                           '{"action": "wait", "time": 2}'])
    agents = Agents(infer=[(infer, 3)], judge=ScriptedJudge(success_label="Never shown"),
                    orchestra=ScriptedOrchestra())
    with Store.open(tmp_path / "store", durable=False) as store:
        summary = MiningSession(store, env, agents, config, seed=1,
                                environment_info={"kind": "adb"}).run([task], config_record={})
        tree = store.fold(summary.trees[0].tree_id)
        events = [(e.type, e.payload) for e in store.events(tree.tree_id)]
        assert verify(store).ok
    return summary, tree, events


# the first matching command after the tree has started (its reset observed once)
MID_TREE = [("truncated_png", None, 1), ("malformed_xml", None, 1), ("drop", "screencap", 1),
            ("drop", "sync:RECV", 1), ("hang", "screencap", 1), ("hang", "input tap", 0)]


@pytest.mark.slow
@pytest.mark.parametrize("kind,command,after", MID_TREE, ids=[f"{k}-{c or 'default'}" for k, c, _ in MID_TREE])
def test_a_fault_while_mining_becomes_environment_failed_and_a_retry(make_device, tmp_path, kind, command, after):
    task = instantiate("settings.wifi", seed=1)
    dev, env = make_device(env_kw={**FAST, "retries": 0})  # each fault reaches the search at once
    dev.faults.add(kind, command=command, after=after)
    config = SearchConfig(k=3, iterations=3, max_depth=4, stop_on_success=False, retries=2)
    summary, tree, events = _mine(tmp_path, env, task, config)
    assert dev.faults.fired[kind] == 1
    assert tree.finished and tree.outcome == "budget" and not summary.errored
    failed = [p for t, p in events if t == "environment_failed"]
    assert len(failed) == 1 and failed[0]["will_retry"] and "failed" in failed[0]["error"]
    node = failed[0]["node_id"]
    assert tree.nodes[node].expanded and tree.nodes[node].ok  # the retry carried it out


def test_a_lasting_fault_while_mining_fails_the_node_and_the_tree_goes_on(make_device, tmp_path):
    task = instantiate("settings.wifi", seed=1)
    dev, env = make_device(env_kw={**FAST, "retries": 0})
    dev.faults.add("truncated_png", times=3, after=1)  # three attempts at one node, all cut short
    config = SearchConfig(k=3, iterations=3, max_depth=4, stop_on_success=False, retries=2)
    summary, tree, events = _mine(tmp_path, env, task, config)
    failed = [p for t, p in events if t == "environment_failed"]
    assert [p["will_retry"] for p in failed] == [True, True, False]
    node = tree.nodes[failed[0]["node_id"]]
    assert node.expanded and node.ok is False and node.status == "failure"
    assert tree.outcome == "budget" and tree.iterations == 3 and not summary.errored


def test_fault_specifications():
    assert parse_spec("hang:command=input tap,times=always,after=2") == Fault("hang", times=None, after=2,
                                                                              command="input tap")
    assert parse_spec("truncated_png") == Fault("truncated_png", times=1, after=0, command=None)
    for bad, why in [("fire", "unknown fault 'fire'"), ("drop:times=x", "times must be a whole number"),
                     ("drop:often", "use times=N|always")]:
        with pytest.raises(FaultError, match=why):
            parse_spec(bad)
    faults = Faults()
    faults.add("drop", command="screencap", after=1, times=2)
    assert [faults.take("drop", line) for line in ["screencap -p", "wm size", "screencap -p", "screencap -p",
                                                    "screencap -p"]] == [False, False, True, True, False]
    with pytest.raises(FaultError, match="at least once"):
        faults.add("hang", times=0)


def test_m2_sim_adbd_refuses_a_bad_fault_in_one_line():
    from click.testing import CliRunner

    from m2.cli import cli

    r = CliRunner().invoke(cli, ["sim", "adbd", "--port", "0", "--fault", "hang:times=twice"])
    assert r.exit_code == 1
    assert r.stderr.strip() == "m2: fault option 'times=twice' in 'hang:times=twice': times must be a whole number"
