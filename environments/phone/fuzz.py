"""Random walks over the virtual phone, checking its invariants after every step.

Any agent can take any action on any screen, so no sequence of actions may break the
phone.  :func:`fuzz` walks a phone at random — taps on clickable elements and on random
points, long presses, swipes, typing, keys, Back/Home/Menu/Enter, waits, switches between
apps, restarts from task starts — and after each step checks what the search relies on:

- ``execute`` never raises; an action it refuses (``ok=False``) says why and changes nothing;
- the phone's own :meth:`~environments.phone.VirtualPhone.invariants` hold;
- the screen renders to an image of the screen's size, and the observation agrees with the
  phone (elements, foreground package);
- the UI tree survives the log's codec (uiautomator XML and back, identical elements);
- the action survives the log's JSON (``to_args`` and back);
- a snapshot taken before the step, restored on a second phone, and the same action
  executed there, reaches byte-identical state (exact restore and determinism);
- the task's ground-truth check answers a bool (when the walk started at a task).

    from environments.phone.fuzz import fuzz
    report = fuzz(seed=3, steps=2_000)                 # every app of environments.phone.apps
    report = fuzz([MY_APP], seed=0, steps=500)         # an app declared in a test
    assert report.ok, report.failures[0]

``m2 sim fuzz`` runs it from the command line.
"""

from __future__ import annotations

import io
import pickle
import random
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from typing import Sequence

from PIL import Image

from environments.phone import instantiate
from environments.phone.app import App
from environments.phone.phone import KEY_NAMES, SNAPSHOT_MAGIC, VirtualPhone
from environments.phone.tasks import TASKS
from m2core.actions import Action, ActionError, action_from_json
from m2core.environment import StepResult, Task, ui_hash
from m2core.uitree import parse_uiautomator_xml, to_uiautomator_xml

# how often each kind of step is drawn: mostly taps on what can be tapped, since that is
# what reaches deep screens; the rest keeps every other path of the phone busy
WEIGHTS: dict[str, int] = {
    "tap": 38, "tap_anywhere": 7, "long_press": 6, "long_press_anywhere": 2, "swipe": 9, "type": 9,
    "key": 5, "button": 11, "wait": 3, "open": 6, "terminate": 1, "off_screen": 1, "restart": 2,
}
TEXT = ("hello", "Rick", "SAVE10", "7", "a b", "é", "ü", "日本", "🙂", "'", '"', "\\", ";", "$(x)", "\n",
        "  x  ", "-", "@", "0", "zzzzzzzzzzzzzzzzzzzz")
KEYS = KEY_NAMES + ("x", "7", "KEYCODE_ENTER", "Back", "F13", "warp_drive", "é", " ")
TRAIL = 40  # steps a failure's message shows


@dataclass(frozen=True)
class FuzzFailure:
    """One broken invariant (or an exception) and the steps that led to it."""

    seed: int
    step: int
    start: str  # the task the walk restarted from, or "home"
    action: Action | None
    problem: str
    trail: tuple[Action, ...] = ()  # every step since the start: replay them to reproduce
    traceback: str = ""
    task: Task | None = None  # reset_state(task) on a phone of this seed and apps is the start

    def __str__(self) -> str:
        more = f"    ... {len(self.trail) - TRAIL} earlier steps\n" if len(self.trail) > TRAIL else ""
        steps = more + "\n".join(f"    {a.to_args()}" for a in self.trail[-TRAIL:])
        return (f"seed {self.seed}, step {self.step} (from {self.start}): {self.problem}\n"
                f"  action: {self.action.to_args() if self.action else None}\n  the steps since that start:\n{steps}"
                + (f"\n{self.traceback}" if self.traceback else ""))


@dataclass
class FuzzReport:
    steps: int = 0
    seeds: list[int] = field(default_factory=list)
    apps: list[str] = field(default_factory=list)
    failures: list[FuzzFailure] = field(default_factory=list)
    actions: Counter = field(default_factory=Counter)  # step kind -> how many
    refused: int = 0  # steps the phone answered ok=False (an error, not a crash)
    screens: set[tuple[str, str]] = field(default_factory=set)  # (app, screen) reached
    overlays: set[tuple[str, str]] = field(default_factory=set)
    restarts: int = 0
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        """Whether the fuzzing found no failure."""
        return not self.failures

    def merge(self, other: "FuzzReport") -> None:
        """Add ``other``'s steps, seeds, apps, failures, actions and screens reached to this report."""
        self.steps += other.steps
        self.seeds += other.seeds
        self.apps = sorted(set(self.apps) | set(other.apps))
        self.failures += other.failures
        self.actions.update(other.actions)
        self.refused += other.refused
        self.screens |= other.screens
        self.overlays |= other.overlays
        self.restarts += other.restarts
        self.wall_s += other.wall_s

    def summary(self) -> str:
        """One line: steps, apps, seeds, failures, refused actions, screens and dialogs reached, time."""
        return (f"{self.steps} steps over {len(self.apps)} apps, seeds {self.seeds}: "
                f"{len(self.failures)} failure(s), {self.refused} refused actions, "
                f"{len(self.screens)} screens and {len(self.overlays)} dialogs/menus reached, "
                f"{self.restarts} restarts, {self.wall_s:.1f} s")


def fuzz(apps: Sequence[App] | None = None, *, seed: int = 0, steps: int = 1_000, width: int = 540,
         height: int = 1200, max_failures: int = 10) -> FuzzReport:
    """Walk a phone with ``apps`` installed (default: all of :mod:`environments.phone.apps`, with
    restarts from every task template's start) for ``steps`` steps from ``seed``."""
    t0 = time.perf_counter()
    phone = VirtualPhone(width, height, seed, apps=apps)
    twin = VirtualPhone(width, height, seed, apps=apps)
    rng = random.Random(f"fuzz:{seed}")
    report = FuzzReport(seeds=[seed], apps=sorted(a for a in phone.apps if a != "launcher"))
    walk = _Walk(phone, twin, rng, seed, report, templates=_templates(apps))
    walk.restart()
    while report.steps < steps and len(report.failures) < max_failures:
        walk.step()
    report.wall_s = time.perf_counter() - t0
    return report


def fuzz_many(apps: Sequence[App] | None = None, *, seeds: Sequence[int], steps: int, **kw) -> FuzzReport:
    """:func:`fuzz` for each seed, ``steps`` each, in one report."""
    total = FuzzReport()
    for s in seeds:
        total.merge(fuzz(apps, seed=s, steps=steps, **kw))
    return total


def _templates(apps: Sequence[App] | None) -> list[str]:
    if apps is not None:
        return []  # task templates need the default app set

    return sorted(TASKS)


class _Walk:
    def __init__(self, phone: VirtualPhone, twin: VirtualPhone, rng: random.Random, seed: int,
                 report: FuzzReport, templates: list[str]):
        self.phone, self.twin, self.rng, self.seed = phone, twin, rng, seed
        self.report, self.templates = report, templates
        self.task: Task | None = None
        self.start = "home"
        self.trail: list[Action] = []
        self.touched: Counter = Counter()  # (screen, element) -> times tapped, for novelty

    # -- starting points ---------------------------------------------------------------
    def restart(self) -> None:
        rng, phone = self.rng, self.phone
        self.trail.clear()
        self.report.restarts += 1
        if self.templates and rng.random() < 0.8:
            self.task = instantiate(rng.choice(self.templates), rng.randrange(50))
            self.start = self.task.task_id
        else:
            user_apps = [a for a in phone.apps.values() if a.id != "launcher"]
            app = rng.choice([None, *user_apps])
            self.task = None if app is None else Task(task_id=f"fuzz:{app.id}", intent="", app=app.id,
                                                      seed=rng.randrange(50))
            self.start = "home" if app is None else f"the start of {app.id}"
        try:
            phone.reset_state(self.task)
        except Exception as err:
            self._fail(None, f"reset raised {type(err).__name__}: {err}", traceback.format_exc())
            phone.reset_state(None)
            self.task, self.start = None, "home"

    # -- one step ------------------------------------------------------------------------
    def step(self) -> None:
        rng, phone, report = self.rng, self.phone, self.report
        kind = rng.choices(list(WEIGHTS), weights=list(WEIGHTS.values()))[0]
        if kind == "restart":
            self.restart()
            return
        try:
            action = self._draw(kind)
        except ActionError:
            return  # the action vocabulary refused it: it can never reach a phone
        except Exception as err:  # a side step (focusing a field) broke something
            self._fail(self.trail[-1] if self.trail else None, f"{type(err).__name__}: {err}",
                       "" if isinstance(err, _Broken) else traceback.format_exc())
            self.restart()
            return
        report.steps += 1
        report.actions[kind] += 1
        self.trail.append(action)
        before = phone.snapshot()
        clock = phone.clock
        try:
            result = phone.execute(action)
        except Exception as err:
            self._fail(action, f"execute raised {type(err).__name__}: {err}", traceback.format_exc())
            self.restart()
            return
        try:
            problems = self._check(action, result, before, clock)
        except Exception as err:
            problems = [f"checking the phone raised {type(err).__name__}: {err}"]
            self._fail(action, problems[0], traceback.format_exc())
            self.restart()
            return
        if problems:
            self._fail(action, "; ".join(problems))
            self.restart()

    def _fail(self, action: Action | None, problem: str, tb: str = "") -> None:
        self.report.failures.append(FuzzFailure(self.seed, self.report.steps, self.start, action, problem,
                                                tuple(self.trail), tb, self.task))

    def _draw(self, kind: str) -> Action | None:
        rng, phone = self.rng, self.phone
        w, h = phone.width, phone.height
        els = phone.elements()

        def inside(el) -> tuple[int, int]:
            left, t, r, b = el.bounds
            return rng.randrange(left, r), rng.randrange(t, b)

        def anywhere() -> tuple[int, int]:
            return rng.randrange(w), rng.randrange(h)

        if kind == "tap":
            target = self._novel([e for e in els if e.clickable], "tap")
            return Action(action="click", coordinate=inside(target) if target else anywhere())
        if kind == "tap_anywhere":
            return Action(action="click", coordinate=anywhere())
        if kind in ("long_press", "long_press_anywhere"):
            target = self._novel([e for e in els if e.long_clickable], "long") if kind == "long_press" else None
            point = inside(target) if target else anywhere()
            return Action(action="long_press", coordinate=point, time=rng.choice([None, 0.0, 0.5, 1.0, 3.0]))
        if kind == "swipe":
            x1, y1 = anywhere()
            if rng.random() < 0.7:  # mostly a scroll: vertical
                x2, y2 = min(w - 1, max(0, x1 + rng.randint(-40, 40))), rng.randrange(h)
            else:
                x2, y2 = anywhere()
            return Action(action="swipe", coordinate=(x1, y1), coordinate2=(x2, y2))
        if kind == "type":
            if rng.random() < 0.7:  # focus a field first, so most typing lands somewhere
                fields = [e for e in els if e.editable]
                if fields:
                    phone_step = Action(action="click", coordinate=inside(rng.choice(fields)))
                    self._side_step(phone_step)
            text = "".join(rng.choice(TEXT) for _ in range(rng.randint(1, 3)))
            return Action(action="type", text=text)
        if kind == "key":
            return Action(action="key", text=rng.choice(KEYS))
        if kind == "button":
            return Action(action="system_button", button=rng.choice(["Back", "Back", "Home", "Menu", "Enter"]))
        if kind == "wait":
            return Action(action="wait", time=rng.choice([0.0, 0.5, 1.0, 2.0, 5.0, 60.0]))
        if kind == "open":
            apps = [a for a in phone.apps.values() if a.id != "launcher"]
            app = rng.choice(apps)
            name = rng.choice([app.name, app.name.upper(), f" {app.name.lower()} ", app.package, app.id,
                               "Nonexistent", "com.example.absent"])
            return Action(action="open", text=name)
        if kind == "terminate":
            return Action(action="terminate", status=rng.choice(["success", "failure"]))
        if kind == "off_screen":
            return Action(action="click", coordinate=(w + rng.randrange(1, 500), rng.randrange(h * 2)))
        raise AssertionError(kind)

    def _novel(self, targets: list, how: str):
        """One of ``targets``, favouring elements this walk has rarely touched on this screen:
        rare paths (a menu item three steps deep) come up within thousands of steps, not millions."""
        if not targets:
            return None
        st = self.phone._state
        top = st["stacks"][st["fg"]][-1]
        overlay = top["overlay"] or {}
        where = (st["fg"], top["screen"], repr(top["args"]), overlay.get("name"), repr(overlay.get("args")), how)
        keys = [(where, e.resource_id, e.label) for e in targets]
        pick = self.rng.choices(range(len(targets)), weights=[1.0 / (1 + self.touched[k]) ** 2 for k in keys])[0]
        self.touched[keys[pick]] += 1
        return targets[pick]

    def _side_step(self, action: Action) -> None:
        """A step taken to set up the next one; checked like any other."""
        before, clock = self.phone.snapshot(), self.phone.clock
        self.report.steps += 1
        self.report.actions["tap"] += 1
        self.trail.append(action)
        result = self.phone.execute(action)  # an exception here is caught by step()
        problems = self._check(action, result, before, clock)
        if problems:
            raise _Broken("; ".join(problems))

    # -- the invariants ----------------------------------------------------------------
    def _check(self, action: Action, result: StepResult, before: bytes, clock: float) -> list[str]:
        phone, twin, report = self.phone, self.twin, self.report
        problems: list[str] = []
        if not isinstance(result, StepResult):
            return [f"execute returned {type(result).__name__}, not a StepResult"]
        if not result.ok:
            report.refused += 1
            if not (isinstance(result.error, str) and result.error.strip()):
                problems.append("a refused action without an error message")
            if _state(before) != phone._state:
                problems.append(f"a refused action ({result.error}) changed the phone")
        if phone.clock < clock:
            problems.append(f"the clock went back from {clock} to {phone.clock}")
        problems += phone.invariants()
        if problems:
            return problems
        state = phone._state
        report.screens.add((state["fg"], state["stacks"][state["fg"]][-1]["screen"]))
        overlay = state["stacks"][state["fg"]][-1]["overlay"]
        if overlay is not None:
            report.overlays.add((state["fg"], overlay["name"]))
        obs = phone.observe()
        with Image.open(io.BytesIO(obs.screenshot)) as im:
            if im.size != (phone.width, phone.height):
                problems.append(f"the screenshot is {im.size}, the screen {(phone.width, phone.height)}")
        if obs.elements != phone.elements():
            problems.append("the observation's elements differ from the phone's")
        if obs.foreground_app != phone.apps[phone.foreground].package:
            problems.append(f"foreground app {obs.foreground_app!r} is not {phone.foreground}'s package")
        if parse_uiautomator_xml(to_uiautomator_xml(obs.elements)) != obs.elements:
            problems.append("the UI tree does not survive uiautomator XML and back")
        if action_from_json(action.to_args()) != action:
            problems.append(f"the action {action.to_args()} does not survive its JSON form")
        twin.restore(before)
        again = twin.execute(action)
        # states, not snapshot bytes: pickle's memo makes equal states' bytes differ
        if (again.ok, again.error) != (result.ok, result.error) or twin._state != phone._state:
            problems.append("the same action from the restored snapshot reached a different state")
        elif ui_hash(twin.elements(), twin.foreground_package) != obs.ui_hash():
            problems.append("the restored phone shows a different screen")
        if self.task is not None and self.task.template is not None:
            if not isinstance(phone.check(self.task), bool):
                problems.append("the task's check did not answer a bool")
        return problems


def _state(snapshot: bytes) -> dict:
    return pickle.loads(snapshot[len(SNAPSHOT_MAGIC):])


class _Broken(Exception):
    """A side step broke an invariant (reported like an exception of the step)."""


__all__ = ["FuzzFailure", "FuzzReport", "WEIGHTS", "fuzz", "fuzz_many"]
