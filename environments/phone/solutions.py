"""Task instances and their reference solutions: ``instantiate(template, seed)`` samples a
template's parameters and intent; ``reference_solution(task)`` gives the GUI steps that solve
it from its start, found by driving a fresh virtual phone with the template's solver (and
checked against its ground truth).  Above both the phone and the templates: it drives one
with the other."""

from __future__ import annotations

import json
import random
from functools import lru_cache

from environments.phone.apps import build_world
from environments.phone.phone import VirtualPhone
from environments.phone.tasks import get_task
from environments.phone.tasks.base import Driver, SolutionError, TaskTemplate
from m2core.actions import Action
from m2core.environment import Task


def _key(params) -> str:
    return json.dumps(dict(params), sort_keys=True, default=str)


def _params(template: TaskTemplate, seed: int) -> tuple[dict, str]:
    rng = random.Random(f"{template.id}#{seed}")
    params = template.sample(rng, build_world(seed))
    return params, template.intent(params, rng)


def instantiate(template_id: str, seed: int = 0) -> Task:
    """The task of ``template_id`` for ``seed``: its parameters, intent and reference length."""
    t = get_task(template_id)
    params, intent = _params(t, seed)
    task = Task(task_id=f"{t.id}#s{seed}", intent=intent, app=t.app, template=t.id, params=params, seed=seed)
    length = len(_solution(t.id, seed, _key(params), 1080, 2400))
    return Task(**{**task.__dict__, "length": length})


@lru_cache(maxsize=2048)
def _solution(template_id: str, seed: int, params_key: str, width: int, height: int) -> tuple[Action, ...]:
    t = get_task(template_id)
    params = json.loads(params_key)
    task = Task(task_id=f"{t.id}#s{seed}", intent="", app=t.app, template=t.id, params=params, seed=seed)
    phone = VirtualPhone(width, height, seed)
    phone.reset_state(task)
    driver = Driver(phone)
    t.solve(driver, params)
    if not phone.check(task):
        raise SolutionError(f"{task.task_id}: the reference solution does not pass the check")
    return tuple(driver.actions)


def reference_solution(task: Task, phone=None) -> list[Action]:
    """The task's reference GUI steps from its start, in the pixels of ``phone`` (default 1080x2400)."""
    if task.template is None:
        raise ValueError(f"task {task.task_id!r} has no template, so no reference solution")
    w, h = (phone.width, phone.height) if phone is not None else (1080, 2400)
    return list(_solution(task.template, task.seed, _key(task.params), w, h))



__all__ = ["instantiate", "reference_solution"]
