"""Writing one export: files in a temporary directory beside the output, renamed into place
only when everything is written.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterable, Sequence

import orjson

from dataset.model import ScreenRecord, Trajectory
from dataset.options import DEFAULT_SPLIT_NAME, ExportError, ExportOptions
from m2store import Store


class DatasetWriter:
    """Files of one export, in a temporary directory until :meth:`commit`."""

    def __init__(self, store: Store, out: Path, *, link: bool = False, force: bool = False):
        self.store, self.out, self.link, self.force = store, Path(out), link, force
        if self.out.exists() and not self.out.is_dir():
            raise ExportError(f"{self.out} is a file; give a directory to export into")
        if self.out.exists() and any(self.out.iterdir()) and not force:
            raise ExportError(f"{self.out} already exists and is not empty; choose a new directory or pass --force "
                              "to replace it")
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.tmp-", dir=self.out.parent))
        self._written: dict[str, str] = {}
        self.files: list[str] = []
        self.empty: list[str] = []  # files of empty splits, not written
        self.notes: dict[str, Any] = {}  # what a format says of its export (the manifest and the card show it)
        self.left_out: set[str] = set()  # trajectories a format could not express (the card counts the rest)

    # blobs under their sha256 names: identical across exports, shared by steps
    def blob(self, digest: str, folder: str, ext: str) -> str:
        """Copy (or hard-link) blob ``digest`` into ``folder`` once; its path relative to the export."""
        rel = f"{folder}/{digest}.{ext}"
        if rel in self._written:
            return rel
        target = self.tmp / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        data = self.store.get_blob(digest)  # verified against its sha256
        if self.link:
            try:
                os.link(self.store.blobs.path(digest), target)
            except OSError:
                target.write_bytes(data)
        else:
            target.write_bytes(data)
        self._written[rel] = rel
        return rel

    def screenshot(self, screen: ScreenRecord) -> str:
        """The export path of a screen's screenshot (written once)."""
        ext = "jpg" if screen.image_format in ("jpeg", "jpg") else screen.image_format
        return self.blob(screen.screenshot, "images", ext)

    def ui(self, screen: ScreenRecord) -> str | None:
        """The export path of a screen's UI dump (None without one)."""
        return self.blob(screen.ui, "ui", "xml") if screen.ui else None

    def abspath(self, rel: str) -> Path:
        """Where a file written so far lies now (before commit: inside the temporary directory)."""
        return self.tmp / rel

    def jsonl(self, name: str, records: Iterable[dict[str, Any]]) -> int:
        """Write ``records`` as JSON lines to ``name`` (left out when there are none); how many were written."""
        n = 0
        path = self.tmp / name
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", encoding="utf-8", newline="\n") as f:
            for r in records:
                f.write(dumps(r) + "\n")
                n += 1
        if n == 0:  # an empty JSON-lines file breaks datasets.load_dataset: leave it out
            path.unlink()
            self.empty.append(name)
            return 0
        self.files.append(name)
        return n

    def images(self) -> int:
        """How many screenshots the export holds so far."""
        return sum(1 for rel in self._written if rel.startswith("images/"))

    def text(self, name: str, text: str) -> None:
        """A text file (the dataset card)."""
        (self.tmp / name).write_text(text, encoding="utf-8", newline="\n")
        self.files.append(name)

    def json(self, name: str, obj: Any) -> None:
        """Write ``obj`` as indented JSON to ``name`` in the export."""
        path = self.tmp / name
        path.write_text(json.dumps(obj, ensure_ascii=False, indent=2, sort_keys=False) + "\n", encoding="utf-8")
        self.files.append(name)

    def commit(self) -> None:
        """Sync every file, then swap the finished export into place (the old one removed)."""
        for f in self.tmp.rglob("*"):
            if f.is_file():
                with open(f, "rb") as fh:
                    os.fsync(fh.fileno())
        old = None
        if self.out.exists():
            old = self.out.with_name(f".{self.out.name}.old-{os.getpid()}")
            os.replace(self.out, old)
        os.replace(self.tmp, self.out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def abort(self) -> None:
        """Remove the unfinished export."""
        shutil.rmtree(self.tmp, ignore_errors=True)


def dumps(obj: Any) -> str:
    """One JSON line (UTF-8 text as is, keys in insertion order: deterministic)."""
    return orjson.dumps(obj).decode("utf-8")




def by_split(trajs: Sequence[Trajectory], opts: ExportOptions) -> dict[str, list[Trajectory]]:
    """Trajectories by split, every named split present (an empty split still gets its file)."""
    names = opts.split.names if opts.split else (DEFAULT_SPLIT_NAME,)
    out: dict[str, list[Trajectory]] = {n: [] for n in names}
    for t in trajs:
        out[t.split].append(t)
    return out


__all__ = ["DatasetWriter", "by_split", "dumps"]
