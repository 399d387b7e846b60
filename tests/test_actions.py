"""The action parser, smart_resize and action equivalence (m2core/actions.py)."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from m2core.actions import (
    ACTION_TYPES,
    Action,
    ActionError,
    _checked,
    _stored,
    action_from_json,
    equivalent,
    format_action,
    parse_action,
    smart_resize,
    swipe_direction,
    to_device,
    to_model,
)
from m2core.environment import UIElement

coord = st.tuples(st.integers(0, 5000), st.integers(0, 5000))
words = st.text(min_size=1, max_size=40).filter(lambda s: s.strip())
seconds = st.floats(0, 60, allow_nan=False)

actions = st.one_of(
    st.builds(lambda c: Action(action="click", coordinate=c), coord),
    st.builds(lambda c, t: Action(action="long_press", coordinate=c, time=t), coord, seconds),
    st.builds(lambda a, b: Action(action="swipe", coordinate=a, coordinate2=b), coord, coord),
    st.builds(lambda t: Action(action="type", text=t), words),
    st.builds(lambda t: Action(action="key", text=t), words),
    st.builds(lambda t: Action(action="wait", time=t), seconds),
    st.builds(lambda b: Action(action="system_button", button=b), st.sampled_from(["Back", "Home", "Menu", "Enter"])),
    st.builds(lambda t: Action(action="open", text=t), words),
    st.builds(lambda s: Action(action="terminate", status=s), st.sampled_from(["success", "failure"])),
)


@settings(max_examples=300, deadline=None)
@given(actions)
def test_every_valid_action_round_trips(a):
    assert parse_action(format_action(a)) == a
    assert parse_action(a.to_args()) == a
    assert parse_action(json.dumps(a.to_args())) == a
    assert parse_action({"name": "mobile_use", "arguments": json.dumps(a.to_args())}) == a
    assert parse_action(f"Thought: I will act.\n{format_action(a)}\nDone.") == a


def test_all_action_types_are_covered():
    assert set(ACTION_TYPES) == {"click", "long_press", "swipe", "type", "key", "wait", "system_button", "open",
                                 "terminate"}


@settings(max_examples=400, deadline=None)
@given(st.text())
def test_arbitrary_text_raises_only_action_error(s):
    try:
        parse_action(s)
    except ActionError:
        pass


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=12)
argument_like = st.dictionaries(
    st.sampled_from(["action", "coordinate", "coordinate2", "text", "time", "button", "status", "extra"]),
    json_values | st.sampled_from(list(ACTION_TYPES)) | st.lists(st.integers(-5, 5000), max_size=3), max_size=5)


@settings(max_examples=400, deadline=None)
@given(st.one_of(argument_like, st.builds(lambda a: {"name": "mobile_use", "arguments": a}, argument_like),
                 json_values))
def test_json_fuzz_raises_only_action_error(obj):
    for source in (json.dumps(obj), f"<tool_call>{json.dumps(obj)}</tool_call>"):
        try:
            parse_action(source)
        except ActionError:
            pass
    if isinstance(obj, dict):
        try:
            parse_action(obj)
        except ActionError:
            pass


@pytest.mark.parametrize("source,reason", [
    ("", "empty output"),
    ("I would click the button", "no <tool_call> block and no JSON object"),
    ("<tool_call>{not json}</tool_call>", "not valid JSON"),
    ('{"name": "other_tool", "arguments": {}}', "unknown tool 'other_tool'"),
    ('{"action": "tap", "coordinate": [1, 2]}', "unknown action type 'tap'"),
    ('{"coordinate": [1, 2]}', "missing 'action'"),
    ('{"action": "click"}', "click: missing parameter 'coordinate'"),
    ('{"action": "click", "coordinate": [1]}', "'coordinate' must be [x, y]"),
    ('{"action": "click", "coordinate": [-1, 5]}', "negative component"),
    ('{"action": "click", "coordinate": [1, 2], "text": "x"}', "click: unexpected parameter 'text'"),
    ('{"action": "type", "text": "   "}', "type: 'text' is empty"),
    ('{"action": "type", "text": 5}', "'text' must be a string"),
    ('{"action": "wait", "time": 600}', "'time' must be between 0 and 60"),
    ('{"action": "system_button", "button": "Power"}', "unknown button 'Power'"),
    ('{"action": "terminate", "status": "done"}', "status must be 'success' or 'failure'"),
    ('{"action": "click", "coordinate": [true, 2]}', "must be a number"),
])
def test_invalid_actions_say_why(source, reason):
    with pytest.raises(ActionError, match=reason.replace("[", r"\[").replace("(", r"\(")):
        parse_action(source)


def test_screen_bounds_and_long_press_default():
    with pytest.raises(ActionError, match=r"off the 1080x2400 screen"):
        parse_action('{"action": "click", "coordinate": [1080, 10]}', screen=(1080, 2400))
    assert parse_action('{"action": "long_press", "coordinate": [3, 4]}').time == 1.0


@settings(max_examples=300, deadline=None)
@given(st.integers(28, 5000), st.integers(28, 5000))
def test_smart_resize_properties(h, w):
    if max(h, w) / min(h, w) > 200:
        with pytest.raises(ValueError):
            smart_resize(h, w)
        return
    rh, rw = smart_resize(h, w)
    assert rh % 28 == 0 and rw % 28 == 0
    assert 4 * 28 * 28 <= rh * rw <= 16384 * 28 * 28
    # the aspect ratio survives up to the rounding of each side to a multiple of 28
    assert abs((rh / rw) / (h / w) - 1) <= 2 * (28 / rh + 28 / rw)
    # sides whose rounding to multiples of 28 lands in range are only rounded, not rescaled
    # (h * w in range is not enough: 37 x 85 rounds to 28 x 84, below the minimum)
    if 4 * 28 * 28 <= max(28, round(h / 28) * 28) * max(28, round(w / 28) * 28) <= 16384 * 28 * 28:
        assert abs(rh - h) <= 14 and abs(rw - w) <= 14


def test_smart_resize_known_values_and_mapping():
    assert smart_resize(2400, 1080) == (2408, 1092)
    assert smart_resize(2400, 1080, max_pixels=1280 * 28 * 28)[0] % 28 == 0
    a = Action(action="swipe", coordinate=(546, 1204), coordinate2=(546, 300))
    dev = to_device(a, (1092, 2408), (1080, 2400))
    assert dev.coordinate == (540, 1200)
    assert to_model(dev, (1080, 2400), (1092, 2408)).coordinate == (546, 1204)


def _el(bounds, **kw):
    return UIElement(bounds=bounds, **kw)


def test_equivalence_on_constructed_screens():
    row = _el((0, 100, 1080, 250), clickable=True, long_clickable=True, text="Rick")
    button = _el((800, 120, 1000, 230), clickable=True, text="Call")
    lst = _el((0, 100, 1080, 2000), scrollable=True)
    els = [lst, row, button]
    click = lambda x, y: Action(action="click", coordinate=(x, y))  # noqa: E731
    assert equivalent(click(100, 150), click(600, 200), els)          # same row
    assert not equivalent(click(100, 150), click(900, 150), els)      # row vs the button inside it
    assert equivalent(click(10, 3000), click(20, 3010), els)          # no element: by distance
    assert not equivalent(click(10, 3000), click(200, 3000), els)
    lp = lambda x, y: Action(action="long_press", coordinate=(x, y), time=1.0)  # noqa: E731
    assert equivalent(lp(50, 150), lp(700, 160), els)
    up = Action(action="swipe", coordinate=(500, 1500), coordinate2=(500, 500))
    up2 = Action(action="swipe", coordinate=(300, 1800), coordinate2=(320, 900))
    down = Action(action="swipe", coordinate=(500, 500), coordinate2=(500, 1500))
    assert swipe_direction(up) == "up" and equivalent(up, up2, els) and not equivalent(up, down, els)
    assert equivalent(Action(action="type", text="Hello  World"), Action(action="type", text="hello world"))
    assert not equivalent(Action(action="open", text="Maps"), Action(action="open", text="Mail"))
    assert equivalent(Action(action="wait", time=1), Action(action="wait", time=5))
    assert not equivalent(click(1, 1), Action(action="wait", time=1))
    assert not equivalent(Action(action="terminate", status="success"), Action(action="terminate", status="failure"))


@settings(max_examples=400, deadline=None)
@given(st.one_of(actions.map(lambda a: a.to_args()), argument_like,
                 st.builds(lambda a: {"name": "mobile_use", "arguments": a}, argument_like)))
def test_the_logs_form_is_decoded_as_the_full_checks_decode_it(obj):
    """action_from_json reads the form to_args writes without the full checks (the fold
    decodes every node's action): same action, same field types, or the same error."""
    def outcome(decode):
        try:
            a = decode(obj)
        except ActionError as err:
            return "error", str(err)
        return "action", a, {k: type(v) for k, v in a.__dict__.items()}

    assert outcome(action_from_json) == outcome(_checked)


@settings(max_examples=300, deadline=None)
@given(actions)
def test_every_action_in_the_logs_form_takes_the_fast_path(a):
    assert _stored(a.to_args()) == a
    assert _stored(json.loads(json.dumps(a.to_args()))) == a
