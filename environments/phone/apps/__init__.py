"""The installed apps, in launcher order.  Each module declares one :class:`App` as data."""

from __future__ import annotations

import random
from typing import Iterable, Mapping

from environments.phone.app import App
from environments.phone.apps import calendar, contacts, launcher, mail, maps, messages, music, notes, settings, shop

# contacts first: other apps' worlds draw on the people it picked
_ORDER = (contacts, settings, messages, maps, shop, calendar, music, notes, mail)
APPS: dict[str, App] = {m.APP.id: m.APP for m in _ORDER}
APPS[launcher.APP.id] = launcher.APP


SYSTEM = (launcher.APP, settings.APP)  # on every phone, whatever else is installed


def installed(apps: Iterable[App]) -> dict[str, App]:
    """The app set of a phone with ``apps`` installed (id -> App): the system apps (an app in
    ``apps`` with a system app's id replaces it), and before each app the apps it ``needs``
    (their worlds are built first)."""
    out: dict[str, App] = {}

    def add(app: App, chain: tuple[str, ...]) -> None:
        if not isinstance(app, App):
            raise TypeError(f"not an App: {app!r}")
        have = out.get(app.id)
        if have is not None:
            if have is not app:
                raise ValueError(f"two different apps with the id {app.id!r}")
            return
        if app.id in chain:
            raise ValueError(f"apps that need each other: {' -> '.join(chain + (app.id,))}")
        for dep in app.needs:
            found = next((a for a in wanted if a.id == dep), None) or APPS.get(dep)
            if found is None:
                raise ValueError(f"app {app.id!r} needs {dep!r}, which is neither given nor in environments.phone.apps")
            add(found, chain + (app.id,))
        out[app.id] = app

    wanted = list(apps)
    system = [next((a for a in wanted if a.id == s.id), s) for s in SYSTEM]  # a given one replaces it
    for app in (*system, *wanted):
        add(app, ())
    return out


def app_by_name(name: str, apps: Mapping[str, App] = APPS) -> App | None:
    """The app whose name, id or package is ``name`` (case- and space-insensitive)."""
    key = "".join(name.split()).casefold()
    for app in apps.values():
        if app.id == "launcher":
            continue
        if key in ("".join(app.name.split()).casefold(), app.id, app.package):
            return app
    return None


def build_world(seed: int, apps: Mapping[str, App] = APPS) -> dict:
    """The initial data of every app for ``seed`` (deterministic)."""
    data: dict = {}
    for app in apps.values():
        data[app.id] = app.world(random.Random(f"{seed}:{app.id}"), data) if app.world else {}
    return data


__all__ = ["APPS", "SYSTEM", "app_by_name", "build_world", "installed"]
