"""A pool of virtual ADB devices through the real adb server (issue 11): a device whose
connection drops for good is quarantined, and its tree goes on on the other device from
the log (reset and replay with the divergence check: a plain device has no snapshot)."""

from __future__ import annotations

import pytest

from environments.devices import DeviceSpec
from environments.phone import instantiate
from m2store import Store
from m2store.projections import verify
from m2store.runs import fold as fold_run
from miner.pool import Device, DevicePool
from miner.search import SearchConfig

from .test_faults import FAST
from .test_mining import _agents


@pytest.mark.slow
def test_a_device_that_drops_its_connection_is_quarantined_and_its_tree_goes_on(make_device, tmp_path):
    tasks = [instantiate(t, seed=2 + i) for i, t in enumerate(["settings.wifi", "notes.create_note", "settings.dark"])]
    (bad, bad_env), (good, good_env) = make_device(env_kw=FAST), make_device(env_kw=FAST)
    bad.faults.add("drop", times=None, after=30)  # every command after the 30th: the connection dies
    devices = [Device(DeviceSpec(d.serial, {"kind": "adb", "serial": d.serial}), env, _agents())
               for d, env in ((bad, bad_env), (good, good_env))]
    config = SearchConfig(k=3, iterations=4, max_depth=4, stop_on_success=False)
    with Store.open(tmp_path / "s", durable=False) as store:
        pool = DevicePool(store, devices, config, seed=2, health_delay_s=0.05,
                          environment_info=lambda d: {"kind": "adb"})
        summary = pool.run(tasks, config_record={})
        assert bad.faults.fired["drop"] >= 1
        assert len(summary.trees) == 3 and not summary.errored
        assert all(t.iterations == 4 and t.outcome in ("budget", "success") for t in summary.trees)
        run = fold_run(store.events(f"run:{summary.run_id}"))
        assert run.devices[bad.serial].quarantined and run.devices[good.serial].quarantined is None
        moved = [e.payload["tree_id"] for e in store.events(f"run:{summary.run_id}") if e.type == "device_quarantined"]
        assert len(moved) == 1 and moved[0] is not None
        assert [dev for _, t, dev in run.assignments if t == moved[0]] == [bad.serial, good.serial]
        # the dropped iteration was never committed: no failure of the lost device is in any tree
        assert not store.sql("SELECT 1 FROM events WHERE type = 'environment_failed'")[1]
        # the good device took the tree up from the log: reset and replay (no snapshots over plain ADB)
        handoff = max(seq for seq, t, _ in run.assignments if t == moved[0])
        after = store.sql("SELECT CAST(payload -> '$.cost' ->> '$.restores' AS DOUBLE) FROM events "
                          "WHERE stream_id = ? AND type = 'node_expanded' AND seq > ? ORDER BY seq LIMIT 1",
                          [moved[0], handoff])[1]
        assert after and after[0][0] >= 1
        assert verify(store).ok


def test_a_pool_goes_on_without_a_device_it_cannot_reach(adb_server, tmp_path):
    """A device that is offline when the pool is built (a phone gone while a run was
    interrupted, then ``m2 mine --resume``) fails its health check and is quarantined with the
    reason; the other devices mine.  Only when no device can be reached does the run stop, with
    the device's one line."""
    from environments.devices import DeviceUnreachable, device_specs
    from m2store.runs import fold as fold_run
    from miner.config import MiningConfig
    from miner.pool import build_pool

    dead = "127.0.0.1:1"  # nobody listens there: adb lists it offline, or not at all
    cfg = MiningConfig(search=SearchConfig(k=2, iterations=2, max_depth=3, stop_on_success=False), seed=2)
    specs = device_specs([{"kind": "virtual-phone"}, {"kind": "adb", "serial": dead, "port": adb_server.port}],
                         cfg.environment)
    with Store.open(tmp_path / "s", durable=False) as store:
        pool = build_pool(store, cfg, specs, health_delay_s=0.01)
        try:
            summary = pool.run([instantiate("settings.wifi", seed=2)], config_record={})
        finally:
            pool.close()
        assert [t.iterations for t in summary.trees] == [2] and not summary.errored, summary.trees
        run = fold_run(store.events(f"run:{summary.run_id}"))
        assert run.devices[dead].quarantined and "environment (adb)" in run.devices[dead].quarantined
        assert run.devices["phone-0"].quarantined is None
    with pytest.raises(DeviceUnreachable, match="environment \\(adb\\)"):
        build_pool(store, cfg, device_specs([{"kind": "adb", "serial": dead, "port": adb_server.port}] * 1,
                                            cfg.environment))
