"""AndroidControl-style episodes, one per line of ``<split>.jsonl``::

    {"episode_id": "t-…:7", "goal": "...", "screenshots": ["images/…", …],        # L + 1
     "accessibility_trees": ["ui/….xml", …],                                      # L + 1
     "screenshot_widths": [1080, …], "screenshot_heights": [2400, …],            # L + 1
     "actions": [{"action_type": "click", "x": 540, "y": 1200}, …],               # L
     "step_instructions": ["click 'Notes'", …]}                                   # L

Actions use AndroidControl's types: ``click`` / ``long_press`` (x, y in pixels), ``scroll``
(``direction``), ``input_text`` (``text``), ``open_app`` (``app_name``), ``navigate_back``,
``navigate_home``, ``wait``; m2 actions AndroidControl has no type for become
``keyboard_enter``, ``navigate_menu`` and ``key`` (``text``).  A swipe becomes a scroll whose
direction is the finger's with **up and down exchanged** (AndroidControl names the
direction the content moves; the evaluation of Qwen2.5-VL on AndroidControl flips
up<->down back, and :mod:`evaluation.steps` does the same).  The accessibility trees are the
recorded ``uiautomator dump`` XML (AndroidControl ships protos).  Episodes have no
``terminate``: they end with the last screenshot.
"""

from __future__ import annotations

from typing import Any, Sequence

from m2core.actions import Action, swipe_direction
from dataset.model import Trajectory
from dataset.options import ExportOptions
from dataset.writer import DatasetWriter, by_split

FINGER_TO_SCROLL = {"up": "down", "down": "up", "left": "left", "right": "right"}
SCROLL_TO_FINGER = {v: k for k, v in FINGER_TO_SCROLL.items()}
_BUTTONS = {"Back": "navigate_back", "Home": "navigate_home", "Enter": "keyboard_enter", "Menu": "navigate_menu"}
BUTTON_OF = {v: k for k, v in _BUTTONS.items()}


def to_androidcontrol(a: Action) -> dict[str, Any]:
    kind = a.action
    if kind in ("click", "long_press"):
        return {"action_type": kind, "x": a.coordinate[0], "y": a.coordinate[1]}
    if kind == "swipe":
        return {"action_type": "scroll", "direction": FINGER_TO_SCROLL[swipe_direction(a)]}
    if kind == "type":
        return {"action_type": "input_text", "text": a.text}
    if kind == "open":
        return {"action_type": "open_app", "app_name": a.text}
    if kind == "system_button":
        return {"action_type": _BUTTONS[a.button]}
    if kind == "key":
        return {"action_type": "key", "text": a.text}
    if kind == "wait":
        return {"action_type": "wait"}
    return {"action_type": "status", "goal_status": "successful" if a.status == "success" else "infeasible"}


def episode(t: Trajectory, writer: DatasetWriter) -> dict[str, Any]:
    steps = t.actions
    screens = [s.screen for s in steps] + [t.final]
    return {"episode_id": t.id, "goal": t.intent,
            "screenshots": [writer.screenshot(s) for s in screens],
            "accessibility_trees": [writer.ui(s) for s in screens],
            "screenshot_widths": [s.width for s in screens],
            "screenshot_heights": [s.height for s in screens],
            "actions": [to_androidcontrol(s.action) for s in steps],
            "step_instructions": [s.description for s in steps]}


def write(trajs: Sequence[Trajectory], writer: DatasetWriter, opts: ExportOptions) -> dict[str, int]:
    records: dict[str, int] = {}
    for split, ts in by_split(trajs, opts).items():
        name = f"{split}.jsonl"
        records[name] = writer.jsonl(name, (episode(t, writer) for t in ts))
    return records


__all__ = ["BUTTON_OF", "FINGER_TO_SCROLL", "SCROLL_TO_FINGER", "episode", "to_androidcontrol", "write"]
