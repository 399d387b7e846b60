"""m2store: the event log (DuckDB), blobs, the one reducer and the projections.

It imports nothing from miner, recycler or trainer at import time; event types defined
outside (intent recycling's) get their meaning through ``reducer.on`` and are loaded by
name when first folded (``reducer.PLUGINS``), so every process folds a stream alike.
Public surface::

    from m2store import Store, fold, apply, TreeState
    from m2store.events import TreeStarted, NodeSelected, ...
"""

from m2store.errors import (
    BlobCorrupt,
    BlobMissing,
    ConcurrencyConflict,
    InvalidEvent,
    SchemaOutdated,
    SchemaTooNew,
    StoreCorrupt,
    StoreError,
    StoreLocked,
    StoreNotFound,
    UnknownTree,
)
from m2store.events import CATALOG, Event, RecordedEvent
from m2store.reducer import InvalidStream, Node, TreeState, apply, fold
from m2store.store import AppendResult, Store, new_tree_id

__all__ = [
    "AppendResult",
    "BlobCorrupt",
    "BlobMissing",
    "CATALOG",
    "ConcurrencyConflict",
    "Event",
    "InvalidEvent",
    "InvalidStream",
    "Node",
    "RecordedEvent",
    "SchemaOutdated",
    "SchemaTooNew",
    "Store",
    "StoreCorrupt",
    "StoreError",
    "StoreLocked",
    "StoreNotFound",
    "TreeState",
    "UnknownTree",
    "apply",
    "fold",
    "new_tree_id",
]
