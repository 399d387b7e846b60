"""m2store: the event log (DuckDB), blobs, the streams' catalogs, and the projections.

It knows streams and events only, and imports nothing from miner, recycler or trainer.
Each stream kind has one catalog (:mod:`m2store.catalog`): its event classes and its one
reducer.  The tree's (:mod:`m2store.reducer`) and the run's (:mod:`m2store.runs`) are
registered here; the recycling and loop catalogs by the packages that own them
(``recycler``, ``trainer``) when they are imported.  Public surface::

    from m2store import Store, fold, apply, TreeState
    from m2store.events import TreeStarted, NodeSelected, ...
"""

from m2store import projections  # noqa: E402,F401  (installs Store.catch_up: the views stay current)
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
from m2store.runs import RunState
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
    "RunState",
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
