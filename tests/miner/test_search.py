"""The search on constructed cases: UCT, merge and rank, invalid output, environment errors."""

import math
import random

import pytest

from environments.phone import VirtualPhone, instantiate
from m2core.actions import Action, format_action
from m2core.environment import DeviceError
from m2store import Store
from m2store import events as E
from m2store.reducer import fold
from m2store.synthetic import fake_observation, recorded
from miner.search import Agents, SearchConfig, dead_nodes, priors, select, uct
from miner.session import MiningSession

from .scripted import ScriptedInfer, ScriptedJudge, ScriptedOrchestra

MAIL = format_action(Action(action="click", coordinate=(945, 1035)))
MAIL_AGAIN = format_action(Action(action="click", coordinate=(900, 1000)))  # same icon: equivalent
SWIPE = format_action(Action(action="swipe", coordinate=(540, 1800), coordinate2=(540, 900)))
BACK = format_action(Action(action="system_button", button="Back"))
BROKEN = '<tool_call>\n{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [1, 2, 3]}}\n</tool_call>'


def _tree(batches):
    return fold(recorded("t", batches), "t")


def _child(i, rank, prior):
    return E.NewChild(node_id=i, candidate=rank, action={"action": "wait", "time": 1.0}, rank=rank, prior=prior)


def test_uct_prefers_untried_siblings_by_rank_and_visited_children_by_value():
    obs = fake_observation(random.Random(0))
    batches = [[E.TreeStarted(intent="x", root=obs)],
               [E.NodeSelected(node_id=0, path=[0]),
                E.ChildrenCreated(parent_id=0, children=[_child(1, 0, 0.5), _child(2, 1, 0.4), _child(3, 2, 0.2)]),
                E.NodeExpanded(node_id=1, action={"action": "wait", "time": 1.0}, observation=obs),
                E.NodeJudged(node_id=1, status="intermediate", reward=0.1),
                E.Backpropagated(node_id=1, reward=0.1, path=[0, 1])]]
    tree = _tree(batches)
    cfg = SearchConfig(c=1.0)
    # N(root) = 1: ln 1 = 0, so scores are plain values: child 2 (0.4) beats child 1 (0.1)
    assert select(tree, cfg)[0] == [0, 2]
    assert uct(tree.nodes[2], 1, 1.0) == pytest.approx(0.4)
    # a good first child is followed deeper instead (its own children do not exist yet)
    good = _tree([batches[0], batches[1][:3] + [
        E.NodeJudged(node_id=1, status="intermediate", reward=0.9),
        E.Backpropagated(node_id=1, reward=0.9, path=[0, 1])]])
    assert select(good, cfg)[0] == [0, 1]
    # with more visits the exploration bonus grows for the less visited
    for _ in range(4):
        tree.nodes[0].n += 1
    expect = max([1, 2, 3], key=lambda i: (uct(tree.nodes[i], tree.nodes[0].n, 1.0), -i))
    assert select(tree, cfg)[0][-1] == expect
    assert uct(tree.nodes[1], 5, 1.0) == pytest.approx(0.1 + math.sqrt(math.log(5) / 1))


def test_dead_nodes_are_never_selected():
    obs = fake_observation(random.Random(0))
    batches = [[E.TreeStarted(intent="x", root=obs)],
               [E.NodeSelected(node_id=0, path=[0]),
                E.ChildrenCreated(parent_id=0, children=[_child(1, 0, 0.5), _child(2, 1, 0.4)]),
                E.NodeExpanded(node_id=1, action={"action": "wait", "time": 1.0}, ok=False, error="x"),
                E.Backpropagated(node_id=1, reward=0.0, path=[0, 1])],
               [E.NodeSelected(node_id=2, path=[0, 2]),
                E.NodeExpanded(node_id=2, action={"action": "wait", "time": 1.0}, observation=obs),
                E.NodeJudged(node_id=2, status="failure", reward=0.0),
                E.Backpropagated(node_id=2, reward=0.0, path=[0, 2])]]
    tree = _tree(batches)
    cfg = SearchConfig()
    assert dead_nodes(tree, cfg) == {0, 1, 2}
    assert select(tree, cfg) is None


def test_initial_values_decrease_by_rank():
    assert priors(SearchConfig(), 3) == [0.5, 0.35, 0.2]
    assert priors(SearchConfig(variant="vanilla"), 3) == [0.35] * 3
    assert priors(SearchConfig(), 1) == [0.5]


def _session(store_dir, agents, **cfg):
    store = Store.open(store_dir, durable=False)
    phone = VirtualPhone()
    return store, MiningSession(store, phone, agents, SearchConfig(**cfg), seed=0)


def test_merge_rank_and_expand_as_the_paper_describes(store_dir):
    orch = ScriptedOrchestra(preference=("click", "swipe", "system_button"))
    agents = Agents(infer=[(ScriptedInfer([MAIL, MAIL_AGAIN, SWIPE, BROKEN, BACK]), 5)],
                    judge=ScriptedJudge(success_label="Inbox"), orchestra=orch)
    store, session = _session(store_dir, agents, k=5, iterations=3)
    result = session.mine(instantiate("launcher.open_app", seed=1))
    events = store.events(result.tree_id)
    types = [e.type for e in events]
    assert types[:9] == ["tree_started", "node_selected", "candidates_proposed", "candidates_merged",
                         "candidates_ranked", "children_created", "node_expanded", "node_judged", "backpropagated"]
    proposed = events[2].payload["candidates"]
    assert [c["action"] is None for c in proposed] == [False, False, False, True, False]
    assert "coordinate" in proposed[3]["error"]
    assert events[3].payload["groups"] == [[0, 1], [2], [4]]
    ranked = events[4].payload
    assert ranked["order"] == [0, 2, 4] and len(ranked["queries"]) == 2  # K' - 1 questions
    assert orch.queries == [["click", "swipe", "system_button"], ["swipe", "system_button"]]
    kids = events[5].payload["children"]
    assert [c["candidate"] for c in kids] == [0, 2, 4] and [c["prior"] for c in kids] == [0.5, 0.35, 0.2]
    assert events[6].payload["node_id"] == kids[0]["node_id"] and events[6].payload["ok"]
    assert events[7].payload["status"] == "success" and events[7].payload["reward"] == 1.0
    assert types[-1] == "tree_finished" and result.success
    assert events[-1].payload["best_path"] == [0, kids[0]["node_id"]]
    store.close()


def test_malformed_output_becomes_an_invalid_candidate_and_the_search_goes_on(store_dir):
    agents = Agents(infer=[(ScriptedInfer([BROKEN, "no tool call at all", MAIL]), 3)],
                    judge=ScriptedJudge(success_label="Inbox"), orchestra=ScriptedOrchestra())
    store, session = _session(store_dir, agents, k=3, iterations=5)
    result = session.mine(instantiate("launcher.open_app", seed=1))
    cands = store.sql("SELECT valid, error FROM candidates WHERE tree_id = ? ORDER BY seq, candidate",
                      [result.tree_id])[1]
    assert [v for v, _ in cands[:3]] == [False, False, True]
    assert cands[1][1] and "JSON" in cands[1][1]
    assert result.success
    store.close()


def test_all_invalid_proposals_kill_the_node_not_the_tree(store_dir):
    agents = Agents(infer=[(ScriptedInfer([BROKEN]), 2)], judge=ScriptedJudge(), orchestra=ScriptedOrchestra())
    store, session = _session(store_dir, agents, k=2, iterations=5)
    result = session.mine(instantiate("launcher.open_app", seed=1))
    assert result.outcome == "exhausted" and result.iterations == 1
    store.close()


class FlakyPhone(VirtualPhone):
    """A phone whose connection drops on chosen execute calls."""

    def __init__(self, fail_on, **kw):
        super().__init__(**kw)
        self.fail_on = set(fail_on)
        self.executes = 0

    def execute(self, action):
        self.executes += 1
        if self.executes in self.fail_on:
            raise DeviceError("connection to the device dropped")
        return super().execute(action)


@pytest.mark.parametrize("fail_on,expect_ok", [({1}, True), ({1, 2, 3}, False)])
def test_environment_errors_become_events_and_a_retry_or_a_failed_node(store_dir, fail_on, expect_ok):
    agents = Agents(infer=[(ScriptedInfer([MAIL]), 1)], judge=ScriptedJudge(success_label="Inbox"),
                    orchestra=ScriptedOrchestra())
    store = Store.open(store_dir, durable=False)
    session = MiningSession(store, FlakyPhone(fail_on), agents, SearchConfig(k=1, iterations=3, retries=2))
    result = session.mine(instantiate("launcher.open_app", seed=1))
    failed = [e.payload for e in store.events(result.tree_id) if e.type == "environment_failed"]
    assert [f["attempt"] for f in failed] == sorted(fail_on)
    assert [f["will_retry"] for f in failed] == [a <= 2 for a in sorted(fail_on)]
    expanded = [e.payload for e in store.events(result.tree_id) if e.type == "node_expanded"][0]
    assert expanded["ok"] is expect_ok
    assert result.success is expect_ok
    tree = store.fold(result.tree_id)
    assert tree.finished and tree.env_failures == len(fail_on)
    store.close()


class ReadOnlyNodes(dict):
    """A tree's node table that refuses every write (a write, even undone later, is the bug)."""

    def _refuse(self, *args, **kw):
        raise AssertionError("the iteration wrote to the live tree")

    __setitem__ = __delitem__ = pop = popitem = update = setdefault = clear = _refuse


class HalfReward:
    """A simulation of the test's own: every executed node earns 0.25, nothing judged."""

    name = "half"

    def __init__(self):
        self.nodes = []

    def simulate(self, ctx, tree, node, obs):
        self.nodes.append(node.node_id)
        return [], 0.25


def test_an_iteration_reads_the_live_tree_and_never_changes_it(store_dir):
    """The live tree changes only when the session folds a committed batch in; the loop takes
    its strategies as arguments (here a simulation of the test's own)."""
    import copy

    from miner.search import ORCHESTRATED, iteration

    agents = Agents(infer=[(ScriptedInfer([MAIL, SWIPE, BACK]), 3)], judge=ScriptedJudge(success_label="Never"),
                    orchestra=ScriptedOrchestra())
    store, session = _session(store_dir, agents, k=3, iterations=6)
    tree, ctx = session.start(instantiate("launcher.open_app", seed=1))
    half = HalfReward()
    for _ in range(6):
        before = copy.deepcopy(tree)
        tree.nodes = ReadOnlyNodes(tree.nodes)
        batch = iteration(ctx, tree, expansion=ORCHESTRATED, simulation=half)
        tree.nodes = dict(tree.nodes)
        assert tree == before
        session.commit(tree, batch, tree.run_id)
        backed = [e for e in batch if isinstance(e, E.Backpropagated)]
        assert len(backed) == 1 and backed[0].reward == 0.25 and backed[0].node_id == half.nodes[-1]
        assert not any(isinstance(e, E.NodeJudged) for e in batch)
    assert len(half.nodes) == 6 and len(set(half.nodes)) == 6
    assert all(tree.nodes[n].expanded and tree.nodes[n].n >= 1 for n in half.nodes)
    store.close()
