"""Mining on a real local Ray cluster (issue 11): each device in an actor, the driver the
one writer.  A pooled run on Ray equals the sequential run tree by tree; killing an actor
mid-tree quarantines its device and its tree goes on on another actor from the log,
nothing lost or duplicated; an unreachable cluster is one clear line."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest
from click.testing import CliRunner

from environments.devices import device_specs
from m2.cli import cli
from m2store import Store
from m2store.projections import verify
from m2store.runs import fold as fold_run

from ..miner.canon import canonical_trees
from ..miner.test_pool import TEMPLATES, _cfg, _tasks, sequential  # noqa: F401  (the fixture)


def test_an_unreachable_ray_address_is_one_clear_line(tmp_path):
    r = CliRunner().invoke(cli, ["mine", "--store", str(tmp_path / "s"), "--ray", "127.0.0.1:1", "--tasks", "1"])
    assert r.exit_code == 1
    assert r.stderr.strip().splitlines()[-1].startswith("m2: cannot reach the Ray cluster at 127.0.0.1:1")
    assert not (tmp_path / "s").exists()  # nothing half-made: the store is created once the cluster answers


@pytest.mark.parametrize("address", ["foo", "host:notaport", "", "127.0.0.1:99999", "ray://head"])
def test_a_malformed_ray_address_is_one_clear_line(tmp_path, address):
    r = CliRunner().invoke(cli, ["mine", "--store", str(tmp_path / "s"), "--ray", address, "--tasks", "1"])
    assert r.exit_code == 1
    assert r.stderr.strip() == ("m2: the Ray address must be auto or HOST:PORT of the cluster's head "
                                f"(e.g. --ray 127.0.0.1:6379), not {address!r}")
    assert not (tmp_path / "s").exists()


def _ray_pool(store, cfg, n, address):
    from miner.ray_engine import build_ray_pool

    return build_ray_pool(store, cfg, device_specs([{"kind": "virtual-phone"}] * n, cfg.environment), address,
                          health_delay_s=0.0)


@pytest.mark.slow
def test_a_ray_pooled_run_equals_the_sequential_run(ray_cluster, tmp_path, sequential):  # noqa: F811
    import ray

    cfg = _cfg()
    with Store.open(tmp_path / "s", durable=False) as store:
        pool = _ray_pool(store, cfg, 2, ray_cluster.address)
        try:
            summary = pool.run(_tasks(), config_record=cfg.to_dict())
            nodes = set(ray.get([w.actor.__ray_call__.remote(lambda self: ray.get_runtime_context().get_node_id())
                                 for w in pool._workers]))
        finally:
            pool.close()
        assert len(summary.trees) == len(TEMPLATES) and not summary.errored
        assert canonical_trees(store) == sequential
        assert verify(store).ok
        run = fold_run(store.events(f"run:{summary.run_id}"))
        assert run.engine == "ray" and not any(d.quarantined for d in run.devices.values())
        assert len(nodes) == 2  # one actor per CPU: the two nodes both mine


@pytest.mark.slow
@pytest.mark.parametrize("how", ["ray.kill", "sigkill"])  # Ray's own kill, or the actor's worker process killed
def test_killing_an_actor_mid_tree_continues_its_tree_elsewhere(ray_cluster, tmp_path, sequential, how):  # noqa: F811
    import ray

    cfg = _cfg()
    with Store.open(tmp_path / "s", durable=False) as store:
        pool = _ray_pool(store, cfg, 2, ray_cluster.address)
        # asked before the run: an actor answers one call at a time, and mining is a long one
        pid = ray.get(pool._workers[0].actor.__ray_call__.remote(lambda self: os.getpid()))
        out = {}
        t = threading.Thread(target=lambda: out.update(summary=pool.run(_tasks(), config_record=cfg.to_dict())))
        t.start()
        victim = pool._workers[0]
        deadline = time.monotonic() + 180
        killed = False
        while time.monotonic() < deadline and t.is_alive():
            time.sleep(0.1)
            n = pool.writer.sql(
                "SELECT count(*) FROM events e JOIN events a ON a.type = 'tree_assigned' "
                "AND a.payload ->> '$.device' = ? AND e.stream_id = a.payload ->> '$.tree_id' "
                "WHERE e.type = 'node_selected'", [victim.device.name])[1][0][0]
            if n >= 1:
                if how == "ray.kill":
                    ray.kill(victim.actor)
                else:
                    os.kill(pid, signal.SIGKILL)
                killed = True
                break
        t.join(300)
        pool.close()
        assert killed, "the victim never committed an iteration"
        summary = out["summary"]
        assert len(summary.trees) == len(TEMPLATES) and not summary.errored
        run = fold_run(store.events(f"run:{summary.run_id}"))
        assert run.devices[victim.device.name].quarantined.startswith("the actor is gone")
        assert canonical_trees(store) == sequential  # nothing lost, nothing twice
        assert verify(store).ok


@pytest.mark.slow
def test_a_device_with_a_node_gets_its_actor_there_and_an_unknown_node_is_one_line(ray_cluster, tmp_path):
    import ray

    from miner.ray_engine import RayUnreachable, build_ray_pool

    cfg = _cfg()

    def pool_on(store, node):
        return build_ray_pool(store, cfg, device_specs([{"kind": "virtual-phone", "node": node}], cfg.environment),
                              ray_cluster.address, health_delay_s=0.0)

    with Store.open(tmp_path / "s", durable=False) as store:
        with pytest.raises(RayUnreachable, match=r"^device phone-0: no live node 10\.255\.255\.1 in the Ray cluster"):
            pool_on(store, "10.255.255.1")
        ip = next(n["NodeManagerAddress"] for n in ray.nodes() if n["Alive"])  # Ray picks the machine's address
        pool = pool_on(store, ip)
        try:
            ran_on = ray.get(pool._workers[0].actor.__ray_call__.remote(
                lambda self: ray.get_runtime_context().get_node_id()))
        finally:
            pool.close()
            pool.writer.close()
        on_that_ip = [n["NodeID"] for n in ray.nodes() if n["Alive"] and n["NodeManagerAddress"] == ip]
        assert ran_on == on_that_ip[0]  # pinned (not spread): the first live node with the device's address
