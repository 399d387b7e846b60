"""Android key codes, and how the ``key`` / ``system_button`` / ``type`` actions become
``input`` commands.  Shared by the ADB environment (which sends them) and the virtual ADB
device (which turns them back into phone actions), so that both read the same table.

Two routes for a key press, as Android has them: system buttons go as ``input keyevent N``
(the navigation bar's source); a ``key`` action goes as ``input keyboard keyevent N`` (a
hardware keyboard's source).  Printable ASCII text goes as ``input text`` with Android's
``%s`` for spaces; anything else needs the ADBKeyboard IME's base64 broadcast.
"""

from __future__ import annotations

import base64
import shlex
import string

# the broadcast that puts a virtual ADB device at a task's start (``--es task <base64 JSON>``)
PROVISION_ACTION = "com.m2.intent.action.PROVISION"

# https://developer.android.com/reference/android/view/KeyEvent (KEYCODE_*)
KEYCODES: dict[str, int] = {
    "home": 3, "back": 4, "call": 5, "endcall": 6, "star": 17, "pound": 18,
    "dpad_up": 19, "dpad_down": 20, "dpad_left": 21, "dpad_right": 22, "dpad_center": 23,
    "volume_up": 24, "volume_down": 25, "power": 26, "camera": 27, "clear": 28,
    "comma": 55, "period": 56, "tab": 61, "space": 62, "enter": 66, "del": 67, "grave": 68,
    "minus": 69, "equals": 70, "left_bracket": 71, "right_bracket": 72, "backslash": 73,
    "semicolon": 74, "apostrophe": 75, "slash": 76, "at": 77, "menu": 82, "search": 84,
    "media_play_pause": 85, "media_next": 87, "media_previous": 88, "page_up": 92, "page_down": 93,
    "escape": 111, "forward_del": 112, "move_home": 122, "move_end": 123, "volume_mute": 164,
    "app_switch": 187, "sleep": 223, "wakeup": 224,
}
KEYCODES.update({str(d): 7 + d for d in range(10)})
KEYCODES.update({c: 29 + i for i, c in enumerate(string.ascii_lowercase)})
ALIASES = {"backspace": "del", "delete": "del", "return": "enter", "esc": "escape", "vol_up": "volume_up",
           "vol_down": "volume_down", "mute": "volume_mute", "recent": "app_switch", "recents": "app_switch"}
CHAR_KEYS = {",": "comma", ".": "period", "-": "minus", "=": "equals", "[": "left_bracket",
             "]": "right_bracket", "\\": "backslash", ";": "semicolon", "'": "apostrophe", "/": "slash",
             "@": "at", "`": "grave", "\t": "tab"}
NAMES_BY_CODE: dict[int, str] = {}
for _name, _code in KEYCODES.items():
    NAMES_BY_CODE.setdefault(_code, _name)
for _ch, _name in CHAR_KEYS.items():
    NAMES_BY_CODE[KEYCODES[_name]] = _ch  # the virtual phone types these characters
SYSTEM_BUTTONS = {"Back": 4, "Home": 3, "Menu": 82, "Enter": 66}
BUTTONS_BY_CODE = {v: k for k, v in SYSTEM_BUTTONS.items()}

ADB_KEYBOARD_IME = "com.android.adbkeyboard/.AdbIME"
ADB_KEYBOARD_PACKAGE = "com.android.adbkeyboard"
INPUT_B64 = "ADB_INPUT_B64"


def keycode(name: str) -> int | None:
    """The key code for a key name ('enter', 'KEYCODE_BACK', 'volume up', 'a', '7', '42'), or None.
    A number of two or more digits is taken as the code itself."""
    text = name.strip()
    if len(name) == 1:  # one character is that character's key ('7' is KEYCODE_7, not code 7)
        return KEYCODES.get(CHAR_KEYS.get(name, name.lower()))
    if text.isdigit():
        return int(text)
    key = text.lower().replace("keycode_", "").replace(" ", "_")
    return KEYCODES.get(ALIASES.get(key, key))


def key_name(text: str) -> str:
    """The virtual phone's spelling of a key name (what its ``key`` action reads)."""
    return text.strip().lower().replace("keycode_", "").replace(" ", "_")


# -- typing ------------------------------------------------------------------------
TYPABLE = frozenset(chr(c) for c in range(0x20, 0x7F))  # what `input text` can type


def input_text_payloads(text: str) -> list[str]:
    """The arguments of the ``input text`` commands that type ``text`` (printable ASCII).

    Android's ``input text`` turns every ``%s`` into a space and nothing else, so spaces
    become ``%s``; a literal ``%`` directly followed by ``s`` cannot be said in one
    argument, so the text is split there into two commands.
    """
    if not text or not set(text) <= TYPABLE:
        raise ValueError("input text types only printable ASCII")
    segments, start = [], 0
    for i in range(len(text) - 1):
        if text[i] == "%" and text[i + 1] == "s":
            segments.append(text[start:i + 1])
            start = i + 1
    segments.append(text[start:])
    return [s.replace(" ", "%s") for s in segments]


def decode_input_text(payload: str) -> str:
    """What Android's ``input text`` types for one argument (the inverse of the above)."""
    out, i = [], 0
    while i < len(payload):
        if payload[i] == "%" and i + 1 < len(payload) and payload[i + 1] == "s":
            out.append(" ")
            i += 2
        else:
            out.append(payload[i])
            i += 1
    return "".join(out)


def input_text_commands(text: str) -> list[str]:
    """Shell command lines that type printable-ASCII ``text``; nothing in it reaches the shell
    unquoted."""
    return [f"input text {shlex.quote(p)}" for p in input_text_payloads(text)]


def adb_keyboard_command(text: str) -> str:
    """The ADBKeyboard broadcast that types ``text`` (any Unicode): base64 is shell-safe."""
    b64 = base64.b64encode(text.encode("utf-8")).decode("ascii")
    return f"am broadcast -a {INPUT_B64} --es msg {shlex.quote(b64)}"


__all__ = ["ADB_KEYBOARD_IME", "KEYCODES", "PROVISION_ACTION", "SYSTEM_BUTTONS", "TYPABLE", "adb_keyboard_command",
           "decode_input_text", "input_text_commands", "input_text_payloads", "key_name", "keycode"]
