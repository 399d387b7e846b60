"""Home-screen tasks."""

from __future__ import annotations

from environments.phone.apps import APPS
from environments.phone.tasks.base import TaskTemplate

_APPS = ("messages", "contacts", "maps", "shop", "calendar", "music", "notes", "mail", "settings")


def _sample(rng, world):
    a = rng.choice(_APPS)
    return {"app_id": a, "app": APPS[a].name}


def _check(state, p):
    stack = state["stacks"].get(p["app_id"]) or [{}]
    return state["fg"] == p["app_id"] and stack[-1].get("screen") == APPS[p["app_id"]].start


TEMPLATES = [
    TaskTemplate(
        id="launcher.open_app", app="launcher",
        phrasings=("Open the {app} app", "Launch {app}", "Go to {app}", "Start {app} for me",
                   "I want to use {app}, open it"),
        sample=_sample, check=_check, solve=lambda d, p: d.open(p["app"]),
    ),
]
