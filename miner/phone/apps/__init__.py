"""The installed apps, in launcher order.  Each module declares one :class:`App` as data."""

from __future__ import annotations

import random

from miner.phone.app import App
from miner.phone.apps import (calendar, contacts, launcher, mail, maps, messages, music, notes,
                              settings, shop)

# contacts first: other apps' worlds draw on the people it picked
_ORDER = (contacts, settings, messages, maps, shop, calendar, music, notes, mail)
APPS: dict[str, App] = {m.APP.id: m.APP for m in _ORDER}
APPS[launcher.APP.id] = launcher.APP


def app_by_name(name: str) -> App | None:
    """The app whose name, id or package is ``name`` (case- and space-insensitive)."""
    key = "".join(name.split()).casefold()
    for app in APPS.values():
        if app.id == "launcher":
            continue
        if key in ("".join(app.name.split()).casefold(), app.id, app.package):
            return app
    return None


def build_world(seed: int) -> dict:
    """The initial data of every app for ``seed`` (deterministic)."""
    data: dict = {}
    for app in APPS.values():
        data[app.id] = app.world(random.Random(f"{seed}:{app.id}"), data) if app.world else {}
    return data


__all__ = ["APPS", "app_by_name", "build_world"]
