"""The store's errors.  Every one a user can cause is a :class:`StoreError` whose message is
one line that says what is wrong and what to do (an :class:`m2core.errors.M2Error`); the CLI prints it and exits non-zero.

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
    └── UnknownTree          no tree with that id
"""

from __future__ import annotations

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
