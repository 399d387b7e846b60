"""The virtual phone: a deterministic Android-like device implementing ``Environment``.

``execute`` changes state only (no pixels); ``observe`` lays out and renders the current
screen, reusing a cached image when the screen looks the same.  Ground truth (app data and
the effect log) is reachable through :attr:`VirtualPhone.ground_truth` and
:meth:`VirtualPhone.check`, never through an :class:`~m2core.environment.Observation`.
"""

from __future__ import annotations

import copy
import io
import pickle
from typing import Any, Mapping, Sequence

from environments.phone import layout as screen_layout
from environments.phone import state as phone_state
from environments.phone import tasks, ui
from environments.phone.app import App, Ctx
from environments.phone.apps import APPS, app_by_name, build_world, installed
from environments.phone.render import Renderer
from m2core.actions import Action, ActionError
from m2core.environment import DeviceError, Observation, StepResult, Task
from m2core.errors import UsageError

SNAPSHOT_MAGIC = b"M2VP1\n"
KEY_NAMES = ("enter", "back", "home", "menu", "del", "backspace", "delete", "space", "tab",
             "volume_up", "volume_down", "volume_mute")

# simulated seconds an action takes
COST_S = {"click": 0.6, "long_press": 0.3, "swipe": 0.8, "type": 0.5, "key": 0.3,
          "system_button": 0.4, "open": 1.5, "wait": 0.0, "terminate": 0.0}
CHAR_S = 0.05


class GroundTruth:
    """Read-only access to what really happened (for tests, benchmarks, data quality)."""

    def __init__(self, phone: "VirtualPhone"):
        self._phone = phone

    @property
    def effects(self) -> tuple[dict, ...]:
        """A copy of every ground-truth effect the apps recorded, in order."""
        return tuple(copy.deepcopy(self._phone._state["effects"]))

    @property
    def log(self) -> tuple[str, ...]:
        """The effects' summary lines, in order."""
        return tuple(e["summary"] for e in self._phone._state["effects"])

    def data(self, app_id: str) -> dict:
        """A copy of app ``app_id``'s data."""
        return copy.deepcopy(self._phone._state["data"][app_id])

    def state(self) -> dict:
        """A deep copy of the phone's whole state."""
        # the state is plain data (snapshots pickle it): a pickle round trip is a deep copy
        # at C speed, several times faster than copy.deepcopy on a state this size
        return pickle.loads(pickle.dumps(self._phone._state, protocol=5))


def canonical_pickle(state: dict) -> bytes:
    """The state's bytes with pickle's memo off: equal states give equal bytes.  With the memo
    on, the bytes also record which parts of the state are one object seen twice, and that
    depends on the phone's history (a state restored cold shares less than the same state
    reached live), so a tree resumed on another device would record other snapshot digests
    than the uninterrupted run.  The state is plain data without cycles."""
    buf = io.BytesIO()
    pickler = pickle.Pickler(buf, protocol=5)
    pickler.fast = True
    pickler.dump(state)
    return buf.getvalue()


class VirtualPhone:
    """``VirtualPhone(width=1080, height=2400, seed=0)``; ``reset(task)`` sets up a task.

    ``apps``: the user apps installed (default: every app in :mod:`environments.phone.apps`); the
    launcher and Settings are system apps and always there.  A test can declare its own
    :class:`~environments.phone.app.App` and install it this way (tasks need the default set).
    """

    name = "virtual-phone"
    supports_snapshot = True

    def __init__(self, width: int = 1080, height: int = 2400, seed: int = 0, *,
                 image_format: str = "jpeg", render_cache: int = 96, apps: "Sequence[App] | None" = None,
                 render: bool = True):
        if not (320 <= width <= 4096 and 480 <= height <= 8192):
            raise UsageError("screen must be between 320x480 and 4096x8192 pixels")
        self.width, self.height, self.seed = width, height, seed
        self.apps: Mapping[str, App] = APPS if apps is None else installed(apps)
        self.renderer = Renderer(width, height, cache_size=render_cache, image_format=image_format)
        # render=False: screenshots are one blank image (for agents that read no pixels, such
        # as the simulated backend, whose searches would otherwise spend most time painting)
        self.render = render
        self.ground_truth = GroundTruth(self)
        self.task: Task | None = None
        self._layout: screen_layout.Layout | None = None
        self._state: dict = phone_state.new_state(build_world(seed, self.apps))
        self._layouts: dict[bytes, screen_layout.Layout] = {}  # snapshot -> its layout (see snapshot())

    # -- Environment -------------------------------------------------------------------
    def reset(self, task: Task | None = None) -> Observation:
        """Start ``task`` afresh (its world, the home screen) and observe."""
        self.reset_state(task)
        return self.observe()

    def reset_state(self, task: Task | None = None) -> None:
        """Like :meth:`reset` without rendering an observation."""
        self.task = task
        self._state = tasks.initial_state(task, self.seed, self.apps)
        self._layout = None
        self._settle()

    def observe(self) -> Observation:
        """The screen as an observation: its elements, the foreground package and the screenshot."""
        lay = self.layout()
        shot = self.renderer.encode(lay.ops) if self.render else self.renderer.encode(())
        return Observation(width=self.width, height=self.height, elements=lay.elements,
                           foreground_app=self.foreground_package, screenshot=shot,
                           image_format=self.renderer.image_format)

    def execute(self, action: Action) -> StepResult:
        """Perform ``action`` on the phone (checked to be on screen); the result says what failed."""
        if not isinstance(action, Action):
            return StepResult(ok=False, error=f"not an Action: {type(action).__name__}")
        try:
            action.check_on_screen(self.width, self.height)
        except ActionError as err:
            return StepResult(ok=False, error=str(err))
        error = getattr(self, f"_do_{action.action}")(action)
        if error:
            return StepResult(ok=False, error=error)
        cost = COST_S[action.action]
        if action.action in ("wait", "long_press"):
            cost += action.time or 0.0
        if action.action == "type":
            cost += CHAR_S * len(action.text or "")
        self._state["clock"] = round(self._state["clock"] + cost, 6)
        self._layout = None
        self._settle()
        return StepResult(ok=True, cost_s=cost)

    def snapshot(self) -> bytes:
        """The phone's state as bytes for :meth:`restore` (its layout kept for a quick restore)."""
        data = SNAPSHOT_MAGIC + canonical_pickle(self._state)
        # a search restores the same few snapshots again and again: keep their layouts (a
        # layout is a function of the state) so a restore does not lay the screen out anew;
        # one not built yet is built on the first restore that needs it
        if self._layout is None:
            return data
        self._layouts[data] = self._layout
        if len(self._layouts) > 256:
            self._layouts.pop(next(iter(self._layouts)))
        return data

    def restore(self, snapshot: bytes) -> None:
        """Put the phone back into the state :meth:`snapshot` took; DeviceError on foreign bytes."""
        if not isinstance(snapshot, (bytes, bytearray)) or not snapshot.startswith(SNAPSHOT_MAGIC):
            raise DeviceError("not a virtual-phone snapshot (take one with VirtualPhone.snapshot())")
        try:
            state = pickle.loads(snapshot[len(SNAPSHOT_MAGIC):])
        except Exception as err:
            raise DeviceError(f"corrupt virtual-phone snapshot: {err}") from None
        if not isinstance(state, dict) or state.get("v") != phone_state.VERSION:
            raise DeviceError("virtual-phone snapshot from another version; take a new one")
        if not set(state["stacks"]) <= set(self.apps):
            raise DeviceError("virtual-phone snapshot of a phone with other apps installed")
        self._state = state
        self._layout = self._layouts.get(snapshot)

    def close(self) -> None:
        """Drop the cached layout (nothing else is held)."""
        self._layout = None

    # -- measuring (never given to agents) ---------------------------------------------
    def check(self, task: Task | None = None) -> bool:
        """The task's ground-truth success check over the current app state."""
        task = task or self.task
        if task is None:
            raise ValueError("no task: pass one or reset(task) first")
        return tasks.check(task, self._state)

    def invariants(self) -> list[str]:
        """What is wrong with the current state (empty when consistent); for tests and fuzzing."""
        st, problems = self._state, []
        if st["fg"] not in self.apps or not st["stacks"].get(st["fg"]):
            return [f"foreground {st['fg']!r} is not an app with a back stack"]
        for app_id, stack in st["stacks"].items():
            for fr in stack:
                if fr["screen"] not in self.apps[app_id].screens:
                    problems.append(f"{app_id}: unknown screen {fr['screen']!r}")
                if fr["overlay"] is not None and fr["overlay"]["name"] not in self.apps[app_id].overlays:
                    problems.append(f"{app_id}: unknown overlay {fr['overlay']['name']!r}")
        frame = phone_state.top(st)
        lay = self.layout()
        if frame["focus"] is not None and frame["focus"] not in lay.visible_fields:
            problems.append(f"focused field {frame['focus']!r} is not on screen")
        if lay.scroll is not None and not 0 <= frame["off"] <= lay.scroll.max_off:
            problems.append(f"scroll offset {frame['off']} outside 0..{lay.scroll.max_off}")
        if lay.scroll is None and frame["overlay"] is None and frame["until"] <= st["clock"] and frame["off"]:
            problems.append(f"scroll offset {frame['off']} on a screen that does not scroll")
        for el in lay.elements:
            left, t, r, b = el.bounds
            if not all(type(v) is int for v in el.bounds):
                problems.append(f"element {el.label!r} bounds {el.bounds} are not integers")
            elif not (0 <= left < r <= self.width and 0 <= t < b <= self.height):
                problems.append(f"element {el.label!r} bounds {el.bounds} outside the screen")
        if st["toast"] is not None and st["toast"]["until"] <= st["clock"]:
            problems.append("an expired toast is still shown")
        if any(not {"kind", "summary"} <= set(e) for e in st["effects"]):
            problems.append("an effect without kind or summary")
        return problems

    # -- introspection --------------------------------------------------------------
    @property
    def foreground(self) -> str:
        """The id of the app in front."""
        return self._state["fg"]

    @property
    def foreground_package(self) -> str:
        """The package of the app in front."""
        return self.apps[self._state["fg"]].package

    @property
    def clock(self) -> float:
        """The phone's clock in seconds since the task started."""
        return self._state["clock"]

    def elements(self):
        """The UI elements of the current screen."""
        return self.layout().elements

    def layout(self) -> screen_layout.Layout:
        """The current screen's layout, laid out once per state."""
        if self._layout is None:
            self._layout = self._build()
        return self._layout

    def _loading_s(self, app_id: str, screen: str) -> float:
        return self.apps[app_id].loading.get(screen, 0.0)

    # -- building the screen ---------------------------------------------------------
    def _build(self) -> screen_layout.Layout:
        st = self._state
        app = self.apps[st["fg"]]
        frame = phone_state.top(st)
        assert frame is not None
        ctx = Ctx(self, app.id, frame)
        built = app.screens[frame["screen"]](ctx)
        loading = frame["until"] > st["clock"]
        overlay = None
        if frame["overlay"] is not None and not loading:
            ov = frame["overlay"]
            overlay = app.overlays[ov["name"]](Ctx(self, app.id, frame, ov["args"]))
        toast = st["toast"]["text"] if st["toast"] else ""
        settings = st["data"]["settings"]
        chrome = screen_layout.Chrome(clock=_clock_text(st["clock"]), battery=settings["battery"],
                          wifi=settings["wifi"] and not settings["airplane"],
                          keyboard=frame["focus"] is not None, toast=toast)
        common = dict(width=self.width, height=self.height, package=app.package, app_color=app.color,
                      off=frame["off"], fields=frame["fields"], focus=frame["focus"], overlay=overlay,
                      chrome=chrome, loading=loading)
        if isinstance(built, ui.Home):
            return screen_layout.layout_screen(view=None, home=built, **common)
        return screen_layout.layout_screen(view=built, **common)

    # -- what a device does to its apps (the virtual ADB device's am / pm) -----------------
    def force_stop(self, app_id: str) -> None:
        """Force-stop an app, as ``am force-stop`` does (the launcher cannot be stopped)."""
        phone_state.stop_app(self._state, app_id)
        self._layout = None
        self._settle()

    def restore_app_data(self, app_id: str, data: dict) -> None:
        """Put an app's data back to ``data`` (a copy is kept), as ``pm clear`` resets an app."""
        self._state["data"][app_id] = copy.deepcopy(data)
        self._layout = None
        self._settle()

    def _settle(self) -> None:
        """Restore the invariants after a change: expired toast, focus, scroll range."""
        st = self._state
        if st["toast"] and st["toast"]["until"] <= st["clock"]:
            st["toast"] = None
        frame = phone_state.top(st)
        if frame is not None and frame["focus"] is None and (
                frame["off"] == 0 or frame["overlay"] is not None or frame["until"] > st["clock"]):
            return  # no field to keep on screen, no scroll offset to clamp: no layout needed yet
        lay = self.layout()
        if frame["focus"] is not None and frame["focus"] not in lay.fields:
            frame["focus"] = None
            lay = self._relayout()
        if frame["focus"] is not None and frame["focus"] not in lay.visible_fields:
            idx = lay.body_field_index.get(frame["focus"])
            if idx is not None and lay.scroll is not None:
                frame["off"] = idx if idx < frame["off"] else frame["off"]
                while frame["focus"] not in lay.visible_fields and frame["off"] < lay.scroll.max_off:
                    frame["off"] += 1
                    lay = self._relayout()
            if frame["focus"] not in lay.visible_fields:
                frame["focus"] = None
                lay = self._relayout()
        # keep the scroll offset what the layout could show (content may have shrunk)
        if frame["overlay"] is None and frame["until"] <= st["clock"]:
            want_off = lay.scroll.off if lay.scroll is not None else 0
            if frame["off"] != want_off:
                frame["off"] = want_off
                self._relayout()

    def _relayout(self) -> screen_layout.Layout:
        self._layout = None
        return self.layout()

    # -- actions ---------------------------------------------------------------------
    def _hit(self, x: int, y: int, want: str) -> int | None:
        best = None
        for i, el in enumerate(self.layout().elements):
            if el.contains(x, y) and getattr(el, want):
                left, t, r, b = el.bounds
                area = (r - left) * (b - t)
                if best is None or area < best[0]:
                    best = (area, i)
        return None if best is None else best[1]

    def _do_click(self, a: Action) -> str | None:
        i = self._hit(*a.coordinate, "clickable")
        if i is None:
            outside = self.layout().outside
            return self._dispatch(outside) if outside else None
        return self._dispatch(self.layout().acts[i][0])

    def _do_long_press(self, a: Action) -> str | None:
        i = self._hit(*a.coordinate, "long_clickable")
        if i is None:
            return None
        return self._dispatch(self.layout().acts[i][1])

    def _do_swipe(self, a: Action) -> str | None:
        lay = self.layout()
        sc = lay.scroll
        (x1, y1), (x2, y2) = a.coordinate, a.coordinate2
        if sc is None or abs(y2 - y1) <= abs(x2 - x1):
            return None
        left, t, r, b = sc.bounds
        if not (left <= x1 < r and t <= y1 < b):
            return None
        n = max(1, round(abs(y2 - y1) / max(sc.mean_h, 1.0)))
        frame = phone_state.top(self._state)
        frame["off"] = min(max(0, sc.off + (n if y2 < y1 else -n)), sc.max_off)
        return None

    def _do_type(self, a: Action) -> str | None:
        frame = phone_state.top(self._state)
        fid = frame["focus"]
        if fid is None:
            return "type: no text field is focused (click a field first)"
        frame["fields"][fid] = frame["fields"].get(fid, "") + a.text
        return None

    def _do_key(self, a: Action) -> str | None:
        name = a.text.strip().lower().replace("keycode_", "").replace(" ", "_")
        if name in ("back", "home", "menu"):
            return self._system(name.capitalize())
        if name == "enter":
            return self._system("Enter")
        if name in ("del", "backspace", "delete"):
            return self._dispatch(("key", "del"))
        if name in ("space", "tab"):
            return self._dispatch(("key", " ")) if phone_state.top(self._state)["focus"] else None
        if name.startswith("volume_"):
            s = self._state["data"]["settings"]
            s["media_volume"] = {"volume_up": min(10, s["media_volume"] + 1),
                                 "volume_down": max(0, s["media_volume"] - 1),
                                 "volume_mute": 0}[name]
            Ctx(self, "settings", None).toast(f"Media volume {s['media_volume']}")
            return None
        if len(a.text) == 1 and phone_state.top(self._state)["focus"]:
            return self._dispatch(("key", a.text))
        return f"key: unknown key {a.text!r}; known keys: {', '.join(KEY_NAMES)}"

    def _do_system_button(self, a: Action) -> str | None:
        return self._system(a.button)

    def _do_open(self, a: Action) -> str | None:
        app = app_by_name(a.text, self.apps)
        if app is None:
            names = ", ".join(x.name for x in self.apps.values() if x.id != phone_state.LAUNCHER)
            return f"open: no app named {a.text!r}; installed apps: {names}"
        self._launch(app.id, None, {}, None)
        return None

    def _do_wait(self, a: Action) -> str | None:
        frame = phone_state.top(self._state)
        frame["until"] = 0.0  # waiting lets a loading screen finish
        return None

    def _do_terminate(self, a: Action) -> str | None:
        return None

    def _system(self, button: str) -> str | None:
        st = self._state
        frame = phone_state.top(st)
        if button == "Back":
            if frame["overlay"] is not None:
                frame["overlay"] = None
            elif frame["focus"] is not None:
                frame["focus"] = None
            else:
                self._back_in_app()
        elif button == "Home":
            frame["focus"] = None
            phone_state.go_home(st)
        elif button == "Menu":
            lay_menu = getattr(self._view(), "menu", None)
            if lay_menu and frame["overlay"] is None and frame["until"] <= st["clock"]:
                self._open_overlay(st["fg"], lay_menu, {})
        elif button == "Enter":
            fid = frame["focus"]
            if fid is not None:
                f = self.layout().fields.get(fid)
                if f is not None and f.submit is not None:
                    return self._dispatch(f.submit)
                frame["focus"] = None  # the IME's "Done": the keyboard goes away
        return None

    def _view(self):
        st = self._state
        frame = phone_state.top(st)
        return self.apps[st["fg"]].screens[frame["screen"]](Ctx(self, st["fg"], frame))

    def _back_in_app(self) -> None:
        st = self._state
        if st["fg"] == phone_state.LAUNCHER:
            return
        if not phone_state.pop_frame(st, st["fg"]):
            st["fg"] = phone_state.LAUNCHER

    def _launch(self, app_id: str, screen: str | None, args: Mapping[str, Any],
                fields: Mapping[str, str] | None) -> None:
        st = self._state
        if app_id not in self.apps:  # a link into an app this phone does not have
            Ctx(self, phone_state.LAUNCHER, None).toast("No app can open this")
            return
        cur = phone_state.top(st)
        if cur is not None:
            cur["focus"] = None
        stack = st["stacks"].get(app_id)
        if not stack:
            st["stacks"][app_id] = []
            phone_state.push_frame(st, app_id, self.apps[app_id].start, {},
                                   self._loading_s(app_id, self.apps[app_id].start))
        st["fg"] = app_id
        if screen is not None:
            phone_state.push_frame(st, app_id, screen, args, self._loading_s(app_id, screen), fields)

    def _open_overlay(self, app_id: str, name: str, args: Mapping[str, Any]) -> None:
        frame = phone_state.top(self._state)
        if name not in self.apps[app_id].overlays:
            raise KeyError(f"{app_id}: no overlay {name!r}")
        frame["overlay"] = {"name": name, "args": dict(args)}
        built = self.apps[app_id].overlays[name](Ctx(self, app_id, frame, args))
        for w in getattr(built, "body", ()):
            if isinstance(w, ui.Field):
                frame["fields"].pop(w.id, None)
        frame["focus"] = None

    def _dispatch(self, act: Any) -> str | None:
        if act is None:
            return None
        st = self._state
        app_id = st["fg"]
        frame = phone_state.top(st)
        kind = act[0]
        if kind == "push":
            phone_state.push_frame(st, app_id, act[1], act[2], self._loading_s(app_id, act[1]))
        elif kind == "replace":
            phone_state.pop_frame(st, app_id)
            phone_state.push_frame(st, app_id, act[1], act[2], self._loading_s(app_id, act[1]))
        elif kind == "pop":
            self._back_in_app()
        elif kind == "call":
            self.apps[app_id].handlers[act[1]](Ctx(self, app_id, frame), **act[2])
        elif kind == "overlay":
            self._open_overlay(app_id, act[1], act[2])
        elif kind == "dismiss":
            frame["overlay"] = None
        elif kind == "focus":
            frame["focus"] = act[1]
        elif kind == "clear":
            frame["fields"][act[1]] = ""
            frame["focus"] = act[1]
        elif kind == "launch":
            if frame is not None:
                frame["overlay"] = None
            self._launch(act[1], act[2], act[3], None)
        elif kind == "sys":
            return self._system(act[1])
        elif kind == "key":
            fid = frame["focus"]
            if fid is None:
                return None
            if act[1] == "del":
                frame["fields"][fid] = frame["fields"].get(fid, "")[:-1]
            elif act[1] == "enter":
                return self._system("Enter")
            else:
                frame["fields"][fid] = frame["fields"].get(fid, "") + act[1]
        else:  # pragma: no cover - an app declared an unknown act
            raise ValueError(f"unknown act {act!r}")
        return None


def _clock_text(clock: float) -> str:
    minutes = 9 * 60 + 41 + int(clock // 60)
    return f"{(minutes // 60) % 24:02d}:{minutes % 60:02d}"


__all__ = ["VirtualPhone", "GroundTruth", "KEY_NAMES"]
