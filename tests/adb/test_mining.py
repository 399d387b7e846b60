"""Mining through ADB equals mining in-process.

The same task and seed are mined twice with the same agents: once through AdbEnvironment ->
adbutils -> the real adb server -> the virtual ADB device, once on the virtual phone in
process.  The in-process phone is restored by reset and replay as the ADB device is (a plain
device has no exact snapshot), so the two event logs must agree event for event, screenshot
blob hashes and replay-divergence checks included.  The only field left out is ``device_s``:
over ADB it is the measured wall time of the steps, in-process the phone's simulated time.
"""

from __future__ import annotations

import dataclasses

import pytest

from environments.phone import VirtualPhone, instantiate
from m2store import Store
from miner.search import SearchConfig
from miner.session import MiningSession

from ..miner.canon import canonical_trees


def _agents():
    try:
        from m2agents import offline  # noqa: F401  (needs the embedding model's packages)
    except ImportError:
        offline = None
    if offline is not None:
        from miner.config import MiningConfig, build_agents

        cfg = MiningConfig()
        cfg.search = dataclasses.replace(cfg.search, k=3)
        return build_agents(cfg)
    from miner.search import Agents

    from ..miner.scripted import ScriptedInfer, ScriptedJudge, ScriptedOrchestra

    infer = ScriptedInfer(['{"action": "click", "coordinate": [540, 1900]}',
                           '{"action": "system_button", "button": "Back"}',
                           '{"action": "wait", "time": 2}'])
    return Agents(infer=[(infer, 3)], judge=ScriptedJudge(success_label="Wi-Fi"), orchestra=ScriptedOrchestra())


class ReplayOnlyPhone:
    """The in-process phone without snapshots: restored by reset and replay, like a device."""

    name = "virtual-phone"
    supports_snapshot = False

    def __init__(self, phone: VirtualPhone):
        self.phone = phone

    def reset(self, task):
        return self.phone.reset(task)

    def observe(self):
        return self.phone.observe()

    def execute(self, action):
        return self.phone.execute(action)

    def snapshot(self) -> bytes:
        raise NotImplementedError

    def restore(self, snapshot: bytes) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self.phone.close()


def _without(value, key):
    if isinstance(value, dict):
        return {k: _without(v, key) for k, v in value.items() if k != key}
    if isinstance(value, list):
        return [_without(v, key) for v in value]
    return value


def _mine(tmp_path, name, env, task, config):
    with Store.open(tmp_path / name, create=True, durable=False) as store:
        session = MiningSession(store, env, _agents(), config, seed=1, environment_info={"kind": "test"})
        summary = session.run([task], config_record={"test": True})
        return [[(t, _without(p, "device_s")) for t, p in tree] for tree in canonical_trees(store)], summary


@pytest.mark.slow
def test_mining_through_adb_equals_mining_in_process(make_device, tmp_path):
    task = instantiate("settings.wifi", seed=1)
    config = SearchConfig(k=3, iterations=5, max_depth=6, stop_on_success=False)
    dev, env = make_device()
    over_adb, adb_summary = _mine(tmp_path, "adb", env, task, config)
    in_process, _ = _mine(tmp_path, "local", ReplayOnlyPhone(VirtualPhone(image_format="png")), task, config)

    assert len(over_adb) == len(in_process) == 1
    assert [t for t, _ in over_adb[0]] == [t for t, _ in in_process[0]]
    assert "environment_failed" not in [t for t, _ in over_adb[0]]
    for a, b in zip(over_adb[0], in_process[0]):
        assert a == b
    # the ADB run really went through the device: replays included
    assert sum(c.startswith("input ") for c in dev.commands) > adb_summary.totals()["iterations"]
    assert any(c.startswith("am broadcast -a com.m2.intent.action.PROVISION") for c in dev.commands)
