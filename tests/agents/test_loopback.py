"""The loopback model server answers with the simulated agents' actions behind the real
protocol (issue 11): a tree mined by the OpenAI-compatible backend through it equals the
tree the simulated backend mines directly, answer for answer."""

from __future__ import annotations

import dataclasses
import functools
import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("openai", reason="the openai extra is not installed (pip install -e '.[openai]')")

from environments.phone import VirtualPhone, instantiate
from m2agents import qwen
from m2agents.loopback import LoopbackModelServer, LoopbackProcess, SimulatedModel, _history
from m2core.actions import Action
from m2core.agents import Step
from m2store import Store
from miner import config as mconfig
from miner.search import SearchConfig
from miner.session import MiningSession

SEED = 3
TASKS = [instantiate("settings.wifi", seed=3), instantiate("notes.create_note", seed=4)]
DECISIONS = {"candidates_proposed", "candidates_merged", "children_created", "node_judged"}


def _mine(agents: dict, tmp_path) -> list[tuple]:
    cfg = mconfig.MiningConfig(search=SearchConfig(k=3, iterations=6, max_depth=6), agents=agents, seed=SEED)
    with Store.open(tmp_path, durable=False) as store:
        env = VirtualPhone(seed=cfg.seed)
        MiningSession(store, env, mconfig.build_agents(cfg, env), cfg.search, seed=cfg.seed,
                      environment_info={"kind": "virtual-phone"}).run(TASKS, config_record=cfg.to_dict())
        rows = store.sql("SELECT type, payload FROM events WHERE stream_id NOT LIKE 'run:%' ORDER BY seq")[1]
    out = []
    for kind, payload in rows:  # what the agents decided, not how they said it
        p = json.loads(payload)
        if kind == "candidates_proposed":
            out.append((kind, [c["action"] for c in p["candidates"]]))
        elif kind == "candidates_merged":
            out.append((kind, p["groups"]))
        elif kind == "children_created":
            out.append((kind, [(c["action"], c["rank"]) for c in p["children"]]))
        elif kind == "node_judged":
            out.append((kind, p["status"], round(p["reward"], 9)))
    return out


@pytest.mark.slow
def test_a_tree_mined_through_the_loopback_equals_the_simulated_agents_tree(tmp_path):
    sim = {"infer": [{"backend": "simulated"}], "orchestra": {"backend": "simulated"},
           "judge": {"backend": "simulated"}}
    direct = _mine(sim, tmp_path / "direct")
    with LoopbackModelServer(latency_s=0.0, lifetime_s=120, model=SimulatedModel(TASKS, seed=SEED,
                                                                                 agent_seed=SEED)) as server:
        spec = {"backend": "openai", "base_url": server.url, "model": "simulated", "retries": 0}
        served = _mine({"infer": [dict(spec)], "orchestra": dict(spec), "judge": dict(spec)}, tmp_path / "served")
        assert server.fallbacks == 0 and server.placed == server.requests > 0, server.unplaced
    assert {d[0] for d in direct} == DECISIONS
    assert served == direct


def test_a_request_it_cannot_place_gets_the_fallback_and_is_counted():
    obs = VirtualPhone(seed=SEED).reset(TASKS[0])
    with LoopbackModelServer(latency_s=0.0, lifetime_s=60, model=SimulatedModel(TASKS, seed=SEED)) as server:
        spec = {"backend": "openai", "base_url": server.url, "model": "simulated", "retries": 0}
        agent = mconfig.build_agents(mconfig.MiningConfig(agents={"infer": [spec], "orchestra": spec,
                                                                  "judge": spec})).judge
        assert agent.outcome("An intent no task has", obs, []).status == "intermediate"
        assert (server.placed, server.fallbacks) == (0, 1) and "no task has the intent" in server.unplaced
        assert agent.outcome(TASKS[0].intent, obs, []).status == "intermediate"
        assert (server.placed, server.fallbacks) == (1, 1)


def test_the_server_in_a_process_of_its_own_answers_and_counts():
    obs = VirtualPhone(seed=SEED).reset(TASKS[0])
    with LoopbackProcess(0.0, 60, model=functools.partial(SimulatedModel, TASKS, seed=SEED)) as server:
        spec = {"backend": "openai", "base_url": server.url, "model": "simulated", "retries": 0}
        agent = mconfig.build_agents(mconfig.MiningConfig(agents={"infer": [spec], "orchestra": spec,
                                                                  "judge": spec})).judge
        assert agent.outcome(TASKS[0].intent, obs, []).status == "intermediate"
        assert (server.requests, server.placed, server.fallbacks, server.max_in_flight) == (1, 1, 0, 1)
        server.reset_counts()
        assert server.requests == 0
    assert not server._proc.is_alive()


def test_two_tasks_with_one_intent_are_refused():
    twin = dataclasses.replace(TASKS[0], task_id="settings.wifi#other")
    with pytest.raises(ValueError, match="share the intent"):
        SimulatedModel([TASKS[0], twin])


_SCREEN = VirtualPhone(seed=SEED).reset(None)
_points = st.tuples(st.integers(0, 1079), st.integers(0, 2399))
_actions = st.one_of(
    st.builds(lambda p: Action(action="click", coordinate=p), _points),
    st.builds(lambda p, q: Action(action="swipe", coordinate=p, coordinate2=q), _points, _points),
    st.builds(lambda t: Action(action="type", text=t), st.text(min_size=1, max_size=30)),
    st.builds(lambda b: Action(action="system_button", button=b), st.sampled_from(["Back", "Home", "Enter"])),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(_actions, max_size=6))
def test_the_history_text_reads_back_as_the_device_actions(path):
    model, obs = SimulatedModel([]), _SCREEN
    text = "Task progress (the operations done on the device so far): " + qwen.history_text(
        [Step(action=a, description="") for a in path], obs)
    size = qwen.model_size(obs.width, obs.height)
    assert [model._device(a, size) for a in _history(text)] == path
