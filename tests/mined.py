"""The suite's mined store: real mining on the virtual phone with the offline agents,
siblings explored (stop_on_success off) so that wrong branches exist, and a second, weak
InferAgent whose answers never parse (the invalid candidates preference data uses).

``tests/conftest.py`` mines it once per session (``mined_store``); tests that only read
share it, tests that write take a copy (``mined_copy``)."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

TASKS = ("settings.wifi", "notes.pin_note", "settings.bluetooth")


class UnsureInfer:
    """A weak model: answers in prose, never with a tool call (a real failure mode of small VLMs)."""

    name = "unsure-infer"

    def propose(self, intent, observation, history, previous):
        from m2core.actions import ActionError, parse_action
        from m2core.agents import Candidate

        raw = "Thought: I am not sure what to do here.\nAction: look around"
        try:
            parse_action(raw)
        except ActionError as err:
            return Candidate(raw=raw, action=None, backend=self.name, thought="I am not sure what to do here.",
                             error=str(err))
        raise AssertionError("the unsure answer parsed")  # pragma: no cover


def mine_store(store_dir, tasks=TASKS, iterations=10, first=0):
    """Mine ``tasks`` (the i-th with seed ``1 + first + i``) into the store at ``store_dir``
    (created, or added to: ``first`` continues a list mined before)."""
    from environments.phone import instantiate
    from m2store import Store
    from miner import config as mconfig
    from miner.search import SearchConfig
    from miner.session import MiningSession

    cfg = mconfig.MiningConfig(search=SearchConfig(k=4, iterations=iterations, stop_on_success=False), seed=1)
    agents = mconfig.build_agents(cfg)
    offline = agents.infer[0][0]
    agents = dataclasses.replace(agents, infer=[(offline, 3), (UnsureInfer(), 1)])
    with Store.open(store_dir, durable=False) as store:
        session = MiningSession(store, mconfig.build_environment(cfg), agents, cfg.search, seed=cfg.seed)
        results = [session.mine(instantiate(t, seed=1 + first + i)) for i, t in enumerate(tasks)]
    assert any(r.success for r in results), "no mined tree succeeded; the tests of mined data need one"
    return store_dir


def copy_store(src: Path, dst: Path) -> Path:
    """A private copy of a store (its database and blobs) for a test that writes."""
    shutil.copytree(src, dst)
    return dst


def log_digest(store_dir: Path) -> tuple[int, int]:
    """(events, last seq) of a store: what a test that only reads leaves as it was."""
    from m2store import Store

    with Store.open(store_dir, read_only=True) as store:
        return store.sql("SELECT count(*), coalesce(max(seq), 0) FROM events")[1][0]
