"""What each agent is shown at every call, and what each variant's model calls add up to."""

import pytest

from environments.phone import instantiate
from m2agents import backends
from m2core.actions import action_from_json
from m2store import Store
from miner import config as mconfig
from miner.search import SearchConfig
from miner.session import MiningSession

from .scripted import ScriptedInfer, ScriptedJudge

AGENTS = {"infer": [{"backend": "simulated", "hit_rate": 0.5, "duplicate_rate": 0.3}],
          "orchestra": {"backend": "simulated"}, "judge": {"backend": "simulated"}}


class Recording:
    """Wraps an agent and records, for every call, the actions of the history it was shown
    and the screen (UI hash) it was shown."""

    def __init__(self, agent, calls, role):
        self._agent, self._calls, self._role = agent, calls, role
        self.name = agent.name
        self.simulated = getattr(agent, "simulated", False)

    def describe(self):
        return self._agent.describe()

    def __getattr__(self, method):
        fn = getattr(self._agent, method)

        def call(intent, observation, *rest):
            if method != "merge":
                history = rest[0]
                self._calls.append((self._role, method, tuple(repr(s.action.to_args()) for s in history),
                                    observation.ui_hash()))
            return fn(intent, observation, *rest)
        return call


def _mine(tmp_path, variant, task_id, iterations, agents=AGENTS, **search):
    cfg = mconfig.MiningConfig.from_dict({"search": {"variant": variant, "iterations": iterations, "k": 3, **search},
                                          "environment": {"kind": "virtual-phone", "render": False},
                                          "agents": agents})
    env = mconfig.build_environment(cfg)
    agents = mconfig.build_agents(cfg, env)
    calls = []
    agents.infer = [(Recording(a, calls, "infer"), n) for a, n in agents.infer]
    agents.judge = Recording(agents.judge, calls, "judge")
    agents.orchestra = Recording(agents.orchestra, calls, "orchestra")
    store = Store.open(tmp_path / f"s-{variant}")
    session = MiningSession(store, env, agents, cfg.search)
    result = session.mine(instantiate(task_id, seed=2))
    return store, store.fold(result.tree_id), calls


def _screens(store, state):
    """(history actions, UI hash) of every node of the tree and every rollout step."""
    out = set()
    for n in state.nodes.values():
        if n.observation:
            acts = tuple(repr(state.nodes[p].action.to_args()) for p in state.path_to(n.node_id)[1:])
            out.add((acts, n.observation["ui_hash"]))
    for ev in store.events(state.tree_id):
        if ev.type == "rollout_finished":
            node = ev.payload["node_id"]
            acts = tuple(repr(state.nodes[p].action.to_args()) for p in state.path_to(node)[1:])
            for st in ev.payload["steps"]:
                if st.get("observation"):
                    acts = acts + (repr(action_from_json(st["action"]).to_args()),)
                    out.add((acts, st["observation"]["ui_hash"]))
    return out


@pytest.mark.parametrize("variant", ["m2", "vanilla"])
def test_every_agent_sees_each_step_of_its_node_once(tmp_path, variant):
    """History length == node depth: at every call of the InferAgent, the OrchestraAgent and
    the JudgeAgent, the history is exactly the root-to-node path of the screen shown (for a
    rollout, that path plus the rollout's steps), never a step twice (issue 15)."""
    store, state, calls = _mine(tmp_path, variant, "calendar.create_event", 12)
    screens = _screens(store, state)
    roles = {(r, m) for r, m, _, _ in calls}
    assert {("infer", "propose"), ("judge", "outcome")} <= roles
    assert ("judge", "process") in roles if variant == "m2" else ("judge", "process") not in roles
    for role, method, acts, screen in calls:
        assert (acts, screen) in screens, f"{role}.{method} was shown a history of {len(acts)} steps that " \
                                          "is not the path to the screen it was shown"
    store.close()


def test_vanilla_calls_per_iteration_are_what_the_docs_say(tmp_path):
    """docs/ARCHITECTURE.md: vanilla spends K proposals when it expands, one outcome judgment
    of the new node, and, if that says intermediate, one InferAgent call per rollout step
    plus one outcome judgment of the rollout's end; no process judgment, no OrchestraAgent."""
    store, state, calls = _mine(tmp_path, "vanilla", "maps.route", 10)
    events = store.events(state.tree_id)
    batches, cur = [], None
    for ev in events:
        if ev.type == "node_selected":
            cur = []
            batches.append(cur)
        if cur is not None:
            cur.append(ev)
    assert len(batches) == state.iterations == 10
    total = 0
    for batch in batches:
        types = [e.type for e in batch]
        spent = sum(_calls(e) for e in batch)
        expected = 3 * ("candidates_proposed" in types)
        judged = [e for e in batch if e.type == "node_judged"]
        assert len(judged) == 1 and not judged[0].payload.get("process")
        expected += 1
        for ro in (e for e in batch if e.type == "rollout_finished"):
            steps = ro.payload["steps"]
            ended = not steps or steps[-1].get("action") is not None
            expected += len(steps) + (1 if steps and ended else 0)
        assert "candidates_merged" not in types and "candidates_ranked" not in types
        assert spent == expected, (types, spent, expected)
        total += spent
    assert total == state.model_calls == len(calls)
    store.close()


def _calls(ev):
    p = ev.payload
    if ev.type == "candidates_proposed":
        return sum(c["usage"]["calls"] for c in p["candidates"])
    if ev.type == "node_judged":
        return sum(p[k]["usage"]["calls"] for k in ("outcome", "process") if p.get(k))
    if ev.type in ("rollout_finished", "candidates_merged"):
        return p["usage"]["calls"]
    if ev.type == "candidates_ranked":
        return sum(q["usage"]["calls"] for q in p["queries"])
    return 0


class RecordingInfer(ScriptedInfer):
    def __init__(self, outputs):
        super().__init__(outputs)
        self.shown = []

    def propose(self, intent, observation, history, previous):
        self.shown.append((len(history), [c.raw for c in previous]))
        return super().propose(intent, observation, history, previous)


def test_widening_asks_for_k_more_showing_every_earlier_candidate(tmp_path):
    from environments.phone import VirtualPhone
    from m2core.actions import Action, format_action
    from miner.search import Agents

    from .scripted import ScriptedOrchestra

    taps = [format_action(Action(action="click", coordinate=(60 + 90 * (t % 11), 200 + 150 * (t // 11))))
            for t in range(30)]  # far apart: no two are equivalent
    infer = RecordingInfer(taps)
    judge = ScriptedJudge(logits=(-3.0, 3.0))  # every step judged poor (reward ~0.0025)
    agents = Agents(infer=[(infer, 3)], judge=judge, orchestra=ScriptedOrchestra())
    cfg = SearchConfig(k=3, iterations=4, c=0.0, widen=True, widen_below=0.5, max_widenings=1, max_depth=1)
    with Store.open(tmp_path / "s") as store:
        session = MiningSession(store, VirtualPhone(render=False), agents, cfg)
        state = store.fold(session.mine(instantiate("settings.dark", seed=0)).tree_id)
        proposed = [e for e in store.events(state.tree_id) if e.type == "candidates_proposed"]
    # round 1 at the root: 3 candidates; the 3 children are executed and judged poor; then
    # the root is widened: 3 more, the InferAgent shown all 3 earlier ones and its own so far
    assert [e.payload["node_id"] for e in proposed] == [0, 0]
    assert [c["index"] for c in proposed[1].payload["candidates"]] == [3, 4, 5]
    first_round = [c["raw"] for c in proposed[0].payload["candidates"]]
    assert infer.shown[3][0] == 0 and sorted(infer.shown[3][1]) == sorted(first_round)
    assert sorted(infer.shown[5][1][:3]) == sorted(first_round) and len(infer.shown[5][1]) == 5
    assert len(state.nodes[0].children) == 6 and state.nodes[0].rounds == 2


def test_no_widening_without_the_option_or_past_its_rounds(tmp_path):
    from environments.phone import VirtualPhone
    from m2core.actions import Action, format_action
    from miner.search import Agents

    from .scripted import ScriptedOrchestra

    taps = [format_action(Action(action="click", coordinate=(60 + 90 * (t % 11), 200 + 150 * (t // 11))))
            for t in range(30)]
    for widen, rounds in ((False, 1), (True, 2)):
        infer = RecordingInfer(taps)
        agents = Agents(infer=[(infer, 3)], judge=ScriptedJudge(logits=(-3.0, 3.0)), orchestra=ScriptedOrchestra())
        cfg = SearchConfig(k=3, iterations=30, widen=widen, max_widenings=1, max_depth=1)
        with Store.open(tmp_path / f"s{widen}") as store:
            session = MiningSession(store, VirtualPhone(render=False), agents, cfg)
            state = store.fold(session.mine(instantiate("settings.dark", seed=0)).tree_id)
        assert state.nodes[0].rounds == rounds and state.outcome == "exhausted"


def test_the_recyclers_judge_sees_each_step_of_the_path_once(tmp_path):
    """Intent recycling asks the JudgeAgent about a node with its path: depth-many steps."""
    from recycler.recycle import RecycleConfig, Recycler

    store, state, _ = _mine(tmp_path, "m2", "calendar.create_event", 15)
    judged = []
    judge = Recording(backends.make_agent("judge", {"backend": "simulated"}, 0, _phone_for(state)), judged, "judge")
    recycler = Recycler(store, RecycleConfig(min_score=0.0), judge=judge, include_simulated=True)
    recycler.run([state.tree_id])
    assert judged, "the recycler asked the judge nothing"
    screens = _screens(store, state)
    for _, _, acts, screen in judged:
        assert (acts, screen) in screens
    store.close()


def _phone_for(state):
    from environments.phone import VirtualPhone
    from m2core.environment import Task

    phone = VirtualPhone(render=False)
    phone.reset(Task.from_dict(state.task))
    return phone
