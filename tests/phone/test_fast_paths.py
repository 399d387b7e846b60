"""The search's fast paths give exactly what the plain code gives (issue 15's speed work)."""

import json
import random

from hypothesis import given, settings
from hypothesis import strategies as st

from environments.phone import VirtualPhone, instantiate, list_templates
from environments.phone.layout import _new_element
from environments.phone.oracle import state_key
from m2core.actions import Action, format_action
from m2core.environment import UIElement


def _walk(seed: int, steps: int):
    """States of a random walk over element taps, Back and Home from a task's start."""
    rng = random.Random(seed)
    templates = list_templates()
    phone = VirtualPhone(540, 1200, seed, render=False)
    phone.reset_state(instantiate(templates[seed % len(templates)].id, seed=seed))
    yield phone._state
    for _ in range(steps):
        taps = [e for e in phone.elements() if e.clickable]
        if taps and rng.random() < 0.8:
            action = Action(action="click", coordinate=rng.choice(taps).center)
        else:
            action = Action(action="system_button", button=rng.choice(["Back", "Home"]))
        phone.execute(action)
        yield phone._state


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 10_000))
def test_state_key_with_its_memo_is_the_plain_digest(seed):
    memo: dict = {}
    for state in _walk(seed, 25):
        assert state_key(state, memo) == state_key(state)


def test_state_key_memo_tells_apart_data_that_differs():
    phone = VirtualPhone(render=False)
    memo: dict = {}
    before = state_key(phone._state, memo)
    app = next(iter(phone._state["data"]))
    phone._state["data"][app] = {**phone._state["data"][app], "_probe": 1}
    assert state_key(phone._state, memo) == state_key(phone._state) != before


def test_a_fast_element_is_the_element_the_constructor_makes():
    kw = dict(bounds=(1, 2, 30, 40), text="Send", resource_id="com.m2.x:id/send", package="com.m2.x",
              clickable=True, selected=True)
    fast, plain = _new_element(dict(kw)), UIElement(**kw)
    assert fast == plain and hash(fast) == hash(plain)
    assert json.dumps(fast.to_dict()) == json.dumps(plain.to_dict())  # same fields, same order
    try:
        _new_element({**kw, "colour": "red"})
    except TypeError as err:
        assert "colour" in str(err)
    else:
        raise AssertionError("an unknown field was accepted")


@given(st.sampled_from(["click", "long_press", "wait"]), st.integers(0, 4000), st.integers(0, 4000),
       st.floats(0, 60, allow_nan=False))
def test_format_action_twice_is_format_action_once(kind, x, y, t):
    a = Action(action=kind, coordinate=(x, y), time=t) if kind == "long_press" else (
        Action(action="wait", time=t) if kind == "wait" else Action(action="click", coordinate=(x, y)))
    first = format_action(a)
    again = format_action(Action(**{k: getattr(a, k) for k in ("action", "coordinate", "time")}))
    assert first == again and json.loads(first.split("\n")[1])["arguments"] == a.to_args()


def test_a_zero_wait_and_a_negative_zero_wait_format_as_json_does():
    assert format_action(Action(action="wait", time=0.0)) != format_action(Action(action="wait", time=-0.0))
    assert '"time": -0.0' in format_action(Action(action="wait", time=-0.0))
