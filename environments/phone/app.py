"""An app is data: screens, overlays and handlers keyed by name, plus its initial data.

Screen builders and overlay builders are pure functions of a :class:`Ctx` (they read
state, never write it); handlers are the only code that changes app data, and they record
what they did as ground-truth effects.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from environments.phone import state as phone_state


@dataclass(frozen=True)
class App:
    id: str
    name: str
    letter: str
    color: str
    start: str
    screens: Mapping[str, Callable[["Ctx"], Any]]
    overlays: Mapping[str, Callable[["Ctx"], Any]] = field(default_factory=dict)
    handlers: Mapping[str, Callable[..., None]] = field(default_factory=dict)
    loading: Mapping[str, float] = field(default_factory=dict)  # screen -> seconds of "Loading…"
    world: Callable[[random.Random, dict], dict] | None = None  # initial data from the seed
    needs: tuple[str, ...] = ()  # apps whose data this one reads: installed with it, worlds built first

    @property
    def package(self) -> str:
        """The app's Android package name (``com.m2.<id>``)."""
        return f"com.m2.{self.id}"


class Ctx:
    """What a screen, overlay or handler of one app may see and do."""

    def __init__(self, phone: Any, app_id: str, frame: dict | None, args: Mapping[str, Any] | None = None):
        self._phone = phone
        self.state: dict = phone._state
        self.app_id = app_id
        self.frame = frame
        self.args: Mapping[str, Any] = args if args is not None else (frame["args"] if frame else {})

    # -- reading ------------------------------------------------------------------
    @property
    def data(self) -> dict:
        """This app's data (mutable: handlers change it)."""
        return self.state["data"][self.app_id]

    def app_data(self, app_id: str) -> dict:
        """Another app's data, by id."""
        return self.state["data"][app_id]

    @property
    def apps(self) -> Mapping[str, App]:
        """The apps installed on this phone (id -> App)."""
        return self._phone.apps

    @property
    def frame_args(self) -> Mapping[str, Any]:
        """The arguments of the frame on top (empty without one)."""
        return self.frame["args"] if self.frame else {}

    def field(self, field_id: str) -> str:
        """The text in the field ``field_id`` of the current frame ("" if none)."""
        return (self.frame or {}).get("fields", {}).get(field_id, "")

    @property
    def today(self) -> str:
        """Today's date as the calendar says it ("Monday, 3 May")."""
        return self.state["data"]["calendar"]["today"]

    # -- doing (handlers only) ----------------------------------------------------
    def push(self, screen: str, /, fields: Mapping[str, str] | None = None, **args: Any) -> None:
        """Open ``screen`` of this app on top of its back stack, with ``args`` and prefilled ``fields``."""
        phone_state.push_frame(self.state, self.app_id, screen, args, self._phone._loading_s(self.app_id, screen),
                               fields)

    def replace(self, screen: str, /, **args: Any) -> None:
        """Replace the frame on top with ``screen``."""
        phone_state.pop_frame(self.state, self.app_id)
        self.push(screen, **args)

    def pop(self) -> None:
        """Go back one screen in this app (as Back does)."""
        self._phone._back_in_app()

    def pop_to(self, screen: str) -> None:
        """Pop this app's back stack until ``screen`` is on top (or one frame is left)."""
        phone_state.pop_to(self.state, self.app_id, screen)

    def launch(self, app_id: str, screen: str | None = None, /, fields: Mapping[str, str] | None = None,
               **args: Any) -> None:
        """Bring ``app_id`` to the front, on ``screen`` with ``args`` and ``fields`` when given."""
        self._phone._launch(app_id, screen, args, fields)

    def overlay(self, name: str, /, **args: Any) -> None:
        """Open the dialog or menu ``name`` of this app over the current screen."""
        self._phone._open_overlay(self.app_id, name, args)

    def force_stop(self, app_id: str) -> None:
        """Stop ``app_id`` (its back stack is dropped; the launcher comes forward if it was in front)."""
        phone_state.stop_app(self.state, app_id)
        self._phone._layout = None

    def dismiss(self) -> None:
        """Close the dialog or menu over the screen on top, if any."""
        top = phone_state.top(self.state)
        if top is not None:
            top["overlay"] = None

    def set_field(self, field_id: str, text: str) -> None:
        """Put ``text`` into the field ``field_id`` of the current frame."""
        if self.frame is not None:
            self.frame["fields"][field_id] = text

    def toast(self, text: str) -> None:
        """Show ``text`` as a toast for TOAST_S seconds of the phone's clock."""
        self.state["toast"] = {"text": text, "until": self.state["clock"] + phone_state.TOAST_S}

    def effect(self, kind: str, summary: str, /, **fields: Any) -> None:
        """Record a ground-truth effect (for measuring only; agents never see it).

        ``summary`` is the human line ("message sent to Rick: ..."); ``fields`` the facts.
        """
        self.state["effects"].append({"kind": kind, **fields, "summary": summary, "t": round(self.state["clock"], 3)})
