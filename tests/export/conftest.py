"""One mined store for the export tests: real mining on the virtual phone with the offline
agents, siblings explored (stop_on_success off) so that wrong branches exist, and a second,
weak InferAgent whose answers never parse (the invalid candidates preference data uses)."""

from __future__ import annotations

import dataclasses

import pytest

TASKS = ("settings.wifi", "notes.pin_note", "settings.bluetooth")


class UnsureInfer:
    """A weak model: answers in prose, never with a tool call (a real failure mode of small VLMs)."""

    name = "unsure-infer"

    def propose(self, intent, observation, history, previous):
        from miner.actions import ActionError, parse_action
        from miner.agents.base import Candidate

        raw = "Thought: I am not sure what to do here.\nAction: look around"
        try:
            parse_action(raw)
        except ActionError as err:
            return Candidate(raw=raw, action=None, backend=self.name, thought="I am not sure what to do here.",
                             error=str(err))
        raise AssertionError("the unsure answer parsed")  # pragma: no cover


def mine_store(store_dir, tasks=TASKS, iterations=10):
    from m2store import Store
    from miner import config as mconfig
    from miner.phone import instantiate
    from miner.search import SearchConfig
    from miner.session import MiningSession

    cfg = mconfig.MiningConfig(search=SearchConfig(k=4, iterations=iterations, stop_on_success=False), seed=1)
    agents = mconfig.build_agents(cfg)
    offline = agents.infer[0][0]
    agents = dataclasses.replace(agents, infer=[(offline, 3), (UnsureInfer(), 1)])
    with Store.open(store_dir, durable=False) as store:
        session = MiningSession(store, mconfig.build_environment(cfg), agents, cfg.search, seed=cfg.seed)
        results = [session.mine(instantiate(t, seed=1 + i)) for i, t in enumerate(tasks)]
    assert any(r.success for r in results), "no mined tree succeeded; the export tests need one"
    return store_dir


@pytest.fixture(scope="session")
def mined(tmp_path_factory):
    return mine_store(tmp_path_factory.mktemp("export-mined") / "store")


@pytest.fixture
def reading(mined):
    """The mined store opened the way read commands open it (projections refreshed, read-only)."""
    from m2.cli._reading import open_for_reading

    store = open_for_reading(str(mined))
    yield store
    store.close()
