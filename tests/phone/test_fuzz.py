"""Random action sequences never crash the phone nor leave it inconsistent."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from miner.actions import Action
from miner.phone import TASKS, VirtualPhone, instantiate, list_apps

PHONE = VirtualPhone(seed=1)

point = st.tuples(st.integers(0, 1200), st.integers(0, 2600))
action = st.one_of(
    st.tuples(st.just("element"), st.integers(0, 200)),
    st.tuples(st.just("long"), st.integers(0, 200)),
    st.builds(lambda p: Action(action="click", coordinate=p), point),
    st.builds(lambda a, b: Action(action="swipe", coordinate=a, coordinate2=b), point, point),
    st.builds(lambda t: Action(action="type", text=t), st.text(min_size=1, max_size=12).filter(str.strip)),
    st.builds(lambda k: Action(action="key", text=k), st.sampled_from(
        ["enter", "back", "home", "del", "volume_up", "volume_down", "space", "menu", "x", "F13"])),
    st.builds(lambda b: Action(action="system_button", button=b), st.sampled_from(["Back", "Home", "Menu", "Enter"])),
    st.builds(lambda a: Action(action="open", text=a), st.sampled_from(list_apps() + ["nope"])),
    st.builds(lambda t: Action(action="wait", time=t), st.floats(0, 5)),
    st.just(Action(action="terminate", status="failure")),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(template=st.sampled_from(sorted(TASKS)), steps=st.lists(action, min_size=1, max_size=25))
def test_random_sequences_keep_invariants(template, steps):
    task = instantiate(template, 0)
    PHONE.reset_state(task)
    clock = PHONE.clock
    for step in steps:
        if isinstance(step, tuple):  # tap a real element: reaches deep screens more often
            els = [e for e in PHONE.elements() if (e.long_clickable if step[0] == "long" else e.clickable)]
            if not els:
                continue
            el = els[step[1] % len(els)]
            kind = "long_press" if step[0] == "long" else "click"
            step = Action(action=kind, coordinate=el.center, **({"time": 1.0} if kind == "long_press" else {}))
        before = PHONE.snapshot()
        result = PHONE.execute(step)
        if not result.ok:
            assert result.error and PHONE.snapshot() == before
        assert PHONE.clock >= clock
        clock = PHONE.clock
        assert PHONE.invariants() == []
    isinstance(PHONE.check(task), bool)
