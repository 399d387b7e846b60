"""The environment protocol: what the search needs of a phone, and nothing about how.

Every environment (the virtual phone, an ADB device) implements :class:`Environment`.
Nothing here knows about ADB or about the simulator.  Agents receive
:class:`Observation` objects and nothing else; ground truth never passes through here.
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol, Sequence, runtime_checkable

from m2core.actions import Action
from m2core.errors import DeviceError


@dataclass(frozen=True)
class UIElement:
    """One node of the UI tree, in device pixels (``bounds`` = left, top, right, bottom)."""

    bounds: tuple[int, int, int, int]
    text: str = ""
    content_desc: str = ""
    resource_id: str = ""
    class_name: str = "android.view.View"
    package: str = ""
    clickable: bool = False
    long_clickable: bool = False
    editable: bool = False
    scrollable: bool = False
    checkable: bool = False
    checked: bool = False
    focused: bool = False
    enabled: bool = True
    selected: bool = False

    @property
    def center(self) -> tuple[int, int]:
        """The centre of the element's bounds, in pixels."""
        left, t, r, b = self.bounds
        return ((left + r) // 2, (t + b) // 2)

    @property
    def label(self) -> str:
        """What a person would call this element: its text, else its description, else its id."""
        return self.text or self.content_desc or self.resource_id.rsplit("/", 1)[-1]

    def contains(self, x: int, y: int) -> bool:
        """Whether the point (x, y) lies inside the bounds (right and bottom edges excluded)."""
        left, t, r, b = self.bounds
        return left <= x < r and t <= y < b

    def to_dict(self) -> dict[str, Any]:
        """The element as a JSON-ready dict (its bounds a list)."""
        d = dict(self.__dict__)
        d["bounds"] = list(self.bounds)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "UIElement":
        """The element :meth:`to_dict` wrote."""
        return cls(**{**d, "bounds": tuple(d["bounds"])})


def element_at(
    elements: Sequence[UIElement], x: int, y: int, want: str = "clickable"
) -> UIElement | None:
    """The smallest element containing (x, y) whose attribute ``want`` is true (None if none)."""
    best: UIElement | None = None
    for el in elements:
        if el.contains(x, y) and getattr(el, want):
            if best is None or _area(el) < _area(best):
                best = el
    return best


def _area(el: UIElement) -> int:
    left, t, r, b = el.bounds
    return (r - left) * (b - t)


@dataclass(frozen=True)
class Observation:
    """What an agent sees of the phone at one moment."""

    width: int
    height: int
    elements: tuple[UIElement, ...]
    foreground_app: str
    screenshot: bytes = field(repr=False)
    image_format: str = "png"  # "png" or "jpeg"

    @property
    def image_mime(self) -> str:
        """The screenshot's MIME type (``image/png``, ``image/jpeg``…)."""
        return f"image/{self.image_format}"

    def ui_hash(self) -> str:
        """sha256 of the UI tree and foreground app: the screen's identity for divergence checks."""
        return ui_hash(self.elements, self.foreground_app)

    def screen_text(self) -> str:
        """All visible text on the screen, one element per line (for text-only agents)."""
        return "\n".join(e.label for e in self.elements if e.label)


def ui_hash(elements: Sequence[UIElement], foreground_app: str) -> str:
    """A digest of the screen's elements and the foreground app: equal screens hash alike."""
    if isinstance(elements, tuple):  # an observation's: hashable, and a search sees the same screens often
        return _ui_hash_cached(elements, foreground_app)
    return _ui_hash(elements, foreground_app)


@functools.lru_cache(maxsize=2048)
def _ui_hash_cached(elements: tuple[UIElement, ...], foreground_app: str) -> str:
    return _ui_hash(elements, foreground_app)


def _ui_hash(elements: Sequence[UIElement], foreground_app: str) -> str:
    canon = json.dumps(
        [foreground_app, [e.to_dict() for e in elements]], sort_keys=True, separators=(",", ":")
    )
    return hashlib.sha256(canon.encode()).hexdigest()


@dataclass(frozen=True)
class Task:
    """One instantiated task: what the miner is asked to do, and where it starts.

    ``template`` and ``params`` identify a virtual-phone task; a real device uses ``app``
    (the package or app name to start from) and ignores the rest.
    """

    task_id: str
    intent: str
    app: str | None = None
    template: str | None = None
    params: Mapping[str, Any] = field(default_factory=dict)
    seed: int = 0
    length: int | None = None  # reference-solution length, when known

    def to_dict(self) -> dict[str, Any]:
        """The task as a JSON-ready dict."""
        return {
            "task_id": self.task_id,
            "intent": self.intent,
            "app": self.app,
            "template": self.template,
            "params": dict(self.params),
            "seed": self.seed,
            "length": self.length,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Task":
        """The task :meth:`to_dict` wrote (missing fields default to None, params to empty)."""
        return cls(**{k: d.get(k) for k in ("task_id", "intent", "app", "template", "seed", "length")}
                   | {"params": dict(d.get("params") or {})})


@dataclass(frozen=True)
class StepResult:
    """What executing one action did.  ``error`` is set when the action could not be carried
    out (an off-screen tap, a dropped connection); the phone is then unchanged."""

    ok: bool = True
    error: str | None = None
    cost_s: float = 0.0  # simulated or measured time the step took on the device


class DivergenceError(DeviceError):
    """Replaying a node's path reached a screen other than the one the log recorded."""


@runtime_checkable
class Environment(Protocol):
    """An Android-like device the search can drive."""

    name: str

    def reset(self, task: Task) -> Observation:
        """Put the device at the task's start and observe it."""

    def observe(self) -> Observation:
        """The current screen (screenshot, UI tree, foreground app)."""

    def execute(self, action: Action) -> StepResult:
        """Carry out one action.  Never raises for a bad action: returns ``ok=False``."""

    @property
    def supports_snapshot(self) -> bool:
        """Whether :meth:`snapshot` / :meth:`restore` are exact."""

    def snapshot(self) -> bytes:
        """An opaque, exact copy of the whole device state (only if ``supports_snapshot``)."""

    def restore(self, snapshot: bytes) -> None:
        """Return exactly to a state :meth:`snapshot` produced."""

    def close(self) -> None:
        """Release the environment (its device, connection or process)."""


__all__ = [
    "DivergenceError",
    "Environment",
    "DeviceError",
    "Observation",
    "StepResult",
    "Task",
    "UIElement",
    "element_at",
    "ui_hash",
]
