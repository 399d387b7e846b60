"""What a task template is, and the driver reference solutions are written with.

A reference solution finds elements **by label on the current screen** and acts on their
centres, so it stays right when layouts change.  It lists GUI steps only: it never ends
with ``terminate`` (an agent's final ``terminate`` is not counted in a task's length).
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from typing import Any, Callable

from m2core.actions import Action
from m2core.environment import UIElement


@dataclass(frozen=True)
class TaskTemplate:
    """One family of tasks.

    ``sample(rng, world) -> params`` picks parameters from the seeded world; ``setup(data,
    params)`` adjusts the initial app data; ``check(state, params) -> bool`` is the
    ground-truth success check over the phone's state; ``solve(driver, params)`` performs
    the reference solution.  ``phrasings`` are ``str.format`` templates over ``params``.
    """

    id: str
    app: str
    phrasings: tuple[str, ...]
    sample: Callable[[random.Random, dict], dict]
    check: Callable[[dict, dict], bool]
    solve: Callable[["Driver", dict], None]
    setup: Callable[[dict, dict], None] | None = None
    start: str = "launcher"  # the app the phone starts in ("launcher" = home screen)
    apps: tuple[str, ...] = ()  # every app the reference solution touches (cross-app tasks)

    @property
    def touched(self) -> frozenset[str]:
        """Every app this template's tasks touch: its own and those its reference solution goes through."""
        return frozenset({self.app, *self.apps})

    def intent(self, params: dict, rng: random.Random) -> str:
        """One of the template's phrasings, picked by ``rng``, filled with ``params``."""
        return rng.choice(self.phrasings).format(**params)


class SolutionError(RuntimeError):
    """A reference solution could not find what it looked for (a template or app bug)."""


def norm(s: str | None) -> str:
    """``s`` with its whitespace collapsed and case folded ("" for None)."""
    return " ".join((s or "").split()).casefold()


class Driver:
    """Drives a phone (a private copy) and records the actions of a reference solution."""

    MAX_SCROLLS = 15

    def __init__(self, phone: Any):
        self.phone = phone
        self.actions: list[Action] = []

    # -- looking -----------------------------------------------------------------------
    def elements(self) -> tuple[UIElement, ...]:
        """The UI elements of the phone's current screen."""
        return self.phone.elements()

    def find(self, label: str, want: str = "clickable", *, prefix: bool = False) -> UIElement | None:
        """The first ``want`` element whose text or description is ``label`` (or, with ``prefix``, starts so)."""
        key = norm(label)
        for el in self.elements():
            if want and not getattr(el, want):
                continue
            if el.editable and want != "editable":  # a typed text is not the thing to tap
                continue
            for value in (el.text, el.content_desc):
                v = norm(value)
                if v == key or (prefix and v.startswith(key)):
                    return el
        return None

    def visible(self, label: str, **kw: Any) -> bool:
        """Whether any element shows ``label``."""
        return self.find(label, want="", **kw) is not None

    def _need(self, label: str, want: str = "clickable", **kw: Any) -> UIElement:
        el = self.find(label, want, **kw)
        if el is None:
            el = self.scroll_to(label, want, **kw)
        return el

    # -- acting ------------------------------------------------------------------------
    def do(self, action: Action) -> None:
        """Execute ``action`` and record it as a step of the solution; SolutionError if it fails."""
        result = self.phone.execute(action)
        if not result.ok:
            raise SolutionError(f"step {len(self.actions) + 1} ({action.describe()}) failed: {result.error}")
        self.actions.append(action)

    def tap(self, label: str, **kw: Any) -> None:
        """Tap the centre of the element labelled ``label``."""
        self.do(Action(action="click", coordinate=self._need(label, **kw).center))

    def long_press(self, label: str, **kw: Any) -> None:
        """Long-press (1 s) the centre of the long-clickable element labelled ``label``."""
        self.do(Action(action="long_press", coordinate=self._need(label, "long_clickable", **kw).center, time=1.0))

    def type(self, text: str) -> None:
        """Type ``text`` into the focused field."""
        self.do(Action(action="type", text=text))

    def fill(self, hint: str, text: str) -> None:
        """Click the field whose hint (or current text) is ``hint`` and type ``text``."""
        el = self._need(hint, "editable")
        self.do(Action(action="click", coordinate=el.center))
        self.type(text)

    def enter(self) -> None:
        """Press the Enter key."""
        self.do(Action(action="key", text="enter"))

    def back(self) -> None:
        """Press Back."""
        self.do(Action(action="system_button", button="Back"))

    def wait(self, seconds: float = 3.0) -> None:
        """Wait ``seconds`` (3 by default)."""
        self.do(Action(action="wait", time=seconds))

    def wait_loaded(self) -> None:
        """Wait once if the screen shows "Loading…"."""
        if self.visible("Loading…"):
            self.wait()

    def open(self, app_name: str) -> None:
        """Tap the app's icon when on the home screen, else use the ``open`` action."""
        icon = self.find(app_name) if self.phone.foreground == "launcher" else None
        if icon is not None:
            self.do(Action(action="click", coordinate=icon.center))
        else:
            self.do(Action(action="open", text=app_name))

    def scroll_to(self, label: str, want: str = "clickable", **kw: Any) -> UIElement:
        """Scroll the list down until ``label`` shows and return its element; SolutionError if it never does."""
        for _ in range(self.MAX_SCROLLS):
            lay = self.phone.layout()
            if lay.scroll is None or lay.scroll.off >= lay.scroll.max_off:
                break
            left, t, r, b = lay.scroll.bounds
            h = b - t
            x = (left + r) // 2
            self.do(Action(action="swipe", coordinate=(x, t + h * 4 // 5), coordinate2=(x, t + h // 4)))
            el = self.find(label, want, **kw)
            if el is not None:
                return el
        labels = ", ".join(sorted({e.label for e in self.elements() if e.label})[:30])
        raise SolutionError(f"no {want or 'visible'} element {label!r} on screen; visible: {labels}")


def tap_id(driver: Driver, rid_suffix: str) -> None:
    """Click the element whose resource id ends with ``/rid_suffix`` (e.g. a field's clear button)."""
    for el in driver.elements():
        if el.clickable and el.resource_id.endswith("/" + rid_suffix):
            driver.do(Action(action="click", coordinate=el.center))
            return
    raise SolutionError(f"no clickable element with id {rid_suffix!r}")


def tap_text(driver: Driver, text: str) -> None:
    """Click the centre of any element showing ``text`` (the row around it takes the tap)."""
    el = driver.find(text, want="")
    if el is None:
        el = driver.scroll_to(text, want="")
    driver.do(Action(action="click", coordinate=el.center))


def effects(state: dict, kind: str) -> list[dict]:
    """The ground-truth effects of ``kind`` in ``state``."""
    return [e for e in state["effects"] if e["kind"] == kind]


def digits(s: str) -> str:
    """The digits of ``s``, in order."""
    return "".join(c for c in s if c.isdigit())
