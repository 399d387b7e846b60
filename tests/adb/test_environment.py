"""AdbEnvironment through adbutils -> the real adb server -> the virtual ADB device, compared
with the same virtual phone driven in-process (the protocol every environment passes is
tests/contracts/test_environment.py)."""

from __future__ import annotations

import io
import socket

import pytest
from PIL import Image

from environments.adb import AdbEnvironment
from environments.phone import VirtualPhone, instantiate, reference_solution
from environments.phone.adbd import VirtualAdbDevice
from m2core.actions import Action
from m2core.environment import DeviceError

from .conftest import free_port


# two apps in the fast tier, four in the full suite (each walk costs seconds of adb round trips)
@pytest.mark.parametrize("template", ["settings.wifi", "notes.create_note",
                                      pytest.param("maps.route", marks=pytest.mark.slow),
                                      pytest.param("shop.add_to_cart", marks=pytest.mark.slow)])
def test_observe_equals_the_in_process_phone(make_device, template):
    task = instantiate(template, seed=2)
    dev, env = make_device()
    phone = VirtualPhone(image_format="png")
    a, b = env.reset(task), phone.reset(task)
    steps = reference_solution(task, VirtualPhone())
    for action in [None, *steps]:
        if action is not None:
            ra, rb = env.execute(action), phone.execute(action)
            assert ra.ok == rb.ok and ra.error == rb.error, action
            a, b = env.observe(), phone.observe()
        assert a.elements == b.elements
        assert a.ui_hash() == b.ui_hash()
        assert a.foreground_app == b.foreground_app
        assert (a.width, a.height) == (b.width, b.height) == (1080, 2400)
        assert a.screenshot == b.screenshot  # the device serves the phone's own PNG
        assert a.image_format == "png"
    assert dev.phone.check(task) and phone.check(task)


def test_screenshot_decodes_to_the_screen_size(make_device):
    dev, env = make_device()
    obs = env.observe()
    with Image.open(io.BytesIO(obs.screenshot)) as im:
        assert im.format == "PNG" and im.size == (1080, 2400)
    assert env.screen_size() == (1080, 2400) and env.rotation() == 0


def test_each_action_type_reaches_the_phone(make_device):
    dev, env = make_device()
    env.reset(instantiate("notes.create_note", seed=1))
    steps = [
        Action(action="open", text="Notes"),
        Action(action="wait", time=2.5),
        Action(action="long_press", coordinate=(540, 700), time=0.8),
        Action(action="system_button", button="Back"),
        Action(action="swipe", coordinate=(540, 1800), coordinate2=(540, 600)),
        Action(action="key", text="volume_up"),
        Action(action="click", coordinate=(540, 1000)),
        Action(action="system_button", button="Home"),
        Action(action="terminate", status="success"),
    ]
    before = len(dev.commands)
    for a in steps:
        assert env.execute(a).ok, a
    sent = [c for c in dev.commands[before:] if not c.startswith(("screencap", "rm -f", "dumpsys"))]
    assert sent == ["monkey -p com.m2.notes -c android.intent.category.LAUNCHER 1", "sleep 2.5",
                    "input swipe 540 700 540 700 800", "input keyevent 4", "input swipe 540 1800 540 600 300",
                    "input keyboard keyevent 24", "input tap 540 1000", "input keyevent 3"]
    assert [a.action for a in dev.actions[-8:]] == ["open", "wait", "long_press", "system_button", "swipe", "key",
                                                   "click", "system_button"]
    assert dev.actions[-6].time == 0.8 and dev.actions[-7].time == 2.5
    assert dev.phone.ground_truth.data("settings")["media_volume"] >= 1


def test_wait_scale_scales_the_device_sleep(make_device):
    dev, env = make_device(env_kw={"wait_scale": 0.1})
    assert env.execute(Action(action="wait", time=3.0)).ok
    assert dev.commands[-1] == "sleep 0.30000000000000004"


def test_user_errors_are_step_errors_not_exceptions(make_device):
    _, env = make_device()
    env.reset(instantiate("settings.wifi", seed=1))
    r = env.execute(Action(action="open", text="Nonexistent"))
    assert not r.ok and r.error.startswith("open: no app named 'Nonexistent'; installed apps: Contacts")
    r = env.execute(Action(action="open", text="com.example.absent"))
    assert not r.ok and "not installed" in r.error
    r = env.execute(Action(action="click", coordinate=(5000, 10)))
    assert not r.ok and "off the 1080x2400 screen" in r.error
    r = env.execute(Action(action="type", text="hello"))
    assert r == VirtualPhone().execute(Action(action="type", text="hello")).__class__(
        ok=False, error="type: no text field is focused (click a field first)", cost_s=r.cost_s)
    r = env.execute(Action(action="key", text="warp_drive"))
    assert not r.ok and r.error.startswith("key: unknown key 'warp_drive'")


def test_unknown_shell_commands_answer_like_android(make_device):
    dev, env = make_device()
    assert env.shell("frobnicate --now") == "/system/bin/sh: frobnicate: not found"
    assert env.shell("echo $((1+1))").startswith("/system/bin/sh: syntax error")
    assert dev.executed[-1] == ("frobnicate", "--now")


def test_the_sync_service_round_trips_a_file(make_device):
    dev, env = make_device()
    d = env._device
    d.sync.push(b"x" * 200_000, "/data/local/tmp/big.bin")
    assert dev.files["/data/local/tmp/big.bin"] == b"x" * 200_000
    assert d.sync.read_bytes("/data/local/tmp/big.bin") == b"x" * 200_000
    assert d.sync.stat("/data/local/tmp/big.bin").size == 200_000
    assert not d.sync.exists("/data/local/tmp/absent")


def test_a_killed_device_gives_device_error_after_bounded_retries(make_device):
    dev, env = make_device(env_kw={"retries": 2, "retry_delay_s": 0.05, "timeout_s": 5})
    env.observe()
    dev.stop()
    with pytest.raises(DeviceError, match=r"after 3 attempts; check `adb devices`"):
        env.observe()  # bounded retries, not a hang (pytest-timeout ends a hang)
    with pytest.raises(DeviceError):
        env.execute(Action(action="click", coordinate=(10, 10)))


def test_a_dropped_connection_is_reconnected(make_device):
    dev, env = make_device(env_kw={"retries": 4, "retry_delay_s": 0.1})
    first = env.observe()
    dev.drop_connections()  # the transport dies; the device still listens
    assert env.observe().ui_hash() == first.ui_hash()


def test_a_device_that_is_not_attached_is_one_clear_error(adb_server):
    with pytest.raises(DeviceError, match=r"device 127.0.0.1:\d+ is not attached|failed"):
        AdbEnvironment(f"127.0.0.1:{free_port()}", port=adb_server.port, timeout_s=5)
    with pytest.raises(DeviceError, match="emulator_snapshots needs an emulator"):
        dev = VirtualAdbDevice(idle_timeout=30).start()
        try:
            adb_server.connect(dev)
            AdbEnvironment(dev.serial, port=adb_server.port, emulator_snapshots=True)
        finally:
            dev.stop()


def test_the_device_stops_by_itself_when_idle():
    dev = VirtualAdbDevice(idle_timeout=0.3).start()
    assert dev.wait_stopped(10)
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", dev.port), timeout=1).close()


def test_the_device_listens_on_loopback_only():
    with pytest.raises(ValueError, match="loopback"):
        VirtualAdbDevice(host="0.0.0.0")
