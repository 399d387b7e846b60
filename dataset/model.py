"""The dataset model: a success trajectory as the log knows it, step by step, with the
wrong branches beside each step (no pixels: screens are blob names and facts).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from m2core.actions import Action


@dataclass(frozen=True)
class ScreenRecord:
    """One recorded observation: blob names and screen facts (no pixels)."""

    screenshot: str
    ui: str | None
    ui_hash: str | None
    width: int
    height: int
    foreground_app: str
    image_format: str

    @classmethod
    def from_ref(cls, ref: dict[str, Any]) -> "ScreenRecord":
        """The screen of an observation reference as the log stores it (PNG unless it says)."""
        return cls(screenshot=ref["screenshot"], ui=ref.get("ui"), ui_hash=ref.get("ui_hash"),
                   width=int(ref["width"]), height=int(ref["height"]),
                   foreground_app=ref.get("foreground_app") or "", image_format=ref.get("image_format") or "png")


@dataclass(frozen=True)
class Branch:
    """A wrong branch beside a step: an executed sibling judged off track, or an invalid candidate."""

    kind: str  # "failed" (judged failure / could not execute), "low_reward", "invalid_candidate"
    node_id: int | None
    action: Action | None
    description: str
    thought: str
    raw: str
    status: str | None
    reward: float | None
    result: ScreenRecord | None  # the screen after the sibling's action (None: not executed / no change)


@dataclass(frozen=True)
class TrajectoryStep:
    index: int
    node_id: int | None  # the node the action led to (None for the closing terminate)
    screen: ScreenRecord  # the screen the action was taken on
    action: Action  # device pixels (the formats write its mobile_use arguments, to_args)
    description: str
    thought: str
    element: dict[str, Any] | None  # the UI element hit, where known
    closing: bool = False  # the terminate(success) added on the screen the judge found successful
    wrong: tuple[Branch, ...] = ()


@dataclass(frozen=True)
class Trajectory:
    id: str
    tree_id: str
    node_id: int
    source: str
    intent: str
    app: str | None
    task_id: str | None
    template: str | None
    task_length: int | None
    path: tuple[int, ...]
    steps: tuple[TrajectoryStep, ...]
    final: ScreenRecord
    split: str
    # a recycled trajectory's origin: the tree and node its path comes from, the intent the tree
    # was mined for, its task and template (its own task_id, template and task_length are None:
    # it is another task than the tree's)
    recycled_from: dict[str, Any] | None = None
    success: bool = True  # the JudgeAgent judged its last screen a success (mined) or the recycler verified it


    @property
    def width(self) -> int:
        """The screen width of the trajectory (its first step's, else its final screen's)."""
        return self.steps[0].screen.width if self.steps else self.final.width

    @property
    def height(self) -> int:
        """The screen height of the trajectory (its first step's, else its final screen's)."""
        return self.steps[0].screen.height if self.steps else self.final.height

    @property
    def actions(self) -> list[TrajectoryStep]:
        """The executed steps (without the closing terminate)."""
        return [s for s in self.steps if not s.closing]


__all__ = ["Branch", "ScreenRecord", "Trajectory", "TrajectoryStep"]
