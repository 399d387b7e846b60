"""The oracle: the one interface through which anything may read what the *right* step is.

Ground truth on the virtual phone is for measuring; agents never see it.  The one
exception is the ``simulated`` agent backend (:mod:`m2agents.simulated`), whose whole
point is to be an agent of *known* quality, so that the search can be measured apart from
the agents.  It reads ground truth here and nowhere else:

    oracle = Oracle(phone)            # follows the task the phone was last reset to
    at = oracle.at(actions)           # the node reached by these actions from the start
    at.success                        # the task's ground-truth check passes here
    at.correct_step()                 # a correct next step (None when none is known)
    oracle.is_correct(actions, a)     # is ``a`` a correct next step after ``actions``?

What counts as **correct** (the definition the simulated agents' hit rate, ranking accuracy
and process reward are measured against):

* The reference solution's states are the *anchors*: ``s_0`` (the task's start) ... ``s_L``
  (after its L steps).  A node's *progress* is the largest j such that some state on its
  path (itself included) equals ``s_j``.
* **On the reference path** (the node's state is ``s_j``): a step is correct when it leads
  to an anchor ``s_i`` with i > j, or to a state where the task's check passes.  The
  reference step is one; a tap at another point of the same element is the same step.
* **Off the path** (a detour): a step is correct when it leads back onto an anchor at least
  as far along as the node's progress (undoing the detour without losing ground), or to a
  state where the check passes.  Any step is judged by this rule (:meth:`Oracle.is_correct`).
  The correct step the oracle *offers* (:meth:`Oracle.correct_step`) is the first correct
  one of Back, the reference step after the progress, and Home; when none of them
  is, the node counts as *lost* and none is offered (a bounded search, one phone step per
  candidate, so that a rollout deep in a detour costs a handful of steps, not a scan of
  the screen; an element that would have led back, such as a dialog's Cancel, is still
  judged correct when proposed as a wrong step happens to pick it).
* **At a state where the check passes**, the correct step is ``terminate`` with success.

States are compared by what the user can see and what the apps hold (screen stack,
fields, overlays, app data, effects), not by the simulated clock, so reaching a screen by
two routes gives one state.  Everything is replayed on a private phone, so the search's
environment is never disturbed; replays are cached by action prefix, so a search pays one
phone step per new node.
"""

from __future__ import annotations

import hashlib
import json
import pickle
from dataclasses import dataclass, field
from typing import Callable, Sequence

from environments.phone.phone import VirtualPhone
from environments.phone.solutions import reference_solution
from m2core.actions import Action
from m2core.environment import Task, element_at

TERMINATE_SUCCESS = Action(action="terminate", status="success")
BACK = Action(action="system_button", button="Back")
HOME = Action(action="system_button", button="Home")
ENTER = Action(action="system_button", button="Enter")


class OracleError(RuntimeError):
    """The oracle cannot answer (no task with ground truth, or a path the phone refuses)."""


_CANON = dict(sort_keys=True, separators=(",", ":"), default=repr)


def state_key(state: dict, memo: dict[bytes, str] | None = None) -> bytes:
    """What makes two phone states the same for the user: everything but the clock.

    The digest of one canonical JSON text.  ``memo`` (pickled app data -> its canonical
    JSON) saves encoding the apps' data again at every step, where it rarely changes: the
    same text is built part by part (equal pickles are equal data, so equal JSON)."""
    clock = state["clock"]
    stacks = {app: [{**fr, "until": fr["until"] > clock} for fr in frames]
              for app, frames in sorted(state["stacks"].items())}
    effects = [{k: v for k, v in e.items() if k != "t"} for e in state["effects"]]
    toast = state["toast"]["text"] if state["toast"] else None
    if memo is None:
        canon = json.dumps([state["fg"], stacks, toast, state["data"], effects], **_CANON)
    else:
        head = json.dumps([state["fg"], stacks, toast], **_CANON)
        canon = "".join((head[:-1], ",", _data_json(state["data"], memo), ",", json.dumps(effects, **_CANON), "]"))
    return hashlib.blake2b(canon.encode(), digest_size=16).digest()


def _data_json(data: dict, memo: dict[bytes, str]) -> str:
    """``json.dumps(data, **_CANON)`` for the apps' data: the whole looked up in ``memo``,
    else each app's part (one action changes one app's data, if any)."""
    if len(memo) > 2048:
        memo.clear()
    whole = pickle.dumps(data, protocol=5)
    text = memo.get(whole)
    if text is None:
        parts = []
        for app in sorted(data):
            blob = pickle.dumps(data[app], protocol=5)
            part = memo.get(blob)
            if part is None:
                part = memo[blob] = json.dumps(data[app], **_CANON)
            parts.append(f"{json.dumps(app)}:{part}")
        text = memo[whole] = "{" + ",".join(parts) + "}"
    return text


@dataclass(eq=False)
class PhoneState:
    """One state of the phone, however it was reached, with the steps tried from it.

    Its layout (hence its elements) is laid out the first time someone asks: most states
    a search reaches are the ends of wrong proposals that nothing ever looks at again."""

    key: bytes
    snapshot: bytes
    success: bool
    anchor: int | None  # j when this is the reference's state s_j
    package: str
    load: Callable[["PhoneState"], object] = field(repr=False)  # its snapshot -> its layout
    next: dict = field(default_factory=dict, repr=False)  # action -> the PhoneState it leads to (None: refused)
    moves: list | None = field(default=None, repr=False)
    _layout: object = field(default=None, repr=False)

    @property
    def layout(self):
        """The state's layout, laid out on first use."""
        if self._layout is None:
            self._layout = self.load(self)
        return self._layout

    @property
    def elements(self) -> tuple:
        """The UI elements of the state's layout."""
        return self.layout.elements


@dataclass(frozen=True, eq=False)
class Situation:
    """What the oracle knows about one node: its state and how far its path got."""

    actions: tuple[Action, ...]
    state: PhoneState
    progress: int  # the furthest anchor on the path to here

    key = property(lambda self: self.state.key)
    success = property(lambda self: self.state.success)
    anchor = property(lambda self: self.state.anchor)
    elements = property(lambda self: self.state.elements)
    package = property(lambda self: self.state.package)

    @property
    def on_path(self) -> bool:
        """Whether this state is one of the reference solution's states (an anchor)."""
        return self.state.anchor is not None


class Oracle:
    """Ground truth about the task the virtual phone ``phone`` was last reset to."""

    def __init__(self, phone, *, cache_size: int = 100_000) -> None:
        if not isinstance(phone, VirtualPhone):
            raise OracleError(f"the oracle reads the virtual phone's ground truth; {type(phone).__name__} has none")
        self.phone = phone
        self._private = VirtualPhone(phone.width, phone.height, phone.seed, render_cache=1, render=False)
        if self._private.apps is phone.apps:
            # the same screen and apps: a layout the environment keeps for a snapshot is the one
            # the private phone would build for the same state (equal pickles, equal states), and
            # the search expands nodes the environment has just laid out
            self._private._layouts = phone._layouts
        self._task_id: str | None = None
        self._cache_size = cache_size
        self._json: dict[bytes, str] = {}  # state_key's memo
        self.replayed_steps = 0  # phone steps the oracle itself took (a cost figure)

    # -- the task ------------------------------------------------------------------
    def _sync(self) -> None:
        task: Task | None = self.phone.task
        if task is None or task.template is None:
            raise OracleError("the phone has no task with a ground-truth check; reset it to a template task first")
        if task.task_id == self._task_id:
            return
        self._task = task
        self._task_id = task.task_id
        self._reference = tuple(reference_solution(task, self.phone))
        p = self._private
        p.reset_state(task)
        self._anchors: dict[bytes, int] = {state_key(p._state, self._json): 0}
        for j, a in enumerate(self._reference, 1):
            if not p.execute(a).ok:  # pragma: no cover - a template bug the task registry catches
                raise OracleError(f"{task.task_id}: the reference solution fails at step {j}")
            self._anchors[state_key(p._state, self._json)] = j
        self._texts = tuple(dict.fromkeys(a.text for a in self._reference if a.action == "type"))
        self._fixed = tuple(dict.fromkeys(a for a in self._reference if a.coordinate is None))
        self._restart()

    def _restart(self) -> None:
        p = self._private
        p.reset_state(self._task)
        self._states: dict[bytes, PhoneState] = {}
        self._correct: dict[tuple[bytes, int], list[Action]] = {}
        root = Situation((), self._state_of(p), 0)
        self._situations: dict[tuple[Action, ...], Situation] = {(): root}

    @property
    def task(self) -> Task:
        """The task the oracle answers for (synchronised with the phone)."""
        self._sync()
        return self._task

    @property
    def reference(self) -> tuple[Action, ...]:
        """The reference solution's actions (synchronised with the phone)."""
        self._sync()
        return self._reference

    @property
    def length(self) -> int:
        """The number of steps of the reference solution."""
        return len(self.reference)

    # -- states and situations ----------------------------------------------------------
    def _state_of(self, p: VirtualPhone) -> PhoneState:
        key = state_key(p._state, self._json)
        st = self._states.get(key)
        if st is None:
            st = self._states[key] = PhoneState(key=key, snapshot=p.snapshot(), success=p.check(self._task),
                                                anchor=self._anchors.get(key), package=p.foreground_package,
                                                load=self._layout_of, _layout=p._layout)
        return st

    def _layout_of(self, st: PhoneState):
        p = self._private
        p.restore(st.snapshot)
        return p.layout()

    def _step(self, st: PhoneState, action: Action) -> PhoneState | None:
        if action in st.next:
            return st.next[action]
        p = self._private
        p.restore(st.snapshot)  # brings the snapshot's layout when the environment kept it
        # the layout is a function of the state: build it once per state (a tap's hit test reads it)
        if st._layout is None:
            st._layout = p.layout()
        else:
            p._layout = st._layout
        self.replayed_steps += 1
        after = self._state_of(p) if p.execute(action).ok else None
        st.next[action] = after
        return after

    def at(self, actions: Sequence[Action]) -> Situation:
        """The node reached by ``actions`` from the task's start (replayed, cached)."""
        self._sync()
        actions = tuple(actions)
        sit = self._situations.get(actions)
        if sit is not None:
            return sit
        parent = self.at(actions[:-1])
        st = self._step(parent.state, actions[-1])
        if st is None:
            raise OracleError(f"the phone refuses step {len(actions)} ({actions[-1].describe()})")
        if len(self._situations) >= self._cache_size:  # bound memory on very long searches
            self._restart()
            return self.at(actions)
        sit = self._situations[actions] = Situation(actions, st, max(parent.progress, st.anchor or 0))
        return sit

    def _leads_right(self, sit: Situation, action: Action) -> bool:
        if action.action == "terminate":
            return sit.success and action.status == "success"
        if sit.success:
            return False  # the task is done: the one right step is to say so
        after = self._step(sit.state, action)
        if after is None:  # the phone refuses it
            return False
        if after.success:
            return True
        if after.anchor is None:
            return False
        return after.anchor > sit.anchor if sit.on_path else after.anchor >= sit.progress

    # -- the questions the simulated agents ask -----------------------------------------
    def _situation(self, where: "Sequence[Action] | Situation") -> Situation:
        return where if isinstance(where, Situation) else self.at(where)

    def is_correct(self, where: "Sequence[Action] | Situation", action: Action) -> bool:
        """Is ``action`` a correct next step at the node reached by the actions ``where``
        (or at the situation ``where``, as :meth:`at` answered: one look-up for many questions)?"""
        return self._leads_right(self._situation(where), action)

    def moves(self, sit: Situation) -> list[Action]:
        """Every element-level action on the node's screen (the space wrong steps come from)."""
        if sit.state.moves is None:
            sit.state.moves = self._moves(sit)
        return list(sit.state.moves)

    def _moves(self, sit: Situation) -> list[Action]:
        out: list[Action] = []
        focused = False
        scroll = None
        for el in sit.elements:
            if el.clickable:
                out.append(Action(action="click", coordinate=el.center))
            if el.long_clickable:
                out.append(Action(action="long_press", coordinate=el.center, time=1.0))
            if el.scrollable and scroll is None:
                scroll = el
            focused = focused or el.focused
        if scroll is not None:
            left, t, r, b = scroll.bounds
            x, h = (left + r) // 2, b - t
            out.append(Action(action="swipe", coordinate=(x, t + h * 4 // 5), coordinate2=(x, t + h // 4)))
            out.append(Action(action="swipe", coordinate=(x, t + h // 4), coordinate2=(x, t + h * 4 // 5)))
        out.append(BACK)
        if focused:
            out.append(ENTER)
            out.extend(Action(action="type", text=t) for t in self._texts)
        out.extend(a for a in self._fixed if a.action not in ("type",) and a not in out)
        out.append(HOME)
        return list(dict.fromkeys(out))

    def correct_steps(self, where: "Sequence[Action] | Situation") -> list[Action]:
        """The correct next steps known at the node (empty when it is lost)."""
        sit = self._situation(where)
        cache = (sit.key, sit.progress)
        found = self._correct.get(cache)
        if found is None:
            if sit.success:
                found = [TERMINATE_SUCCESS]
            elif sit.on_path and sit.anchor < len(self._reference):
                found = [self._reference[sit.anchor]]
            else:
                tried = [BACK, *self._reference[sit.progress:sit.progress + 1], HOME]
                step = next((a for a in dict.fromkeys(tried) if self._leads_right(sit, a)), None)
                found = [step] if step is not None else []  # empty: the node is lost
            self._correct[cache] = found
        return found

    def correct_step(self, where: "Sequence[Action] | Situation") -> Action | None:
        """The first correct next action from ``where`` (None when nothing leads on)."""
        steps = self.correct_steps(where)
        return steps[0] if steps else None

    def same_element(self, sit: Situation, action: Action, point: tuple[int, int]) -> bool:
        """Would a tap at ``point`` hit the element ``action`` taps (a duplicate of it)?"""
        want = "long_clickable" if action.action == "long_press" else "clickable"
        a = element_at(sit.elements, *action.coordinate, want=want)
        return a is not None and element_at(sit.elements, *point, want=want) == a


__all__ = ["Oracle", "OracleError", "Situation", "TERMINATE_SUCCESS", "state_key"]
