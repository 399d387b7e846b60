"""The Environment protocol's contract (m2core.environment), passed by every environment the
search drives: the virtual phone in process, the ADB environment through the real adb server
to a virtual ADB device, and the same with emulator snapshots (``adb emu avd snapshot``).

What the search relies on: a reset shows the task's start, the same every time; the same
actions from there give the same screens (a node is reached again by replaying its path);
an action the device cannot carry out is a failed step, never an exception, and changes
nothing; snapshots, where supported, restore the exact state, and are refused otherwise;
what goes wrong with the device is a DeviceError."""

from __future__ import annotations

import pytest

from environments.phone import VirtualPhone, instantiate, reference_solution
from m2core.actions import Action
from m2core.environment import DeviceError, Environment, Observation, StepResult

TASK = ("settings.wifi", 1)


@pytest.fixture(params=["virtual-phone", "adb", "adb-emulator"])
def env(request):
    """Each implementation; the ADB devices are the module's (every test begins with a reset)."""
    if request.param == "virtual-phone":
        env = VirtualPhone(image_format="png")
    elif request.param == "adb":
        _, env = request.getfixturevalue("adb_device")
    else:
        _, env = request.getfixturevalue("emulator_device")
    yield env
    env.close()


def _task():
    return instantiate(*TASK)


def _walk(env, steps) -> list[str]:
    """The screens (UI hashes) after each of ``steps``, every one of which must succeed."""
    out = []
    for action in steps:
        r = env.execute(action)
        assert isinstance(r, StepResult) and r.ok, (action, r.error)
        out.append(env.observe().ui_hash())
    return out


def test_is_an_environment(env):
    assert isinstance(env, Environment)
    assert isinstance(env.name, str) and env.name
    assert isinstance(env.supports_snapshot, bool)


def test_reset_shows_the_task_start_the_same_every_time(env):
    task = _task()
    start = env.reset(task)
    assert isinstance(start, Observation) and start.width > 0 and start.height > 0 and start.screenshot
    assert env.observe().ui_hash() == start.ui_hash()
    _walk(env, reference_solution(task, VirtualPhone())[:2])
    assert env.observe().ui_hash() != start.ui_hash()
    assert env.reset(task).ui_hash() == start.ui_hash()


def test_the_same_actions_give_the_same_screens(env):
    task = _task()
    steps = reference_solution(task, VirtualPhone())[:3]
    env.reset(task)
    first = _walk(env, steps)
    env.reset(task)
    assert _walk(env, steps) == first
    assert len(set(first)) > 1


def test_an_action_the_device_cannot_do_is_a_failed_step_that_changes_nothing(env):
    start = env.reset(_task()).ui_hash()
    for action in (Action(action="click", coordinate=(50_000, 10)), "click the button"):
        r = env.execute(action)
        assert isinstance(r, StepResult) and not r.ok and r.error
        assert env.observe().ui_hash() == start


def test_snapshots_restore_the_exact_state_or_are_refused(env):
    task = _task()
    start = env.reset(task).ui_hash()
    steps = reference_solution(task, VirtualPhone())[:2]
    if not env.supports_snapshot:
        with pytest.raises(DeviceError):
            env.snapshot()
        with pytest.raises(DeviceError):
            env.restore(b"m2-000000000000")
        return
    snap = env.snapshot()
    assert isinstance(snap, bytes)
    after = _walk(env, steps)
    env.restore(snap)
    assert env.observe().ui_hash() == start
    assert _walk(env, steps) == after  # the state came back, not only the screen
    env.restore(snap)  # a snapshot restores again
    assert env.observe().ui_hash() == start
    with pytest.raises(DeviceError):
        env.restore(b"m2-000000000000")  # no such snapshot
