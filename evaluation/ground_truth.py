"""Measuring mined data against the virtual phone's ground truth (never used by agents).

A mined trajectory is *confirmed* when its actions, replayed from the task's start on a
fresh phone, leave the phone in a state that the task's ground-truth check accepts.
"""

from __future__ import annotations

from environments.phone import VirtualPhone
from m2core.environment import Task
from m2store.reducer import TreeState


def replay_path(state: TreeState, node_id: int, task: Task, width: int = 1080, height: int = 2400):
    """A fresh virtual phone after the path's actions (None if the task has no template)."""
    if not task.template:
        return None
    phone = VirtualPhone(width=width, height=height, seed=state.seed)
    phone.reset_state(task)
    for nid in state.path_to(node_id)[1:]:
        phone.execute(state.nodes[nid].action)
    return phone


def confirmed(state: TreeState, node_id: int, task: Task) -> bool | None:
    """Whether the path to ``node_id`` really achieves the task (None: no ground truth)."""
    root = state.nodes[0].observation or {}
    phone = replay_path(state, node_id, task, root.get("width", 1080), root.get("height", 2400))
    if phone is None:
        return None
    return bool(phone.check(task))
