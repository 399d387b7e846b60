"""Cost accounting from the usage the events record: per run, tree, trajectory and image."""

from __future__ import annotations

import json
import random

import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from m2.cli import cli
from m2store import Store
from m2store import events as E
from m2store.reducer import fold
from m2store.synthetic import recorded, tree_batches
from viewer.cost import PriceError, PriceTable, tree_cost


def _usage_everywhere(batches, rng):
    """Give every model answer of synthetic batches a usage, as a served backend records it."""
    def u():
        return E.Usage(calls=1, prompt_tokens=rng.randrange(2000), completion_tokens=rng.randrange(200),
                       latency_s=rng.random())

    out = []
    for b in batches:
        nb = []
        for ev in b:
            if isinstance(ev, E.TreeStarted):
                ev = ev.model_copy(update={"agents": {"infer": [{"backend": "openai:big", "count": 3}],
                                                      "orchestra": "openai:big", "judge": "openai:judge"}})
            elif isinstance(ev, E.CandidatesProposed):
                ev = ev.model_copy(update={"candidates": [c.model_copy(update={"usage": u(), "backend": "openai:big"})
                                                          for c in ev.candidates]})
            elif isinstance(ev, E.CandidatesMerged):
                ev = ev.model_copy(update={"usage": u()})
            elif isinstance(ev, E.CandidatesRanked):
                ev = ev.model_copy(update={"queries": [q.model_copy(update={"usage": u()}) for q in ev.queries]})
            elif isinstance(ev, E.NodeJudged) and ev.outcome is not None:
                ev = ev.model_copy(update={"outcome": ev.outcome.model_copy(
                    update={"usage": u(), "backend": "openai:judge"})})
            elif isinstance(ev, E.NodeExpanded):
                ev = ev.model_copy(update={"cost": ev.cost.model_copy(update={"device_s": rng.random()})})
            nb.append(ev)
        out.append(nb)
    return out


def _events(seed, iterations):
    rng = random.Random(seed)
    return recorded("t-cost", _usage_everywhere(list(tree_batches(rng, iterations, p_success=0.2)), rng))


PRICES = PriceTable.from_config({
    "device_per_hour": 3.6,
    "openai": {"prompt_per_mtok": 1.0, "completion_per_mtok": 2.0, "judge": {"per_call": 0.01}},
})


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), iterations=st.integers(1, 40))
def test_calls_tokens_and_money_add_up(seed, iterations):
    events = _events(seed, iterations)
    state = fold(events, "t-cost")
    c = tree_cost("t-cost", events, PRICES)
    mining = [c.by_role[r] for r in ("infer", "orchestra", "judge", "rollout") if r in c.by_role]
    assert sum(t.calls for t in mining) == state.model_calls  # the reducer's own count
    assert sum(t.prompt_tokens + t.completion_tokens for t in mining) == state.tokens
    # money by hand: tokens of openai:big at the kind's price, a cent per judge call, device time
    big, judge = c.by_backend.get("openai:big"), c.by_backend.get("openai:judge")
    want = (big.prompt_tokens * 1.0 + big.completion_tokens * 2.0) / 1e6 if big else 0.0
    want += 0.01 * judge.calls if judge else 0.0
    want += c.total.device_s * 3.6 / 3600
    assert c.total.money == pytest.approx(want)
    assert c.total.unpriced_calls == 0
    assert c.total.env_steps == state.env_steps
    assert [t.node_id for t in c.trajectories] == state.successes
    assert c.images == sum(state.nodes[n].depth for n in state.successes)
    if c.trajectories:
        assert sum(t.share for t in c.trajectories) == pytest.approx(c.total.money)
        for t in c.trajectories:  # what was spent on a path is part of the whole
            assert t.path.money <= c.total.money + 1e-12


def test_prices_by_kind_model_and_name():
    t = PriceTable.from_config({"currency": "EUR", "openai": {"per_call": 1.0, "qwen": {"per_call": 2.0}},
                                "offline-infer": {"per_call": 0.5}})
    assert t.currency == "EUR"
    assert t.price("openai:qwen").per_call == 2.0
    assert t.price("openai:other").per_call == 1.0
    assert t.price("offline-infer").per_call == 0.5
    assert t.price("offline-judge") is None and t.price("transformers:x") is None


@pytest.mark.parametrize("table, message", [
    ({"openai": {"per_token": 1}}, "unknown key 'per_token'"),
    ({"openai": {"per_call": -1}}, "must be a number >= 0"),
    ({"openai": {"per_call": "1"}}, "must be a number >= 0"),
    ({"openai": 3}, "must be a table of prices"),
    ({"device_per_hour": "x"}, "device_per_hour"),
])
def test_bad_price_tables_say_what_is_wrong(table, message):
    with pytest.raises(PriceError, match=message):
        PriceTable.from_config(table)


def test_m2_cost_table_json_and_errors(tmp_path):
    store = tmp_path / "store"
    rng = random.Random(1)
    with Store.open(store, durable=False) as s:
        for i in range(2):
            v = 0
            for b in _usage_everywhere(list(tree_batches(random.Random(i), 20, p_success=0.3)), rng):
                v = s.append(f"t-c{i}", v, b).version
    cfg = tmp_path / "m2.toml"
    cfg.write_text('[search]\nk = 3\n\n[prices]\ncurrency = "USD"\ndevice_per_hour = 1.0\n\n'
                   '[prices.openai]\nprompt_per_mtok = 1.0\ncompletion_per_mtok = 2.0\n')
    r = CliRunner().invoke(cli, ["cost", "--store", str(store), "--config", str(cfg), "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.output)
    assert {t["tree_id"] for t in data["trees"]} == {"t-c0", "t-c1"}
    s = data["summary"]
    assert s["money"] > 0 and s["unpriced_backends"] == []
    assert s["money_per_image"] == pytest.approx(s["money"] / s["images"])
    assert sum(t["total"]["calls"] for t in data["trees"]) == s["calls"]
    assert data["runs"]["-"]["trees"] == 2
    table = CliRunner().invoke(cli, ["cost", "--store", str(store), "--config", str(cfg), "--trajectories"])
    assert table.exit_code == 0 and "openai:big" in table.output and "per image" in table.output
    one = json.loads(CliRunner().invoke(cli, ["cost", "t-c1", "--store", str(store), "--json"]).output)
    assert [t["tree_id"] for t in one["trees"]] == ["t-c1"] and one["summary"]["money"] == 0
    assert one["summary"]["unpriced_backends"] == ["openai:big", "openai:judge"]
    # the mining config with its [prices] section is still a valid mining config
    from miner.config import load
    assert load(cfg).search.k == 3
    bad = tmp_path / "bad.toml"
    bad.write_text("[prices.openai]\nper_token = 1\n")
    r = CliRunner().invoke(cli, ["cost", "--store", str(store), "--config", str(bad)])
    assert r.exit_code == 1 and "unknown key 'per_token'" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(cli, ["cost", "--store", str(tmp_path / "none")])
    assert r.exit_code == 1 and "no m2 store" in r.output


def test_a_bad_price_table_in_a_file_names_the_file_and_the_table(tmp_path):
    cfg = tmp_path / "m2.toml"
    cfg.write_text("[prices]\nopenai = 3\n")
    r = CliRunner().invoke(cli, ["cost", "--store", str(tmp_path / "s"), "--config", str(cfg)])
    assert r.exit_code == 1
    assert r.stderr.strip() == (f"m2: {cfg}: prices.openai must be a table of prices, "
                                "e.g. [prices.openai] per_call = 0.001")
