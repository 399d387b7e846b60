"""The step-matching rules on hand-made cases, each at its threshold's edge."""

from __future__ import annotations

import pytest

from evaluation.steps import RULES, GoldStep, levenshtein_ratio, step_matches
from m2core.actions import Action

W, H = 1000, 2000
BOX = (100, 100, 200, 200)  # centre (150, 150), 100 x 100


def click_gold(box=BOX, point=(150, 150), kind="click"):
    return GoldStep(episode="e", step=0, action=kind, coordinate=point, box=box, width=W, height=H)


def click(x, y, kind="click"):
    return (Action(action=kind, coordinate=(x, y)) if kind == "click"
            else Action(action=kind, coordinate=(x, y), time=1.0))


def sr(gold, pred, rules):
    return step_matches(gold, pred, RULES[rules])[1]


@pytest.mark.parametrize("rules,scale", [("androidcontrol", 1.2), ("aitz", 1.2), ("aitw", 1.4)])
def test_click_inside_the_enlarged_box_edge(rules, scale):
    half = int(50 * scale)  # 60 for 1.2x, 70 for 1.4x
    gold = click_gold(point=(110, 110))  # gold tap near a corner: the box rule alone decides along x
    # right edge of the enlarged box, on the centre line (far from the gold point for L2 0.04)
    assert sr(gold, click(150 + half, 150), rules)
    assert sr(gold, click(150 - half, 150), rules)
    assert sr(gold, click(150, 150 + half), rules)
    if rules != "aitw":  # aitw's L2 0.14 would still accept one pixel further
        assert not sr(gold, click(150 + half + 1, 150), rules)
        assert not sr(gold, click(150, 150 - half - 1), rules)


def test_androidcontrol_l2_edge_outside_the_box():
    gold = click_gold(box=(0, 0, 10, 10), point=(5, 5))
    # dx / W = 40 / 1000 = 0.04 exactly: accepted; 41 px: rejected
    assert sr(gold, click(45, 5), "androidcontrol")
    assert not sr(gold, click(46, 5), "androidcontrol")
    # along y the screen is 2000 high: 80 px = 0.04
    assert sr(gold, click(5, 85), "androidcontrol")
    assert not sr(gold, click(5, 86), "androidcontrol")
    # aitz has no distance rule when the gold has a box
    assert not sr(gold, click(45, 5), "aitz")


def test_aitw_l2_edge_0_14():
    gold = click_gold(box=(0, 0, 10, 10), point=(5, 5))
    assert sr(gold, click(145, 5), "aitw")  # 140 / 1000 = 0.14
    assert not sr(gold, click(146, 5), "aitw")


def test_click_without_a_box_uses_distance():
    gold = GoldStep(episode="e", step=0, action="click", coordinate=(500, 1000), width=W, height=H)
    assert sr(gold, click(540, 1000), "androidcontrol") and not sr(gold, click(541, 1000), "androidcontrol")
    assert sr(gold, click(640, 1000), "aitz") and not sr(gold, click(641, 1000), "aitz")


def test_long_press_is_a_point_action_of_its_own_type():
    gold = click_gold(kind="long_press")
    assert step_matches(gold, click(150, 150, "long_press"), RULES["androidcontrol"]) == (True, True)
    assert step_matches(gold, click(150, 150), RULES["androidcontrol"]) == (False, False)


def swipe(x1, y1, x2, y2):
    return Action(action="swipe", coordinate=(x1, y1), coordinate2=(x2, y2))


def test_swipe_direction_by_dominant_axis_and_androidcontrol_flip(tmp_path):
    import json

    from evaluation.steps import load_gold

    gold = GoldStep(episode="e", step=0, action="swipe", direction="up", width=W, height=H)
    for rules in RULES:
        assert sr(gold, swipe(500, 1500, 510, 500), rules)  # finger up
        assert not sr(gold, swipe(500, 500, 510, 1500), rules)  # finger down
        assert not sr(gold, swipe(500, 1000, 900, 700), rules)  # dominant axis is x: right
    # AndroidControl gold names the scroll direction (content): "down" is a finger swipe up
    ep = {"episode_id": "ac", "goal": "g", "screenshots": ["a.png", "b.png"], "accessibility_trees": [None, None],
          "screenshot_widths": [W, W], "screenshot_heights": [H, H],
          "actions": [{"action_type": "scroll", "direction": "down"}], "step_instructions": ["scroll"]}
    f = tmp_path / "ac.jsonl"
    f.write_text(json.dumps(ep) + "\n")
    g = load_gold(f)["ac"][0]
    assert g.direction == "up"
    assert sr(g, swipe(500, 1500, 500, 500), "androidcontrol")
    assert not sr(g, swipe(500, 500, 500, 1500), "androidcontrol")


def typed(text):
    return Action(action="type", text=text)


def type_gold(text):
    return GoldStep(episode="e", step=0, action="type", text=text, width=W, height=H)


def test_type_substring_either_way_case_insensitive():
    g = type_gold("Call plumber")
    assert sr(g, typed("call PLUMBER tomorrow"), "androidcontrol")  # gold in prediction
    assert sr(g, typed("plumber"), "androidcontrol")  # prediction in gold
    assert not sr(g, typed("call plumbr"), "androidcontrol")
    assert sr(g, typed("anything"), "aitw")  # aitw: the type alone


def test_aitz_levenshtein_ratio_edge():
    # 5 letters, one substituted: ratio 2*4/10 = 0.8, not above 0.8
    assert levenshtein_ratio("hello", "hellx") == pytest.approx(0.8)
    assert not sr(type_gold("hello"), typed("hellx"), "aitz")
    # 6 letters, one substituted: 2*5/12 = 0.833 > 0.8
    assert sr(type_gold("hellos"), typed("hellxs"), "aitz")
    assert not sr(type_gold("hellos"), typed("hellxs"), "androidcontrol")  # no substring
    assert sr(type_gold("hello"), typed("say hello"), "aitz")  # substring also counts


def test_open_app_text_rule():
    g = GoldStep(episode="e", step=0, action="open", text="Settings", width=W, height=H)
    assert sr(g, Action(action="open", text="settings"), "androidcontrol")
    assert not sr(g, Action(action="open", text="Maps"), "androidcontrol")


def test_system_button_same_button():
    g = GoldStep(episode="e", step=0, action="system_button", button="Back", width=W, height=H)
    for rules in RULES:
        assert step_matches(g, Action(action="system_button", button="Back"), RULES[rules]) == (True, True)
        assert step_matches(g, Action(action="system_button", button="Home"), RULES[rules]) == (True, False)


def test_wait_and_terminate_by_type_alone():
    for kind, pred, other in (("wait", Action(action="wait", time=9.0), Action(action="wait", time=1.0)),
                              ("terminate", Action(action="terminate", status="failure"), None)):
        g = GoldStep(episode="e", step=0, action=kind, status="success" if kind == "terminate" else None,
                     width=W, height=H)
        for rules in RULES:
            assert step_matches(g, pred, RULES[rules]) == (True, True)
            assert step_matches(g, click(1, 1), RULES[rules]) == (False, False)
            assert step_matches(g, None, RULES[rules]) == (False, False)
