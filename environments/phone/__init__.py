"""The virtual phone: the embedded default environment (synthetic apps rendered with Pillow).

    from environments.phone import VirtualPhone, instantiate, reference_solution
    task = instantiate("messages.send_message", seed=3)
    phone = VirtualPhone()              # 1080x2400
    obs = phone.reset(task)             # agents get Observations and nothing else
    for action in reference_solution(task, phone):
        phone.execute(action)
    phone.check(task)                   # ground truth, for measuring only -> True
    phone.ground_truth.effects          # what really happened
"""

from __future__ import annotations

from environments.phone.apps import APPS
from environments.phone.phone import GroundTruth, VirtualPhone
from environments.phone.solutions import instantiate, reference_solution
from environments.phone.tasks import TASKS, SolutionError, TaskTemplate, UnknownTemplate, get_task, list_templates


def list_apps() -> list[str]:
    """The installed apps' names (what the ``open`` action accepts)."""
    return [a.name for a in APPS.values() if a.id != "launcher"]


__all__ = ["GroundTruth", "SolutionError", "TASKS", "TaskTemplate", "UnknownTemplate", "VirtualPhone", "get_task",
           "instantiate", "list_apps", "list_templates", "reference_solution"]
