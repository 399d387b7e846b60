"""AndroidControl-style episodes, one per line of ``<split>.jsonl``::

    {"episode_id": 1, "m2_id": "t-…:7", "source": "mined", "success": true,
     "goal": "...", "screenshots": ["images/…", …],                              # L + 1
     "accessibility_trees": ["ui/….xml", …],                                      # L + 1
     "screenshot_widths": [1080, …], "screenshot_heights": [2400, …],            # L + 1
     "actions": [{"action_type": "click", "x": 540, "y": 1200}, …],               # L
     "step_instructions": ["Click on \"Notes\"", …]}                              # L

As close to AndroidControl as the data allows: ``episode_id`` is an integer (1, 2, … in the
export's order; ``m2_id`` is the trajectory's id in m2), the actions use AndroidControl's
types only — ``click`` / ``long_press`` (x, y in pixels), ``scroll`` (``direction``),
``input_text`` (``text``), ``open_app`` (``app_name``), ``navigate_back``, ``navigate_home``,
``wait`` — and a trajectory with an action AndroidControl has no type for (the Enter or Menu
button, a key) is left out of this format (the manifest's ``left_out`` counts them, by
action).  ``step_instructions`` are the steps in words, as AndroidControl's low-level
instructions are: what to do and to what, named by the element the action hit ("Click on
"Mail"", "Type "oat milk" in "Search"", "Scroll down", "Open the Maps app", "Go back").
A swipe becomes a scroll whose direction is the finger's with **up and down exchanged**
(AndroidControl names the direction the content moves; the evaluation of Qwen2.5-VL on
AndroidControl flips up<->down back, and :mod:`evaluation.steps` does the same).  The
accessibility trees are the recorded ``uiautomator dump`` XML (AndroidControl ships protos).
Episodes have no ``terminate``: they end with the last screenshot.
"""

from __future__ import annotations

import re
from collections import Counter
from typing import Any, Sequence

from dataset.model import Trajectory, TrajectoryStep
from dataset.options import ExportOptions
from dataset.writer import DatasetWriter, by_split
from m2core.actions import Action, swipe_direction

FINGER_TO_SCROLL = {"up": "down", "down": "up", "left": "left", "right": "right"}
SCROLL_TO_FINGER = {v: k for k, v in FINGER_TO_SCROLL.items()}
_BUTTONS = {"Back": "navigate_back", "Home": "navigate_home"}
# reading episodes (evaluation.steps): AndroidControl's buttons, and the two an older m2 export wrote
BUTTON_OF = {**{v: k for k, v in _BUTTONS.items()}, "keyboard_enter": "Enter", "navigate_menu": "Menu"}


class NoSuchType(ValueError):
    """An m2 action AndroidControl has no action type for."""


def to_androidcontrol(a: Action) -> dict[str, Any]:
    """The action as AndroidControl writes it; :class:`NoSuchType` where it has no type for it."""
    kind = a.action
    if kind in ("click", "long_press"):
        return {"action_type": kind, "x": a.coordinate[0], "y": a.coordinate[1]}
    if kind == "swipe":
        return {"action_type": "scroll", "direction": FINGER_TO_SCROLL[swipe_direction(a)]}
    if kind == "type":
        return {"action_type": "input_text", "text": a.text}
    if kind == "open":
        return {"action_type": "open_app", "app_name": a.text}
    if kind == "system_button" and a.button in _BUTTONS:
        return {"action_type": _BUTTONS[a.button]}
    if kind == "wait":
        return {"action_type": "wait"}
    what = f"system_button {a.button}" if kind == "system_button" else kind
    raise NoSuchType(what)


def _named(element: dict[str, Any] | None, description: str) -> str | None:
    """What the step acted on, as a person names it: the element's text or content description,
    else the label the step's description quotes (``click 'Mail'``)."""
    for key in ("text", "content_desc"):
        value = " ".join(str((element or {}).get(key) or "").split())
        if value:
            return value
    m = _QUOTED.search(description)
    return m.group(1) if m else None


_QUOTED = re.compile(r"'([^']+)'")


def instruction(step: TrajectoryStep) -> str:
    """The step in words, as AndroidControl's step instructions are."""
    a, name = step.action, _named(step.element, step.description)
    on = f' "{name}"' if name else ""
    if a.action == "click":
        return f"Click on{on}" if name else "Click on the screen"
    if a.action == "long_press":
        return f"Long press on{on}" if name else "Long press on the screen"
    if a.action == "swipe":
        return f"Scroll {FINGER_TO_SCROLL[swipe_direction(a)]}"
    if a.action == "type":
        field = _named(step.element, "")
        return f'Type "{a.text}"' + (f' in "{field}"' if field else "")
    if a.action == "open":
        return f"Open the {a.text} app"
    if a.action == "system_button":
        return {"Back": "Go back", "Home": "Go to the home screen"}.get(a.button, f"Press {a.button}")
    if a.action == "wait":
        return "Wait for the screen to change"
    return step.description


def episode(t: Trajectory, episode_id: int, writer: DatasetWriter) -> dict[str, Any]:
    """One trajectory as an AndroidControl episode (:class:`NoSuchType` if an action has no type there)."""
    steps = t.actions
    actions = [to_androidcontrol(s.action) for s in steps]
    screens = [s.screen for s in steps] + [t.final]
    return {"episode_id": episode_id, "m2_id": t.id, "source": t.source, "success": t.success, "goal": t.intent,
            "screenshots": [writer.screenshot(s) for s in screens],
            "accessibility_trees": [writer.ui(s) for s in screens],
            "screenshot_widths": [s.width for s in screens],
            "screenshot_heights": [s.height for s in screens],
            "actions": actions,
            "step_instructions": [instruction(s) for s in steps]}


def write(trajs: Sequence[Trajectory], writer: DatasetWriter, opts: ExportOptions) -> dict[str, int]:
    """``<split>.jsonl`` of episodes; the trajectories it cannot express are counted in ``writer.notes``."""
    records: dict[str, int] = {}
    left_out: Counter = Counter()
    written = 0

    def episodes(ts: Sequence[Trajectory]):
        nonlocal written
        for t in ts:
            try:  # the actions are converted before anything of the episode is written
                ep = episode(t, written + 1, writer)
            except NoSuchType as no:
                left_out[str(no)] += 1
                writer.left_out.add(t.id)
                continue
            written += 1
            yield ep

    for split, ts in by_split(trajs, opts).items():
        name = f"{split}.jsonl"
        records[name] = writer.jsonl(name, episodes(ts))
    if left_out:
        writer.notes["left_out"] = {"trajectories": sum(left_out.values()),
                                    "by_action": dict(sorted(left_out.items())),
                                    "why": "actions AndroidControl has no action type for"}
    return records


__all__ = ["BUTTON_OF", "FINGER_TO_SCROLL", "NoSuchType", "SCROLL_TO_FINGER", "episode", "instruction",
           "to_androidcontrol", "write"]
