"""Datasets out of the log: the dataset model (:mod:`~dataset.model`), reading the log into
it (:mod:`~dataset.from_log`), what an export selects (:mod:`~dataset.options`), writing
files atomically (:mod:`~dataset.writer`), the formats (:mod:`~dataset.formats`) and
``m2 export`` itself (:func:`dataset.export.export`, not re-exported here: the name is the module's).
(Singular ``dataset``: a top-level ``datasets`` would hide Hugging Face's ``datasets``, which training imports.)"""

from __future__ import annotations

from dataset.from_log import REJECT_BELOW, element_hit, read_trajectories
from dataset.model import Branch, ScreenRecord, Trajectory, TrajectoryStep
from dataset.options import ExportError, ExportOptions, Split

__all__ = ["Branch", "ExportError", "ExportOptions", "REJECT_BELOW", "ScreenRecord", "Split",
           "Trajectory", "TrajectoryStep", "element_hit", "read_trajectories"]
