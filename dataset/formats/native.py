"""The native format: one trajectory per line, everything the log knows about each step.

``<split>.jsonl`` (``data.jsonl`` without ``--split``), records ordered by tree and node id::

    {"id": "t-…:7", "source": "mined", "success": true, "tree_id": "t-…", "node_id": 7, "path": [0, 1, 4, 7],
     "intent": "...", "app": "notes", "task_id": "notes.pin_note#s2", "template": "notes.pin_note",
     "task_length": 3, "recycled_from": null, "width": 1080, "height": 2400, "length": 3,
     "steps": [{"step": 0, "node_id": 1, "screenshot": "images/<sha256>.jpg", "ui": "ui/<sha256>.xml",
                "ui_hash": "...", "foreground_app": "...", "width": 1080, "height": 2400,
                "action": {"action": "click", "coordinate": [405, 1035]},   # mobile_use, device pixels
                "description": "click 'Notes'", "thought": "...", "element": {"bounds": [l, t, r, b], ...}},
               ...,
               {"step": 3, "node_id": null, ..., "action": {"action": "terminate", "status": "success"},
                "closing": true}],
     "final": {"screenshot": ..., "ui": ..., "ui_hash": ..., "foreground_app": ...}}

``length`` counts the executed actions; the closing ``terminate`` (on the screen the judge
found successful; ``--no-terminate`` leaves it out) is marked ``"closing": true``.
A recycled row (``source = "recycled"``) has null ``task_id``, ``template`` and
``task_length`` (it is another task than its tree's) and says where it comes from in
``recycled_from`` (``tree_id``, ``node_id``, ``tree_intent``, ``task_id``, ``template``,
``task_length`` of the tree).  This is also the gold format of ``m2 eval steps``.
"""

from __future__ import annotations

from typing import Any, Sequence

from dataset.model import ScreenRecord, Trajectory
from dataset.options import ExportOptions
from dataset.writer import DatasetWriter, by_split


def screen(s: ScreenRecord, writer: DatasetWriter) -> dict[str, Any]:
    """A screen as the native format writes it: its screenshot and UI files, hash, app and size."""
    return {"screenshot": writer.screenshot(s), "ui": writer.ui(s), "ui_hash": s.ui_hash,
            "foreground_app": s.foreground_app, "width": s.width, "height": s.height}


def record(t: Trajectory, writer: DatasetWriter) -> dict[str, Any]:
    """A trajectory as one native record: its facts and each step with its screen and action."""
    steps = []
    for st in t.steps:
        d = {"step": st.index, "node_id": st.node_id, **screen(st.screen, writer), "action": st.action.to_args(),
             "description": st.description, "thought": st.thought, "element": st.element}
        if st.closing:
            d["closing"] = True
        steps.append(d)
    return {"id": t.id, "source": t.source, "success": t.success, "tree_id": t.tree_id, "node_id": t.node_id,
            "path": list(t.path), "intent": t.intent, "app": t.app, "task_id": t.task_id, "template": t.template,
            "task_length": t.task_length, "recycled_from": t.recycled_from, "width": t.width, "height": t.height,
            "length": len(t.actions), "steps": steps, "final": screen(t.final, writer)}


def write(trajs: Sequence[Trajectory], writer: DatasetWriter, opts: ExportOptions) -> dict[str, int]:
    """Write the trajectories as native records, one JSON-lines file per split."""
    records: dict[str, int] = {}
    for split, ts in by_split(trajs, opts).items():
        name = f"{split}.jsonl"
        records[name] = writer.jsonl(name, (record(t, writer) for t in ts))
    return records


__all__ = ["record", "screen", "write"]
