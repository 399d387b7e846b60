"""Content-addressed blobs (screenshots, UI dumps) in a directory beside the database.

A blob is named by the sha256 of its bytes (``blobs/ab/abcdef…``), written once
(temporary file, fsync, atomic rename), and verified on every read.  Blobs are written
before the events that refer to them are committed, so a crash can leave an unreferenced
blob but never an event pointing at a missing one.
"""

from __future__ import annotations

import hashlib
import os
import threading
import time
from pathlib import Path

from m2store.errors import BlobCorrupt, BlobMissing, StoreFull, is_disk_full


def sha256(data: bytes) -> str:
    """The sha256 hex digest of bytes: a blob's name."""
    return hashlib.sha256(data).hexdigest()


class BlobStore:
    def __init__(self, root: str | os.PathLike[str], durable: bool = True) -> None:
        self.root = Path(root)
        self.durable = durable
        self._known: set[str] = set()  # hashes this process has written or seen on disk
        self.seconds = 0.0  # time spent writing blobs (the miner's store-time accounting)

    def path(self, digest: str) -> Path:
        """A blob's file, ``<root>/<first 2 hex digits>/<digest>``; BlobMissing for a name not a sha256."""
        if len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
            raise BlobMissing(f"{digest!r} is not a sha256 blob name")
        return self.root / digest[:2] / digest

    def put(self, data: bytes) -> str:
        """Write bytes under their sha256 (atomically; fsynced when durable); the digest; StoreFull if the disk is."""
        started = time.perf_counter()
        digest = sha256(data)
        if digest in self._known:
            self.seconds += time.perf_counter() - started
            return digest
        target = self.path(digest)
        if not target.exists():
            # threads of one pool may write one blob at once: each its own temporary name
            tmp = target.with_name(f".{digest}.{os.getpid()}.{threading.get_ident()}.tmp")
            try:
                target.parent.mkdir(parents=True, exist_ok=True)
                with open(tmp, "wb") as f:
                    f.write(data)
                    if self.durable:
                        f.flush()
                        os.fsync(f.fileno())
            except OSError as err:
                tmp.unlink(missing_ok=True)  # nothing half-written stays
                if is_disk_full(err):
                    raise StoreFull(self.root, len(data), "a blob") from None
                raise
            os.replace(tmp, target)
            if self.durable:  # make the new name itself durable
                fd = os.open(target.parent, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
        self._known.add(digest)
        self.seconds += time.perf_counter() - started
        return digest

    def get(self, digest: str) -> bytes:
        """A blob's bytes, checked against its name; raises BlobMissing or BlobCorrupt."""
        target = self.path(digest)
        try:
            data = target.read_bytes()
        except FileNotFoundError:
            raise BlobMissing(
                f"blob {digest[:12]}… is missing from {self.root}; the store was copied "
                "without its blobs/ directory — copy it too"
            ) from None
        if sha256(data) != digest:
            raise BlobCorrupt(
                f"blob {digest[:12]}… at {target} does not match its sha256: the file was "
                "modified or damaged; restore it from a backup"
            )
        return data

    def exists(self, digest: str) -> bool:
        """Whether the blob's file is there (its content is not checked)."""
        return self.path(digest).exists()
