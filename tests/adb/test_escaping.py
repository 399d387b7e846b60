"""No text a model writes runs as a shell command.

Through adbutils -> the adb server -> the virtual device, whose sh parses command lines as
Android's does and records every simple command it runs: for arbitrary printable ASCII the
device receives exactly the intended ``input text`` commands and nothing else, and the
focused field ends up holding exactly the text.  Other text goes through ADBKeyboard."""

from __future__ import annotations

import shlex

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from environments.adb import AdbEnvironment
from environments.adb import keys as K
from environments.phone import VirtualPhone, instantiate, reference_solution
from environments.phone import state as S
from environments.phone.adbd import VirtualAdbDevice, virtual_packages
from m2core.actions import Action
from m2core.environment import DeviceError

TASK = instantiate("notes.create_note", seed=1)
NASTY = ["a; reboot", "$(touch /pwned)", "`id`", "x && y || z", "it's", '"q"', "back\\slash", "a|b > out",
         "$HOME ~ *", "100%sure", "%s", "  lead", "#c", "a\\", "'", "(x){y}", "a\nb"[:1] + "&"]


def _examples(*texts):
    def deco(f):
        for t in reversed(texts):
            f = example(t)(f)
        return f
    return deco


def _focused_device(adb_server, **kw):
    dev = VirtualAdbDevice(task=TASK, idle_timeout=120, **kw).start()
    adb_server.connect(dev)
    env = AdbEnvironment(dev.serial, port=adb_server.port, packages=virtual_packages(), retries=1, timeout_s=10)
    env.reset(TASK)
    for action in reference_solution(TASK, VirtualPhone())[:3]:  # open the note editor, focus Title
        assert env.execute(action).ok
    env.observe()
    return dev, env


def _field(dev) -> str:
    with dev.phone_access() as phone:
        frame = S.top(phone._state)
        return frame["fields"].get(frame["focus"], "")


def _clear(dev) -> None:
    with dev.phone_access() as phone:
        frame = S.top(phone._state)
        assert frame["focus"] is not None, "the title field lost focus"
        frame["fields"][frame["focus"]] = ""
        phone._layout = None


@pytest.fixture(scope="module")
def focused(adb_server):
    dev, env = _focused_device(adb_server)
    yield dev, env
    dev.stop()


@pytest.fixture(scope="module")
def focused_with_keyboard(adb_server):
    dev, env = _focused_device(adb_server, adb_keyboard=True)
    yield dev, env
    dev.stop()


DUMP = [("rm", "-f", "/data/local/tmp/uidump.xml"), ("uiautomator", "dump", "/data/local/tmp/uidump.xml"),
        ("echo", "success")]


@pytest.mark.slow  # fast siblings stay in the fast tier
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.text(st.sampled_from(sorted(K.TYPABLE)), min_size=1, max_size=30).filter(str.strip))
@_examples(*NASTY)
def test_ascii_text_arrives_exactly(focused, text):
    dev, env = focused
    _clear(dev)
    n_cmd, n_exec = len(dev.commands), len(dev.executed)
    result = env.execute(Action(action="type", text=text))
    assert result.ok, result.error
    typed = [c for c in dev.commands[n_cmd:] if c.startswith("input")]
    assert typed == [f"input text {shlex.quote(p)}" for p in K.input_text_payloads(text)]
    executed = [e for e in dev.executed[n_exec:] if e not in DUMP]
    assert executed == [("input", "text", p) for p in K.input_text_payloads(text)]  # nothing else ran
    assert [c for c in dev.commands[n_cmd:] if not c.startswith("input")] in (
        [], ["rm -f /data/local/tmp/uidump.xml; uiautomator dump /data/local/tmp/uidump.xml && echo success"])
    assert "/pwned" not in dev.files
    assert _field(dev) == text


unicode_text = st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]), min_size=1, max_size=20).filter(
    lambda t: t.strip() and not set(t) <= K.TYPABLE)


@pytest.mark.slow  # 25 round trips through the real adb server (~5 s), as its ASCII sibling above
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(unicode_text)
@_examples("日本語 ✓", "naïve; rm -rf /", "emoji 🎉")
def test_non_ascii_goes_through_adb_keyboard(focused_with_keyboard, text):
    dev, env = focused_with_keyboard
    _clear(dev)
    n_cmd = len(dev.commands)
    assert env.execute(Action(action="type", text=text)).ok
    sent = dev.commands[n_cmd:]
    assert K.adb_keyboard_command(text) in sent
    assert not any(c.startswith("input text") for c in sent)
    assert dev.ime == K.ADB_KEYBOARD_IME
    assert _field(dev) == text


def test_non_ascii_without_adb_keyboard_is_a_clear_error(focused):
    dev, env = focused
    n_cmd = len(dev.commands)
    with pytest.raises(DeviceError, match=r"printable ASCII only; install ADBKeyboard"):
        env.execute(Action(action="type", text="café"))
    assert not any(c.startswith(("input text", "am broadcast")) for c in dev.commands[n_cmd:])


def test_a_naive_escaper_would_be_caught(focused):
    """The device really runs the second command of an unquoted ';' (so the tests above can fail)."""
    dev, env = focused
    n_exec = len(dev.executed)
    env.shell("input text a;echo injected")
    assert dev.executed[n_exec:] == [("input", "text", "a"), ("echo", "injected")]
