"""The store's errors.  Every one a user can cause is a :class:`StoreError` whose message is
one line that says what is wrong and what to do (an :class:`m2core.errors.M2Error`); the CLI
prints it and exits non-zero.

    StoreError
    ├── StoreNotFound        no store at the path
    ├── StoreLocked          another process is writing to the store
    ├── StoreCorrupt         not a DuckDB file, or a damaged one
    ├── SchemaTooNew         the store was written by a newer m2
    ├── SchemaOutdated       a read-only open found migrations not yet applied
    ├── ConcurrencyConflict  an append's expected version is stale (nothing written)
    ├── InvalidEvent         a payload failed validation (nothing written)
    ├── BlobMissing          a blob an event refers to is not in the store
    ├── BlobCorrupt          a blob's content does not match its sha256
    ├── UnknownTree          no tree with that id
    └── StoreFull            the store's file system has no space for a write (nothing half-written)
"""

from __future__ import annotations

import errno
import shutil
from pathlib import Path

from m2core.errors import StoreError  # the kind; m2core.errors draws the whole hierarchy


class StoreNotFound(StoreError):
    pass


class StoreLocked(StoreError):
    def __init__(self, message: str, pid: int | None = None) -> None:
        super().__init__(message)
        self.pid = pid


class StoreCorrupt(StoreError):
    pass


class SchemaTooNew(StoreError):
    pass


class SchemaOutdated(StoreError):
    pass


class ConcurrencyConflict(StoreError):
    def __init__(self, stream_id: str, expected: int, actual: int) -> None:
        super().__init__(
            f"stream {stream_id!r} is at version {actual}, not the expected {expected}: "
            "another writer appended first; fold the stream again and retry"
        )
        self.stream_id, self.expected, self.actual = stream_id, expected, actual


class InvalidEvent(StoreError):
    pass


class BlobMissing(StoreError):
    pass


class BlobCorrupt(StoreError):
    pass


class UnknownTree(StoreError):
    pass


class StoreFull(StoreError):
    """The file system under the store (or under the snapshot a reader copies) is full."""

    def __init__(self, where: str | Path, needed: int | None = None, what: str = "the next write") -> None:
        self.where, self.needed = Path(where), needed
        free = _free(self.where)
        need = f"{what} needs about {_size(needed)} more" if needed else f"{what} could not be written"
        super().__init__(f"disk full: {self.where} has {_size(free)} free and {need}; nothing was half-written "
                         "and every committed iteration is kept — free some space, then m2 mine --resume continues")


def is_disk_full(err: BaseException | None) -> bool:
    """Whether ``err`` (or an error it was raised from or during) says the disk is full: an
    ``OSError`` with ENOSPC or EDQUOT, or DuckDB's "No space left on device"."""
    seen = 0
    while err is not None and seen < 10:
        if isinstance(err, StoreFull):
            return True
        if isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if "No space left on device" in str(err) or "Disk quota exceeded" in str(err):
            return True
        err, seen = err.__cause__ or err.__context__, seen + 1
    return False


def _free(where: Path) -> int | None:
    for p in (where, *where.parents):
        try:
            return shutil.disk_usage(p).free
        except OSError:
            continue
    return None


def _size(n: int | None) -> str:
    if n is None:
        return "an unknown amount"
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} GiB"
