"""Breadth-first exploration of every app: each clickable element does something, and the
pixels agree with the UI tree (every element's box holds ink)."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from environments.phone import VirtualPhone, list_apps
from environments.phone.layout import KEYBOARD_PKG
from m2core.actions import Action
from m2core.environment import ui_hash

MAX_SCREENS = 28


def _meaningful(phone) -> object:
    st = phone.ground_truth.state()
    st.pop("clock")
    for stack in st["stacks"].values():
        for fr in stack:
            fr.pop("until")
    return st


def _explore(app: str):
    phone = VirtualPhone(seed=3)
    phone.reset_state(None)
    assert phone.execute(Action(action="open", text=app)).ok
    seen, queue, screens = set(), deque([phone.snapshot()]), []
    while queue and len(screens) < MAX_SCREENS:
        snap = queue.popleft()
        phone.restore(snap)
        key = ui_hash(phone.elements(), phone.foreground)
        if key in seen:
            continue
        seen.add(key)
        screens.append(snap)
        for i, el in enumerate(phone.elements()):
            if not el.clickable:
                continue
            phone.restore(snap)
            phone._state["toast"] = None  # a toast is transient: judge the click, not the toast
            phone._layout = None
            before_ui, before = ui_hash(phone.elements(), phone.foreground), _meaningful(phone)
            result = phone.execute(Action(action="click", coordinate=el.center))
            assert result.ok, (app, el, result.error)
            assert not phone.invariants(), phone.invariants()
            changed = _meaningful(phone) != before or ui_hash(phone.elements(), phone.foreground) != before_ui
            idle = el.selected or el.focused or el.resource_id == f"{KEYBOARD_PKG}:id/key_delete"  # on ""
            assert changed or idle, f"{app}: clicking {el.label!r} did nothing"
            if el.package != KEYBOARD_PKG and phone.foreground != "launcher":
                queue.append(phone.snapshot())
    return phone, screens


@pytest.mark.parametrize("app", list_apps())
def test_every_clickable_does_something_and_bounds_hold_ink(app):
    phone, screens = _explore(app)
    assert len(screens) >= 3
    for snap in screens:
        phone.restore(snap)
        lay = phone.layout()
        pixels = np.asarray(phone.renderer.paint(lay.ops))
        for el in lay.elements:
            left, t, r, b = el.bounds
            # every other pixel: strokes are wider than 2 px
            region = pixels[t:b:2, left:r:2].reshape(-1, 3).astype(np.int32)
            packed = (region[:, 0] << 16) | (region[:, 1] << 8) | region[:, 2]
            values, counts = np.unique(packed, return_counts=True)
            assert len(values) >= 2, f"{app}: {el.label!r} at {el.bounds} is blank"
            if el.text and not el.scrollable:
                m = values[np.argmax(counts)]
                mode = np.array([(m >> 16) & 255, (m >> 8) & 255, m & 255])
                ink = np.abs(region - mode).sum(axis=1) > 60
                assert ink.mean() > 0.002, f"{app}: no ink for {el.text!r} in {el.bounds}"


def test_off_screen_and_bad_actions_are_rejected_not_raised(phone):
    phone.reset()
    before = phone.snapshot()
    r = phone.execute(Action(action="click", coordinate=(5000, 10)))
    assert not r.ok and "off the 1080x2400 screen" in r.error
    r = phone.execute(Action(action="type", text="hello"))
    assert not r.ok and "no text field is focused" in r.error
    r = phone.execute(Action(action="open", text="Photoshop"))
    assert not r.ok and "installed apps: " in r.error
    r = phone.execute(Action(action="key", text="warp_drive"))
    assert not r.ok and "known keys" in r.error
    assert phone.snapshot() == before
    assert phone.execute(Action(action="terminate", status="success")).ok
    assert phone.snapshot() == before


def test_typing_keys_and_scrolling(phone):
    phone.reset()
    phone.execute(Action(action="open", text="contacts"))
    field = next(e for e in phone.elements() if e.editable)
    phone.execute(Action(action="click", coordinate=field.center))
    assert any(e.package == KEYBOARD_PKG for e in phone.elements())
    phone.execute(Action(action="type", text="ricx"))
    phone.execute(Action(action="key", text="backspace"))
    key_k = next(e for e in phone.elements() if e.text == "k")
    phone.execute(Action(action="click", coordinate=key_k.center))
    field = next(e for e in phone.elements() if e.editable)
    assert field.text == "rick" and field.focused
    assert [e.text for e in phone.elements() if e.resource_id.endswith("/contact")] == ["Rick Sanchez"]
    phone.execute(Action(action="system_button", button="Back"))  # hides the keyboard first
    assert not any(e.package == KEYBOARD_PKG for e in phone.elements())
    phone.execute(Action(action="click", coordinate=next(e for e in phone.elements()
                                                         if e.content_desc == "Clear text").center))
    phone.execute(Action(action="system_button", button="Back"))
    rows = lambda: [e.text for e in phone.elements() if e.resource_id.endswith("/contact")]  # noqa: E731
    first = rows()
    phone.execute(Action(action="swipe", coordinate=(540, 1800), coordinate2=(540, 700)))
    assert rows() != first and rows()[0] not in first[:2]
    assert not phone.invariants()
    for _ in range(20):
        phone.execute(Action(action="swipe", coordinate=(540, 1800), coordinate2=(540, 500)))
    assert not phone.invariants()
    phone.execute(Action(action="swipe", coordinate=(540, 700), coordinate2=(540, 1900)))
    assert not phone.invariants()


def test_open_is_case_insensitive_from_anywhere(phone):
    phone.reset()
    assert phone.execute(Action(action="open", text="MAPS")).ok
    assert phone.observe().foreground_app == "com.m2.maps"
    assert phone.execute(Action(action="open", text="shop")).ok
    assert phone.observe().foreground_app == "com.m2.shop"
    assert phone.execute(Action(action="system_button", button="Home")).ok
    assert phone.observe().foreground_app == "com.m2.launcher"


def test_long_press_menu_and_dialog(phone):
    phone.reset()
    phone.execute(Action(action="open", text="Notes"))
    note = next(e for e in phone.elements() if e.long_clickable)
    phone.execute(Action(action="long_press", coordinate=note.center, time=1.0))
    labels = [e.text for e in phone.elements() if e.clickable]
    assert "Pin" in labels and "Delete" in labels
    phone.execute(Action(action="click", coordinate=next(e for e in phone.elements() if e.text == "Delete").center))
    assert any(e.text == "Delete note?" for e in phone.elements())
    phone.execute(Action(action="system_button", button="Back"))
    assert not any(e.text == "Delete note?" for e in phone.elements())
    assert phone.ground_truth.effects == ()
