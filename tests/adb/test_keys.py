"""Typed text and key names as input commands (pure functions; the device-level property
test is in test_escaping.py)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from environments.adb import keys as K

printable = st.text(st.sampled_from(sorted(K.TYPABLE)), min_size=1, max_size=40)


@settings(max_examples=500, deadline=None)
@given(printable)
def test_input_text_payloads_decode_to_the_text(text):
    payloads = K.input_text_payloads(text)
    assert "".join(K.decode_input_text(p) for p in payloads) == text
    assert all(" " not in p for p in payloads)  # one shell word each, even unquoted


@pytest.mark.parametrize("text, payloads", [
    ("hello world", ["hello%sworld"]),
    ("100%", ["100%"]),
    ("100%sure", ["100%", "sure"]),
    ("% s", ["%%ss"]),
    ("a%%sb", ["a%%", "sb"]),
])
def test_percent_s_is_split(text, payloads):
    assert K.input_text_payloads(text) == payloads


def test_non_ascii_is_not_for_input_text():
    with pytest.raises(ValueError):
        K.input_text_payloads("héllo")
    assert K.adb_keyboard_command("日本").startswith("am broadcast -a ADB_INPUT_B64 --es msg ")


@pytest.mark.parametrize("name, code", [("enter", 66), ("KEYCODE_BACK", 4), ("Volume Up", 24), ("del", 67),
                                        ("backspace", 67), ("a", 29), ("7", 14), (",", 55), ("42", 42),
                                        ("no such key", None)])
def test_keycodes(name, code):
    assert K.keycode(name) == code
