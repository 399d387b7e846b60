"""The golden-tree comparison: exact in every decision, tolerant only in floats (canon.py)."""

import copy
import json
from pathlib import Path

import pytest

from .canon import FLOAT_ABS, tree_differences

GOLDEN = json.loads((Path(__file__).with_name("golden") / "settings_wifi_messages_send.json").read_text())


def _first(trees, kind):
    return next(p for tree in trees for t, p in tree if t == kind)


def test_the_golden_trees_equal_themselves():
    assert tree_differences(copy.deepcopy(GOLDEN), GOLDEN) == []


def test_floats_may_move_as_much_as_another_cpus_kernels_move_them():
    got = copy.deepcopy(GOLDEN)
    for tree in got:
        for _, p in tree:
            if "uct" in p:
                p["uct"] = [u + 3e-6 for u in p["uct"]]
            if isinstance(p.get("reward"), float):
                p["reward"] *= 1 + 2e-6
    assert tree_differences(got, GOLDEN) == []
    _first(got, "node_selected")["uct"][0] += 10 * FLOAT_ABS
    assert len(tree_differences(got, GOLDEN)) == 1


@pytest.mark.parametrize("change", [
    lambda t: _first(t, "node_selected")["path"].append(1),  # another node selected
    lambda t: _first(t, "node_selected").update(node_id=5),
    lambda t: _first(t, "candidates_proposed")["candidates"][0]["action"]["coordinate"].__setitem__(0, 136),
    lambda t: _first(t, "node_judged").update(status="failure"),
    lambda t: _first(t, "children_created")["children"].pop(),
    lambda t: t[0].insert(1, t[0][1]),  # an event more
    lambda t: t[0].pop(1),
    lambda t: t.reverse(),  # the trees in another order
    lambda t: _first(t, "tree_finished")["totals"].update(model_calls=0),
])
def test_every_decision_is_compared_exactly(change):
    got = copy.deepcopy(GOLDEN)
    change(got)
    assert tree_differences(got, GOLDEN)


def test_a_printed_number_may_differ_by_one_in_its_last_digit_and_nothing_else():
    got = copy.deepcopy(GOLDEN)
    judged = next(p for tree in got for t, p in tree if t == "node_judged" and p.get("process"))
    text = judged["process"]["rationale"]  # e.g. "policy +1.80, relevance +0.75, new_sim +0.66"
    head, number = text.split(",")[0].split(" ")
    for printed, same in [(f"{float(number) + 0.01:+.2f}", True), (f"{float(number) + 0.03:+.2f}", False),
                          (f"{float(number):+.3f}", False)]:
        judged["process"]["rationale"] = text.replace(f"{head} {number}", f"{head} {printed}", 1)
        assert (tree_differences(got, GOLDEN) == []) is same, printed
    judged["process"]["rationale"] = text.replace(head, head + "s", 1)
    assert tree_differences(got, GOLDEN)
