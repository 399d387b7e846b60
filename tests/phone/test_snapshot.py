"""Snapshots are exact: same state, same following observations; plain data all the way."""

from __future__ import annotations

import json
import pickle

import pytest

from environments.phone import VirtualPhone, instantiate, reference_solution
from m2core.actions import Action
from m2core.environment import DeviceError, Environment


def test_is_an_environment(phone):
    assert isinstance(phone, Environment)
    assert phone.supports_snapshot


def test_restore_round_trips_exactly(phone):
    task = instantiate("shop.buy_with_coupon", 1)
    phone.reset(task)
    steps = reference_solution(task)
    for a in steps[:8]:
        phone.execute(a)
    snap = phone.snapshot()
    before = phone.ground_truth.state()
    obs_a = []
    for a in steps[8:]:
        phone.execute(a)
        o = phone.observe()
        obs_a.append((o.ui_hash(), o.screenshot))
    assert phone.check(task)
    phone.restore(snap)
    assert phone.ground_truth.state() == before
    assert not phone.check(task)
    other = VirtualPhone()
    other.restore(snap)
    obs_b = []
    for a in steps[8:]:
        other.execute(a)
        o = other.observe()
        obs_b.append((o.ui_hash(), o.screenshot))
    assert obs_a == obs_b
    for a in steps[8:]:
        phone.execute(a)
    assert phone.snapshot() == other.snapshot()


def test_state_is_plain_data(phone):
    task = instantiate("calendar.create_event_with_guest", 0)
    phone.reset(task)
    for a in reference_solution(task):
        phone.execute(a)
    state = phone.ground_truth.state()
    assert json.loads(json.dumps(state)) == state
    assert pickle.loads(pickle.dumps(state)) == state


def test_same_seed_same_phone():
    a, b = VirtualPhone(seed=4), VirtualPhone(seed=4)
    task = instantiate("cross.share_song", 4)
    oa, ob = a.reset(task), b.reset(task)
    assert oa.screenshot == ob.screenshot and oa.elements == ob.elements
    for act in reference_solution(task):
        a.execute(act)
        b.execute(act)
    assert a.snapshot() == b.snapshot()
    assert VirtualPhone(seed=1).ground_truth.state() != VirtualPhone(seed=2).ground_truth.state()


def test_restore_rejects_foreign_bytes(phone):
    with pytest.raises(DeviceError, match="not a virtual-phone snapshot"):
        phone.restore(b"hello")
    with pytest.raises(DeviceError, match="corrupt"):
        phone.restore(phone.snapshot()[:20])


def test_time_advances_and_loading_needs_wait(phone):
    task = instantiate("shop.add_to_cart", 0)
    phone.reset(task)
    t0 = phone.clock
    steps = reference_solution(task)
    i = next(i for i, a in enumerate(steps) if a.action == "wait")
    for a in steps[:i]:
        r = phone.execute(a)
        assert r.cost_s > 0
    assert phone.clock > t0
    assert "Loading…" in phone.observe().screen_text()
    snap = phone.snapshot()
    assert phone.execute(Action(action="wait", time=1.0)).ok
    assert "Loading…" not in phone.observe().screen_text()
    phone.restore(snap)  # or simulated time passing by other actions
    for _ in range(3):
        phone.execute(Action(action="swipe", coordinate=(100, 1000), coordinate2=(900, 1000)))
    assert "Loading…" not in phone.observe().screen_text()
