"""max_concurrency over a Ray cluster (issue 11): several actors, each with several threads,
against one loopback OpenAI-compatible server never have more than the limit in flight
there; a killed actor's slots come back when their leases expire."""

from __future__ import annotations

import threading
import time

import pytest

pytest.importorskip("openai", reason="the openai extra is not installed (pip install -e '.[openai]')")

from environments.phone import VirtualPhone
from m2agents import cluster_slots
from m2agents import openai_backend as ob
from m2agents.loopback import LoopbackModelServer


class Asker:
    """An actor asking a model server from several threads at once, as a pool's actors do."""

    def __init__(self, url: str, limit: int, lease_s: float = cluster_slots.LEASE_S) -> None:
        cluster_slots.LEASE_S = lease_s  # this actor's process only
        self.spec = {"backend": "openai", "base_url": url, "model": "qwen", "max_concurrency": limit, "retries": 0}
        self.obs = VirtualPhone().reset(None)

    def ask(self, threads: int) -> list[str]:
        agents = [ob.make_agent("judge", self.spec) for _ in range(threads)]
        out: list[str] = []
        lock = threading.Lock()

        def one(agent) -> None:
            status = agent.outcome("Open the settings", self.obs, []).status
            with lock:
                out.append(status)

        workers = [threading.Thread(target=one, args=(a,)) for a in agents]
        for w in workers:
            w.start()
        for w in workers:
            w.join(120)
        return out

    def hold(self, n: int) -> int:
        """Take ``n`` slots and keep them (until this actor is killed)."""
        slots = cluster_slots.cluster_slots(self.spec["base_url"], self.spec["max_concurrency"])
        self._held = [slots.__enter__() for _ in range(n)]
        return n


def _actors(n: int, *args):
    import ray

    cls = ray.remote(num_cpus=0.25, max_restarts=0)(Asker)
    return [cls.options(scheduling_strategy="SPREAD").remote(*args) for _ in range(n)]


def _slots_stats(url: str, limit: int) -> dict:
    import ray

    actor = ray.get_actor(cluster_slots.actor_name(url, limit), namespace=cluster_slots.NAMESPACE)
    return ray.get(actor.stats.remote(), timeout=60)


def _stats_once_released(url: str, limit: int) -> dict:
    """The slots actor's stats once it holds no lease.  A request's release is sent without
    waiting for it (``ClusterSlots.__exit__``) and from the asking actor, so it may reach the
    slots actor after the request has returned and after a stats call from here: poll (the
    askers still alive, so that nothing they sent is lost).  Until a deadline past the lease
    time, so that even a lost release would end it, as an expired lease: the tests then see
    ``expired`` and fail on that rather than on how busy the machine was."""
    deadline = time.monotonic() + cluster_slots.LEASE_S + 60
    while True:
        stats = _slots_stats(url, limit)
        if stats["held"] == 0 or time.monotonic() > deadline:
            return stats
        time.sleep(0.1)


@pytest.mark.slow
def test_max_concurrency_holds_per_server_across_the_cluster(ray_cluster):
    import ray

    from miner.ray_engine import connect

    connect(ray_cluster.address)
    limit, n_actors, threads = 2, 4, 3  # 12 requests at once would go out with a bound per actor
    with LoopbackModelServer(latency_s=0.5, lifetime_s=300) as server:
        actors = _actors(n_actors, server.url, limit)
        try:
            answers = ray.get([a.ask.remote(threads) for a in actors], timeout=180)
            nodes = set(ray.get([a.__ray_call__.remote(lambda self: ray.get_runtime_context().get_node_id())
                                 for a in actors]))
            stats = _stats_once_released(server.url, limit)
        finally:
            for a in actors:
                ray.kill(a)
        assert [sorted(a) for a in answers] == [["intermediate"] * threads] * n_actors
        assert server.requests == n_actors * threads
        assert server.max_in_flight == limit  # at once up to the limit, never more, over every actor
        assert len(nodes) == 2  # the actors were on both nodes of the cluster
        assert stats["granted"] == n_actors * threads and stats["max_held"] == limit
        assert stats["held"] == 0 and stats["expired"] == 0  # every slot released, none lost to an expiry


@pytest.mark.slow
def test_a_killed_actors_slots_come_back_when_their_leases_expire(ray_cluster):
    import ray

    from miner.ray_engine import connect

    connect(ray_cluster.address)
    limit, lease_s = 2, 6.0  # the holder's leases: no finally, no renewal once it is killed
    with LoopbackModelServer(latency_s=0.2, lifetime_s=300) as server:
        [holder] = _actors(1, server.url, limit, lease_s)
        [asker] = _actors(1, server.url, limit)
        try:
            assert ray.get(holder.hold.remote(limit), timeout=60) == limit
            assert _slots_stats(server.url, limit)["held"] == limit
            ray.kill(holder)
            # waits for the leases to expire, then gets them: the lease time and generous slack
            answers = ray.get(asker.ask.remote(3), timeout=lease_s + 120)
            stats = _stats_once_released(server.url, limit)
        finally:
            ray.kill(asker)
        assert answers == ["intermediate"] * 3
        # the holder's two slots came back by expiring, the asker's three by their releases
        assert stats["expired"] == limit and stats["held"] == 0 and stats["max_held"] == limit
        assert stats["granted"] == limit + 3
        assert server.max_in_flight <= limit


@pytest.mark.slow
def test_an_idle_slots_actor_ends_and_the_next_request_makes_it_again(ray_cluster, monkeypatch):
    import ray

    from miner.ray_engine import connect

    connect(ray_cluster.address)
    monkeypatch.setattr(cluster_slots, "IDLE_EXIT_S", 1.0)
    slots = cluster_slots.ClusterSlots("http://127.0.0.1:9/v1", 1)  # no request is sent: only slots
    with slots:
        first = slots.handle()
    # idle: it ends itself, freeing its name, IDLE_EXIT_S after the release (its sweep runs each
    # second); polled until a deadline with generous slack for a busy machine
    deadline = time.monotonic() + 60
    with pytest.raises(ray.exceptions.RayActorError):
        while time.monotonic() < deadline:
            ray.get(first.stats.remote(), timeout=60)
            time.sleep(0.5)
    with slots:  # the cached handle is stale: a new actor of the same name takes over
        assert slots.handle() is not first
    assert _slots_stats("http://127.0.0.1:9/v1", 1)["granted"] == 1
