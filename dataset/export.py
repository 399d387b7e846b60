"""m2 export: the selected success trajectories of a store, written in one of the formats
(:mod:`dataset.formats`).

Writing (:func:`export`) goes to a temporary directory beside ``out`` that is renamed into
place only when everything is written: an error leaves nothing half-written.  Screenshots
and UI dumps are copied (or hard-linked, ``link=True``) from the blob store under their
sha256 names, so paths inside the dataset are relative and two exports of the same store
are byte-identical (records are ordered by tree id and node id; nothing time-dependent is
written).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from dataset import card, formats
from dataset.from_log import read_trajectories
from dataset.model import Trajectory
from dataset.options import ExportError, ExportOptions, Split
from dataset.writer import DatasetWriter
from m2store import Store

FORMAT_VERSION = 1


@dataclass
class ExportReport:
    format: str
    out: str
    trajectories: int
    records: dict[str, int] = field(default_factory=dict)  # file -> records
    files: list[str] = field(default_factory=list)
    last_seq: int = 0
    empty: list[str] = field(default_factory=list)  # files of empty splits (not written)

    def to_dict(self) -> dict[str, Any]:
        """The report's fields as a dict."""
        return dict(self.__dict__)


def export(store: Store, fmt: str, out: str | os.PathLike[str], opts: ExportOptions = ExportOptions(), *,
           quality: Callable[[list[Trajectory]], card.Quality | None] | None = None,
           cost: Callable[[list[str]], tuple[float, str] | None] | None = None) -> ExportReport:
    """Write the selected trajectories of ``store`` as ``fmt`` into the directory ``out``, with
    ``manifest.json`` and the dataset card ``README.md`` (:mod:`dataset.card`).  ``quality``
    measures the trajectories against ground truth and ``cost`` prices the trees they come
    from (amount, currency), for the card (the layers above this one know how; None: the card says so)."""
    if fmt not in formats.FORMATS:
        raise ExportError(f"unknown format {fmt!r}; choose one of {', '.join(formats.FORMATS)}")
    spec = formats.FORMATS[fmt]
    if opts.split_by not in ("tree", "trajectory"):
        raise ExportError(f"--split-by must be tree or trajectory, not {opts.split_by!r}")
    if opts.split is None and spec.default_split:
        opts = dataclasses.replace(opts, split=Split.parse(spec.default_split))
    trajs = read_trajectories(store, opts, branches=spec.branches)
    writer = DatasetWriter(store, Path(out), link=opts.link, force=opts.force)
    try:
        records = {name: n for name, n in spec.write(trajs, writer, opts).items() if n}
        held = [t for t in trajs if t.id not in writer.left_out]  # what the files hold
        tree_ids = sorted({t.tree_id for t in held})
        writer.text("README.md", card.render(fmt, held, records, writer.images(), store, opts,
                                             quality(held) if quality is not None and held else None,
                                             cost(tree_ids) if cost is not None and held else None,
                                             writer.notes))
        report = ExportReport(format=fmt, out=str(out), trajectories=len(trajs), records=records,
                              files=sorted(writer.files + ["manifest.json"]), last_seq=store.last_seq,
                              empty=sorted(writer.empty))
        writer.json("manifest.json", {
            "m2_export": FORMAT_VERSION, "format": fmt, "trajectories": len(trajs), "records": records,
            "empty": sorted(writer.empty),
            "store_last_seq": store.last_seq, "split": opts.split.spec() if opts.split else None,
            "split_by": opts.split_by, "seed": opts.seed, "include_recycled": opts.include_recycled,
            "trees": list(opts.trees), "apps": list(opts.apps), "since": opts.since, "terminate": opts.terminate,
            "min_pixels": opts.min_pixels, "max_pixels": opts.max_pixels, **writer.notes,
        })
        writer.commit()
    except BaseException:
        writer.abort()
        raise
    return report


__all__ = ["ExportReport", "FORMAT_VERSION", "export"]
