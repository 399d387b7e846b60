"""Task templates for the virtual phone: registry, instantiation, checks, reference solutions.

``instantiate("messages.send_message", 3)`` gives a :class:`~m2core.environment.Task` with id
``"messages.send_message#s3"``; ``VirtualPhone.reset(task)`` sets up its start;
``check(task, state)`` is its verdict (the GUI steps that solve it:
:mod:`environments.phone.solutions`).
"""

from __future__ import annotations

from typing import Mapping

from environments.phone import state as phone_state
from environments.phone.app import App
from environments.phone.apps import APPS, app_by_name, build_world
from environments.phone.tasks import (
    calendar,
    contacts,
    cross_app,
    launcher,
    mail,
    maps,
    messages,
    music,
    notes,
    settings,
    shop,
)
from environments.phone.tasks.base import Driver, SolutionError, TaskTemplate
from m2core.environment import Task
from m2core.errors import NotFound

_MODULES = (launcher, settings, contacts, messages, maps, shop, calendar, music, notes, mail, cross_app)
TASKS: dict[str, TaskTemplate] = {}
for _m in _MODULES:
    for _t in _m.TEMPLATES:
        if _t.id in TASKS:  # pragma: no cover - a registry bug
            raise RuntimeError(f"duplicate task template {_t.id}")
        TASKS[_t.id] = _t


class UnknownTemplate(NotFound, KeyError):
    """No task template with that id."""


def get_task(template_id: str) -> TaskTemplate:
    """The task template ``template_id``; UnknownTemplate (naming the choices) otherwise."""
    try:
        return TASKS[template_id]
    except KeyError:
        raise UnknownTemplate(f"unknown task template {template_id!r}; choose one of: {', '.join(TASKS)}") from None


def list_templates(app: str | None = None) -> list[TaskTemplate]:
    """The task templates of ``app`` (those that touch it too), or all."""
    return [t for t in TASKS.values() if app is None or t.app == app or app in t.apps]


def initial_state(task: Task | None, phone_seed: int, apps: Mapping[str, App] = APPS) -> dict:
    """The phone state at a task's start (the home screen of the seeded world without one)."""
    if task is None or task.template is None:
        state = phone_state.new_state(build_world(phone_seed if task is None else task.seed, apps))
        if task is not None and task.app:
            app = app_by_name(task.app, apps)
            if app is not None:
                _start_in(state, app)
        return state
    if apps != APPS:
        raise ValueError(f"task template {task.template!r} needs the default apps; "
                         "a phone with its own app set takes tasks without a template")
    t = get_task(task.template)
    data = build_world(task.seed)
    if t.setup is not None:
        t.setup(data, dict(task.params))
    state = phone_state.new_state(data)
    if t.start != phone_state.LAUNCHER:
        _start_in(state, APPS[t.start])
    return state


def _start_in(state: dict, app: App) -> None:
    state["stacks"][app.id] = []
    phone_state.push_frame(state, app.id, app.start, {}, 0.0)
    state["fg"] = app.id


def check(task: Task, state: dict) -> bool:
    """Whether ``state`` passes the ground-truth check of ``task``'s template."""
    if task.template is None:
        raise ValueError(f"task {task.task_id!r} has no template, so no ground-truth check")
    return bool(get_task(task.template).check(state, dict(task.params)))


__all__ = ["TASKS", "Driver", "SolutionError", "TaskTemplate", "UnknownTemplate", "check", "get_task",
           "initial_state", "list_templates"]
