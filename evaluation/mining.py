"""How good is the mined data?  Measured against the virtual phone's ground truth.

Per app and reference task length (and overall):

* **mining success ratio** — trees with at least one node the JudgeAgent judged success,
  over all trees;
* **data quality** — success trajectories whose actions, replayed from the task's start on
  a fresh virtual phone (:func:`evaluation.ground_truth.replay_path`), satisfy the task's ground-truth
  check, over the success trajectories that have a ground truth (a template task);
* **reproducibility** — success trajectories whose replay reaches the same final screen as
  the log recorded (the ``ui_hash`` of the UI tree and foreground app equals the last
  observation's), over the same set.

Trees mined from free intents (no template) count in the success ratio only.  Agents never
see any of this: it is the measuring stick, not a signal for the search.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from evaluation import ground_truth
from m2core.environment import Task, ui_hash
from m2store import Store


@dataclass
class Group:
    app: str | None
    task_length: int | None
    trees: int = 0
    success_trees: int = 0
    trajectories: int = 0  # success trajectories
    checked: int = 0  # ... with a ground truth
    confirmed: int = 0
    reproduced: int = 0

    def add(self, other: "Group") -> None:
        """Add ``other``'s counts (trees, successes, trajectories, checked, confirmed, reproduced) to this group's."""
        for k in ("trees", "success_trees", "trajectories", "checked", "confirmed", "reproduced"):
            setattr(self, k, getattr(self, k) + getattr(other, k))

    def to_dict(self) -> dict[str, Any]:
        """The group's counts with its three ratios: mining success, data quality, reproducibility."""
        return {"app": self.app, "task_length": self.task_length, "trees": self.trees,
                "success_trees": self.success_trees, "mining_success_ratio": _ratio(self.success_trees, self.trees),
                "trajectories": self.trajectories, "checked": self.checked, "confirmed": self.confirmed,
                "data_quality": _ratio(self.confirmed, self.checked), "reproduced": self.reproduced,
                "reproducibility": _ratio(self.reproduced, self.checked)}


def _ratio(a: int, b: int) -> float | None:
    return round(a / b, 6) if b else None


@dataclass
class QualityReport:
    groups: list[Group] = field(default_factory=list)
    overall: Group = field(default_factory=lambda: Group(None, None))
    failures: list[dict[str, Any]] = field(default_factory=list)  # trajectories not confirmed / not reproduced

    def to_dict(self) -> dict[str, Any]:
        """The report as a dict: the groups, the overall group and the failed trajectories."""
        return {"groups": [g.to_dict() for g in self.groups], "overall": self.overall.to_dict(),
                "failures": self.failures}


def check_trajectory(state: Any, node_id: int) -> tuple[bool, bool] | None:
    """(confirmed by the ground truth, same final screen) for the path to ``node_id``; None
    when the tree's task has no ground truth."""
    task = Task.from_dict(state.task)
    root = state.nodes[0].observation or {}
    phone = ground_truth.replay_path(state, node_id, task, root.get("width", 1080), root.get("height", 2400))
    if phone is None:
        return None
    recorded = (state.nodes[node_id].observation or {}).get("ui_hash")
    same = ui_hash(phone.elements(), phone.foreground_package) == recorded
    return bool(phone.check(task)), same


def measure(store: Store, tree_ids: list[str] | None = None) -> QualityReport:
    """Check every success trajectory of the trees against the ground truth, counted by app and task length."""
    ids = tree_ids if tree_ids is not None else store.tree_ids()
    groups: dict[tuple[str | None, int | None], Group] = {}
    report = QualityReport()
    for tid in ids:
        state = store.fold(tid)
        app = state.task.get("app")
        length = state.task.get("length")
        key = (app, length)
        g = groups.setdefault(key, Group(app, length))
        g.trees += 1
        wins = state.success_nodes()
        g.success_trees += bool(wins)
        for node in wins:
            g.trajectories += 1
            result = check_trajectory(state, node)
            if result is None:
                continue
            ok, same = result
            g.checked += 1
            g.confirmed += ok
            g.reproduced += same
            if not (ok and same):
                report.failures.append({"tree_id": tid, "node_id": node, "confirmed": ok, "reproduced": same})
    report.groups = [groups[k] for k in sorted(groups, key=lambda k: (k[0] or "", k[1] if k[1] is not None else -1))]
    for g in report.groups:
        report.overall.add(g)
    return report


def format_report(r: QualityReport) -> str:
    """The report as a text table: one row per app and length, then the overall row."""
    def pct(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.1f}"

    head = (f"{'app':<10} {'length':>6} {'trees':>6} {'success %':>9} {'trajectories':>12} {'quality %':>9} "
            f"{'reproducible %':>14}")
    lines = [head, "-" * len(head)]
    for g in [*r.groups, r.overall]:
        d = g.to_dict()
        app = "overall" if g is r.overall else (g.app or "-")
        length = "" if g is r.overall else ("-" if g.task_length is None else str(g.task_length))
        lines.append(f"{app:<10} {length:>6} {g.trees:>6} {pct(d['mining_success_ratio']):>9} {g.trajectories:>12} "
                     f"{pct(d['data_quality']):>9} {pct(d['reproducibility']):>14}")
    return "\n".join(lines)


__all__ = ["Group", "QualityReport", "check_trajectory", "format_report", "measure"]
