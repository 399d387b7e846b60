"""The store-less search (``miner.scratch``, what ``trainer.scorers`` and the benchmarks mine
with) stops by the one stop rule, ``miner.search.stop_reason``: a call budget stops it."""

from __future__ import annotations

from environments.phone import instantiate
from miner import config as mconfig
from miner import scratch
from miner.search import stop_reason

AGENTS = {"infer": [{"backend": "simulated", "hit_rate": 0.0}], "orchestra": {"backend": "simulated"},
          "judge": {"backend": "simulated", "outcome_precision": 1.0}}


def _scratch(search: dict) -> scratch.ScratchTree:
    cfg = mconfig.MiningConfig.from_dict({"search": {"k": 4, **search},
                                          "environment": {"kind": "virtual-phone", "render": False},
                                          "agents": AGENTS})
    env = mconfig.build_environment(cfg)
    return scratch.mine(instantiate("maps.route", seed=0), env, mconfig.build_agents(cfg, env), cfg.search)


def test_a_call_budget_stops_a_scratch_search():
    got = _scratch({"iterations": 10_000, "max_calls": 60})
    tree = got.tree
    assert not tree.successes and tree.iterations < 10_000
    assert tree.model_calls >= 60
    assert stop_reason(tree, got.context.config) == "budget"
    per_iteration = tree.model_calls / tree.iterations
    assert tree.model_calls - 60 < per_iteration + 10  # stopped at the first check past the budget


def test_a_scratch_search_counts_what_its_agents_spent():
    got = _scratch({"iterations": 3})
    tree = got.tree
    assert tree.iterations == 3 and len(got.agent_s) == 3
    assert tree.model_calls > 0 and tree.env_steps > 0
    assert all(s >= 0.0 for s in got.agent_s)
    # every judged node has the judge's rationale, from its judgment's row
    assert got.rationale and set(got.rationale) == {i for i, n in tree.nodes.items() if i and n.reward is not None}
