"""The action space of M²-Miner (paper, table 6) plus Qwen2.5-VL's ``open``.

An :class:`Action` is frozen and validated on construction, so an invalid action
cannot exist.  Coordinates are always **device pixels**; model-space coordinates
(the smart-resized image a Qwen2.5-VL model sees) are mapped at the backend
boundary with :func:`to_device` / :func:`to_model`.

The wire format is Qwen2.5-VL's ``mobile_use`` tool call::

    <tool_call>
    {"name": "mobile_use", "arguments": {"action": "click", "coordinate": [540, 1200]}}
    </tool_call>

:func:`parse_action` accepts that text, a bare JSON object of either shape, or a
``dict``; it raises :class:`ActionError` (and nothing else) with a precise reason.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

from m2core.errors import UsageError

ACTION_TYPES: tuple[str, ...] = (
    "click",
    "long_press",
    "swipe",
    "type",
    "key",
    "wait",
    "system_button",
    "open",
    "terminate",
)
BUTTONS: tuple[str, ...] = ("Back", "Home", "Menu", "Enter")
STATUSES: tuple[str, ...] = ("success", "failure")
TOOL_NAME = "mobile_use"

# parameter -> required?  (``long_press`` may omit ``time``: Qwen2.5-VL often does)
_PARAMS: dict[str, dict[str, bool]] = {
    "click": {"coordinate": True},
    "long_press": {"coordinate": True, "time": False},
    "swipe": {"coordinate": True, "coordinate2": True},
    "type": {"text": True},
    "key": {"text": True},
    "wait": {"time": True},
    "system_button": {"button": True},
    "open": {"text": True},
    "terminate": {"status": True},
}
_ALL_PARAMS = ("coordinate", "coordinate2", "text", "time", "button", "status")
DEFAULT_LONG_PRESS_S = 1.0
MAX_TIME_S = 60.0


class ActionError(UsageError):
    """An action that cannot be parsed or is not valid; ``str(err)`` says why."""


@dataclass(frozen=True)
class Action:
    """One GUI action in device pixels.  Construct with keyword arguments."""

    action: str
    coordinate: tuple[int, int] | None = None
    coordinate2: tuple[int, int] | None = None
    text: str | None = None
    time: float | None = None
    button: str | None = None
    status: str | None = None

    def __post_init__(self) -> None:
        if self.action not in _PARAMS:
            raise ActionError(
                f"unknown action type {self.action!r}; expected one of {', '.join(ACTION_TYPES)}"
            )
        spec = _PARAMS[self.action]
        for name in _ALL_PARAMS:
            value = getattr(self, name)
            if name not in spec and value is not None:
                raise ActionError(f"{self.action}: unexpected parameter {name!r}")
            if spec.get(name) and value is None:
                raise ActionError(f"{self.action}: missing parameter {name!r}")
        for name in ("coordinate", "coordinate2"):
            value = getattr(self, name)
            if value is not None and not _is_point(value):
                object.__setattr__(self, name, _coerce_point(name, value))
        if self.text is not None:
            if not isinstance(self.text, str):
                raise ActionError(f"{self.action}: 'text' must be a string")
            if not self.text.strip():
                raise ActionError(f"{self.action}: 'text' is empty")
        if self.action == "long_press" and self.time is None:
            # one meaning everywhere: the phone, adb (`input swipe ... MS`) and the log's JSON
            object.__setattr__(self, "time", DEFAULT_LONG_PRESS_S)
        if self.time is not None:
            t = _coerce_number("time", self.time)
            if not 0 <= t <= MAX_TIME_S:
                raise ActionError(f"{self.action}: 'time' must be between 0 and {MAX_TIME_S:g} s")
            object.__setattr__(self, "time", float(t))
        if self.button is not None and self.button not in BUTTONS:
            raise ActionError(
                f"system_button: unknown button {self.button!r}; expected one of {', '.join(BUTTONS)}"
            )
        if self.status is not None and self.status not in STATUSES:
            raise ActionError(f"terminate: status must be 'success' or 'failure', not {self.status!r}")

    # -- conversions -------------------------------------------------------
    def to_args(self) -> dict[str, Any]:
        """The ``mobile_use`` arguments object."""
        args: dict[str, Any] = {"action": self.action}
        for name in _ALL_PARAMS:
            value = getattr(self, name)
            if value is not None:
                args[name] = list(value) if isinstance(value, tuple) else value
        return args

    def to_tool_call(self) -> str:
        """The action as the model writes it: a ``<tool_call>`` block (:func:`format_action`)."""
        return format_action(self)

    def describe(self) -> str:
        """A short human description (the paper's ``meta``); element names are added by callers."""
        a = self.action
        if a == "click":
            return f"click at {self.coordinate}"
        if a == "long_press":
            return f"long press at {self.coordinate}"
        if a == "swipe":
            return f"swipe {swipe_direction(self)} from {self.coordinate} to {self.coordinate2}"
        if a == "type":
            return f"type {self.text!r}"
        if a == "key":
            return f"press key {self.text}"
        if a == "wait":
            return f"wait {self.time:g} s"
        if a == "system_button":
            return f"press {self.button}"
        if a == "open":
            return f"open app {self.text}"
        return f"terminate: {self.status}"

    def check_on_screen(self, width: int, height: int) -> None:
        """Raise :class:`ActionError` when a coordinate lies outside a ``width`` x ``height`` screen."""
        for name in ("coordinate", "coordinate2"):
            p = getattr(self, name)
            if p is not None and not (0 <= p[0] < width and 0 <= p[1] < height):
                raise ActionError(
                    f"{self.action}: {name} {list(p)} is off the {width}x{height} screen"
                )

    def scaled(self, sx: float, sy: float) -> "Action":
        """The same action with coordinates multiplied by (sx, sy), rounded to pixels."""
        def sc(p: tuple[int, int] | None) -> tuple[int, int] | None:
            return None if p is None else (int(round(p[0] * sx)), int(round(p[1] * sy)))

        return Action(**{**self.__dict__, "coordinate": sc(self.coordinate), "coordinate2": sc(self.coordinate2)})


def _coerce_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ActionError(f"{name!r} must be a number, not {type(value).__name__}")
    if not math.isfinite(value):
        raise ActionError(f"{name!r} must be finite, not {value}")
    return value


def _is_point(value: Any) -> bool:
    """Already what :func:`_coerce_point` makes of it (most actions are built from actions)."""
    return (type(value) is tuple and len(value) == 2 and type(value[0]) is int and type(value[1]) is int
            and 0 <= value[0] <= 1e6 and 0 <= value[1] <= 1e6)


def _coerce_point(name: str, value: Any) -> tuple[int, int]:
    if type(value) is list and _is_point(tuple(value)):  # the log's JSON: already whole pixels
        return tuple(value)
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ActionError(f"{name!r} must be [x, y]")
    x, y = (_coerce_number(name, v) for v in value)
    if x < 0 or y < 0:
        raise ActionError(f"{name!r} {list(value)} has a negative component")
    if x > 1e6 or y > 1e6:
        raise ActionError(f"{name!r} {list(value)} is implausibly large")
    return (int(round(x)), int(round(y)))


# -- wire format ------------------------------------------------------------
_TOOL_CALL = re.compile(r"<tool_call>\s*(.*?)\s*(?:</tool_call>|$)", re.S)


_FORMATTED: dict[Action, str] = {}  # action -> its tool call (a search formats the same few again and again)
_FORMATTED_MAX = 65_536


def format_action(action: Action) -> str:
    """The ``<tool_call>`` block of ``action``'s ``mobile_use`` call as JSON (cached per action)."""
    # equal actions format alike (coordinates are ints and time a float after __post_init__),
    # except time -0.0 == 0.0, which JSON tells apart: a zero time is never cached
    cached = _FORMATTED.get(action) if not action.time == 0.0 else None
    if cached is not None:
        return cached
    body = json.dumps({"name": TOOL_NAME, "arguments": action.to_args()}, ensure_ascii=False)
    text = f"<tool_call>\n{body}\n</tool_call>"
    if not action.time == 0.0:
        if len(_FORMATTED) >= _FORMATTED_MAX:
            _FORMATTED.clear()
        _FORMATTED[action] = text
    return text


def parse_action(source: str | Mapping[str, Any], screen: tuple[int, int] | None = None) -> Action:
    """Parse model output into an :class:`Action`; raise :class:`ActionError` with the reason.

    ``screen`` = (width, height) in the same pixel space as the coordinates; when given,
    off-screen coordinates are rejected.
    """
    if isinstance(source, Mapping):
        obj: Any = dict(source)
    elif isinstance(source, str):
        obj = _json_from_text(source)
    else:
        raise ActionError(f"cannot parse an action from {type(source).__name__}")
    action = action_from_json(obj)
    if screen is not None:
        action.check_on_screen(*screen)
    return action


def _json_from_text(text: str) -> Any:
    m = _TOOL_CALL.search(text)
    candidate = m.group(1) if m else text.strip()
    if not candidate:
        raise ActionError("empty output: no tool call or JSON object found")
    if not m:
        # tolerate prose around a bare JSON object
        start, end = candidate.find("{"), candidate.rfind("}")
        if start < 0 or end <= start:
            raise ActionError("no <tool_call> block and no JSON object in the output")
        candidate = candidate[start : end + 1]
    try:
        return json.loads(candidate)
    except (json.JSONDecodeError, RecursionError) as err:
        raise ActionError(f"tool call is not valid JSON: {getattr(err, 'msg', err)}") from None


def action_from_json(obj: Any) -> Action:
    """The action a ``mobile_use`` tool call or its arguments object holds (parsed JSON);
    raise :class:`ActionError` with the reason."""
    if obj.__class__ is dict:
        stored = _stored(obj)
        if stored is not None:
            return stored
    return _checked(obj)


# the parameters of each kind's arguments as Action.to_args writes them (long_press's time
# included: __post_init__ sets it)
_STORED: dict[str, tuple[str, ...]] = {kind: tuple(p for p in _ALL_PARAMS if p in spec)
                                       for kind, spec in _PARAMS.items()}
_NO_PARAMS: dict[str, Any] = dict.fromkeys(_ALL_PARAMS)


def _stored(args: dict[str, Any]) -> Action | None:
    """``args`` in the form :meth:`Action.to_args` writes (the log's: every parameter of its
    kind, points as lists of whole pixels, time a float) as its :class:`Action`, each value
    checked here for what ``__post_init__`` asks of it, so the action is built without
    running those checks again; None for any other form (:func:`_checked` reads it).

    Folding the log decodes every node's action this way, four times faster than the full
    checks (0.5 against 2.2 µs an action)."""
    kind = args.get("action")
    params = _STORED.get(kind) if kind.__class__ is str else None
    if params is None or len(args) != len(params) + 1:
        return None
    action = object.__new__(Action)
    fields = action.__dict__  # frozen: its fields are set as __post_init__ sets them
    fields.update(_NO_PARAMS)
    fields["action"] = kind
    for name in params:
        v = args.get(name)
        if name == "coordinate" or name == "coordinate2":
            if not (v.__class__ is list and len(v) == 2 and (x := v[0]).__class__ is int
                    and (y := v[1]).__class__ is int and 0 <= x <= 1e6 and 0 <= y <= 1e6):
                return None
            v = (x, y)
        elif name == "text":
            if v.__class__ is not str or not v.strip():
                return None
        elif name == "time":
            if v.__class__ is not float or not 0 <= v <= MAX_TIME_S:
                return None
        elif not (v.__class__ is str and v in (BUTTONS if name == "button" else STATUSES)):
            return None
        fields[name] = v
    return action


def _checked(obj: Any) -> Action:
    """:func:`action_from_json` of any form, every part checked."""
    if not isinstance(obj, dict):
        raise ActionError(f"tool call must be a JSON object, not {type(obj).__name__}")
    if "arguments" in obj or "name" in obj:
        name = obj.get("name")
        if name is not None and name != TOOL_NAME:
            raise ActionError(f"unknown tool {name!r}; expected {TOOL_NAME!r}")
        args = obj.get("arguments")
        if isinstance(args, str):  # OpenAI function calling sends arguments as a JSON string
            try:
                args = json.loads(args)
            except (json.JSONDecodeError, RecursionError):
                raise ActionError("tool call 'arguments' is a string that is not valid JSON") from None
        extra = set(obj) - {"name", "arguments"}
        if extra:
            raise ActionError(f"unexpected keys in tool call: {', '.join(sorted(map(str, extra)))}")
    else:
        args = obj
    if not isinstance(args, dict):
        raise ActionError("tool call 'arguments' must be a JSON object")
    kind = args.get("action")
    if kind is None:
        raise ActionError("missing 'action' in tool call arguments")
    if not isinstance(kind, str):
        raise ActionError("'action' must be a string")
    if kind not in _PARAMS:
        raise ActionError(f"unknown action type {kind!r}; expected one of {', '.join(ACTION_TYPES)}")
    unknown = set(args) - {"action", *_ALL_PARAMS}
    if unknown:
        raise ActionError(f"{kind}: unexpected parameter {sorted(map(str, unknown))[0]!r}")
    params = {k: v for k, v in args.items() if k != "action"}
    if "text" in params and not isinstance(params["text"], str):
        raise ActionError(f"{kind}: 'text' must be a string")
    for key in ("button", "status"):
        if key in params and not isinstance(params[key], str):
            raise ActionError(f"{kind}: {key!r} must be a string")
    if kind == "long_press" and params.get("time") is None:
        params["time"] = DEFAULT_LONG_PRESS_S
    try:
        return Action(action=kind, **params)
    except TypeError as err:  # pragma: no cover - guarded by the key checks above
        raise ActionError(str(err)) from None


# -- coordinate spaces --------------------------------------------------------
IMAGE_FACTOR = 28
MIN_PIXELS = 4 * 28 * 28
MAX_PIXELS = 16384 * 28 * 28
MAX_RATIO = 200


def smart_resize(
    height: int,
    width: int,
    factor: int = IMAGE_FACTOR,
    min_pixels: int = MIN_PIXELS,
    max_pixels: int = MAX_PIXELS,
) -> tuple[int, int]:
    """Qwen2.5-VL's image resize rule: (height, width) rounded to multiples of ``factor``
    with the pixel count kept within [min_pixels, max_pixels]."""
    if height <= 0 or width <= 0:
        raise ValueError("image sides must be positive")
    if max(height, width) / min(height, width) > MAX_RATIO:
        raise ValueError(f"aspect ratio must be smaller than {MAX_RATIO}")
    h_bar = max(factor, round(height / factor) * factor)
    w_bar = max(factor, round(width / factor) * factor)
    if h_bar * w_bar > max_pixels:
        beta = math.sqrt((height * width) / max_pixels)
        h_bar = max(factor, math.floor(height / beta / factor) * factor)
        w_bar = max(factor, math.floor(width / beta / factor) * factor)
    elif h_bar * w_bar < min_pixels:
        beta = math.sqrt(min_pixels / (height * width))
        h_bar = math.ceil(height * beta / factor) * factor
        w_bar = math.ceil(width * beta / factor) * factor
    return h_bar, w_bar


def to_device(action: Action, model_size: tuple[int, int], device_size: tuple[int, int]) -> Action:
    """Map an action from model image space (width, height) to device pixels (width, height)."""
    (mw, mh), (dw, dh) = model_size, device_size
    return action.scaled(dw / mw, dh / mh)


def to_model(action: Action, device_size: tuple[int, int], model_size: tuple[int, int]) -> Action:
    """Map an action from device pixels (width, height) to model image space (width, height)."""
    (dw, dh), (mw, mh) = device_size, model_size
    return action.scaled(mw / dw, mh / dh)


# -- geometry used by equivalence --------------------------------------------
def swipe_direction(action: Action) -> str:
    """Finger direction of a swipe by its dominant axis: 'up', 'down', 'left' or 'right'."""
    assert action.coordinate is not None and action.coordinate2 is not None
    dx = action.coordinate2[0] - action.coordinate[0]
    dy = action.coordinate2[1] - action.coordinate[1]
    if abs(dx) > abs(dy):
        return "right" if dx > 0 else "left"
    return "down" if dy > 0 else "up"


def _hit(elements: Sequence[Any], point: tuple[int, int], want: str) -> int | None:
    """Index of the smallest element containing ``point`` that has attribute ``want`` true."""
    best: tuple[int, int] | None = None
    x, y = point
    for i, el in enumerate(elements):
        left, t, r, b = el.bounds
        if left <= x < r and t <= y < b and getattr(el, want, False):
            area = (r - left) * (b - t)
            if best is None or area < best[0]:
                best = (area, i)
    return None if best is None else best[1]


def _norm_text(s: str | None) -> str:
    return " ".join((s or "").split()).casefold()


def group_equivalent(actions: Sequence[Action | None], elements: Iterable[Any] = ()) -> tuple[tuple[int, ...], ...]:
    """Indices of ``actions`` grouped by :func:`equivalent`, each group led by its first
    member, in order of first appearance; a missing action (``None``) is never merged."""
    groups: list[list[int]] = []
    els = list(elements)
    for i, a in enumerate(actions):
        if a is not None:
            for g in groups:
                head = actions[g[0]]
                if head is not None and equivalent(a, head, els):
                    g.append(i)
                    break
            else:
                groups.append([i])
        else:
            groups.append([i])
    return tuple(tuple(g) for g in groups)


def equivalent(a: Action, b: Action, elements: Iterable[Any] = (), tolerance_px: int = 24) -> bool:
    """Whether ``a`` and ``b`` do the same thing on a screen whose UI elements are ``elements``.

    Same element hit (click / long press), same swipe direction over the same scrollable
    container, same text typed (into the focused field, which both share), same button,
    key, app or status.  Without a hit element, taps within ``tolerance_px`` are equal.
    """
    if a.action != b.action:
        return False
    els = list(elements)
    kind = a.action
    if kind in ("click", "long_press"):
        assert a.coordinate and b.coordinate
        want = "clickable" if kind == "click" else "long_clickable"
        ha, hb = _hit(els, a.coordinate, want), _hit(els, b.coordinate, want)
        if kind == "long_press" and ha is None and hb is None:
            ha, hb = _hit(els, a.coordinate, "clickable"), _hit(els, b.coordinate, "clickable")
        if ha is not None or hb is not None:
            return ha == hb
        return math.dist(a.coordinate, b.coordinate) <= tolerance_px
    if kind == "swipe":
        if swipe_direction(a) != swipe_direction(b):
            return False
        assert a.coordinate and b.coordinate
        return _hit(els, a.coordinate, "scrollable") == _hit(els, b.coordinate, "scrollable")
    if kind in ("type", "key", "open"):
        return _norm_text(a.text) == _norm_text(b.text)
    if kind == "system_button":
        return a.button == b.button
    if kind == "terminate":
        return a.status == b.status
    return True  # wait: waiting is waiting, whatever the duration


__all__ = [
    "ACTION_TYPES",
    "BUTTONS",
    "STATUSES",
    "Action",
    "ActionError",
    "action_from_json",
    "equivalent",
    "group_equivalent",
    "format_action",
    "parse_action",
    "smart_resize",
    "swipe_direction",
    "to_device",
    "to_model",
]
