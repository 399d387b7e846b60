"""The phone's whole state as plain data (dicts, lists, str, numbers, None).

``pickle`` of it is an exact snapshot; equality of two states is equality of phones.

    {"v": 1, "clock": seconds, "fg": app id ("launcher" = home screen),
     "stacks": {app id: [frame, ...]},  "toast": None | {"text", "until"},
     "data": {app id: {...app data...}}, "effects": [{"kind", ..., "text", "t"}]}

A frame is one screen of an app's back stack:

    {"screen": name, "args": {...}, "off": first visible body item, "focus": field id | None,
     "fields": {field id: text}, "overlay": None | {"name", "args"}, "until": loading ends at}
"""

from __future__ import annotations

from typing import Any, Mapping

VERSION = 1
LAUNCHER = "launcher"
TOAST_S = 2.5
MAX_STACK = 16


def new_frame(screen: str, args: Mapping[str, Any] | None = None, until: float = 0.0,
              fields: Mapping[str, str] | None = None) -> dict:
    """A new back-stack frame for ``screen`` (unscrolled, nothing focused, no overlay)."""
    return {"screen": screen, "args": dict(args or {}), "off": 0, "focus": None,
            "fields": dict(fields or {}), "overlay": None, "until": until}


def new_state(data: dict) -> dict:
    """A fresh phone state over the apps' ``data``: clock 0, the launcher's home in front."""
    return {"v": VERSION, "clock": 0.0, "fg": LAUNCHER, "stacks": {LAUNCHER: [new_frame("home")]},
            "toast": None, "data": data, "effects": []}


def top(state: dict) -> dict | None:
    """The frame on top of the foreground app's back stack (None if it has none)."""
    stack = state["stacks"].get(state["fg"])
    return stack[-1] if stack else None


def push_frame(state: dict, app_id: str, screen: str, args: Mapping[str, Any], loading_s: float,
               fields: Mapping[str, str] | None = None) -> None:
    """Push ``screen`` on ``app_id``'s stack (the same screen and args replace it), capped at MAX_STACK."""
    stack = state["stacks"].setdefault(app_id, [])
    if stack:
        stack[-1]["focus"] = None
        stack[-1]["overlay"] = None
    until = state["clock"] + loading_s if loading_s else 0.0
    frame = new_frame(screen, args, until, fields)
    if stack and stack[-1]["screen"] == screen and stack[-1]["args"] == frame["args"]:
        stack[-1] = frame
    else:
        stack.append(frame)
    if len(stack) > MAX_STACK:
        del stack[1]


def pop_frame(state: dict, app_id: str) -> bool:
    """Pop the frame on top of ``app_id``'s stack unless it is the last; whether one was popped."""
    stack = state["stacks"].get(app_id, [])
    if len(stack) > 1:
        stack.pop()
        return True
    return False


def pop_to(state: dict, app_id: str, screen: str) -> None:
    """Pop ``app_id``'s stack until ``screen`` is on top (or one frame is left)."""
    stack = state["stacks"].get(app_id, [])
    while len(stack) > 1 and stack[-1]["screen"] != screen:
        stack.pop()


def go_home(state: dict) -> None:
    """The launcher's home screen comes to the front (what Home does)."""
    state["fg"] = LAUNCHER
    pop_to(state, LAUNCHER, "home")
    top(state)["overlay"] = None


def stop_app(state: dict, app_id: str) -> None:
    """Force-stop ``app_id``: its back stack is gone, and when it was in front the launcher
    comes forward (as Android shows the home screen when the foreground task dies).  The
    launcher itself cannot be stopped: it is the screen everything else falls back to."""
    if app_id == LAUNCHER:
        return
    state["stacks"].pop(app_id, None)
    if state["fg"] == app_id:
        go_home(state)
