"""max_concurrency (issue 11): the OpenAI-compatible backend really sends requests from
several threads at once, and never more than max_concurrency to one server."""

from __future__ import annotations

import threading

import pytest

from environments.phone import VirtualPhone
from m2agents import openai_backend as ob
from m2agents.loopback import LoopbackModelServer
from miner.config import ConfigError
from tests.optional import requires

pytestmark = requires("openai", extra="openai")


def _ask_from_threads(url: str, limit: int, threads: int) -> list[str]:
    obs = VirtualPhone().reset(None)
    spec = {"backend": "openai", "base_url": url, "model": "qwen", "max_concurrency": limit, "retries": 0}
    agents = [ob.make_agent("judge", spec) for _ in range(threads)]  # one per device, as in a pool
    answers: list[str] = []
    lock = threading.Lock()

    def ask(agent):
        out = agent.outcome("Open the settings", obs, [])
        with lock:
            answers.append(out.status)

    workers = [threading.Thread(target=ask, args=(a,)) for a in agents]
    for w in workers:
        w.start()
    for w in workers:
        w.join(30)
    return answers


# each request is held latency_s at the server; with a limit of all 8 threads their requests
# must all arrive within that window, and on a busy machine building and sending 8 of them takes
# up to ~0.2 s (0.1 s held: 6 or 7 of 8 overlapped), so that case holds them 1.5 s
@pytest.mark.parametrize("limit,latency_s", [(3, 0.4), (8, 1.5)])
def test_requests_overlap_up_to_max_concurrency(limit, latency_s):
    with LoopbackModelServer(latency_s=latency_s, lifetime_s=60) as server:
        answers = _ask_from_threads(server.url, limit, threads=8)
        assert answers == ["intermediate"] * 8
        assert server.requests == 8
        assert server.max_in_flight == limit  # at once (not one after another), but never more


def test_agents_of_one_server_share_its_bound():
    url = "http://127.0.0.1:9/v1"
    a = ob.Client(ob.ClientConfig(base_url=url, model="m", max_concurrency=2))
    b = ob.Client(ob.ClientConfig(base_url=url + "/", model="other", max_concurrency=2))
    assert a._slots is b._slots
    assert ob.Client(ob.ClientConfig(base_url="http://127.0.0.1:10/v1", model="m", max_concurrency=2))._slots \
        is not a._slots
    with pytest.raises(ConfigError, match="max_concurrency must be at least 1"):
        ob.ClientConfig(base_url=url, model="m", max_concurrency=0)
