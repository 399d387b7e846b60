"""Projection tables refreshed incrementally, and the check that SQL agrees with the fold.

``proj_trees`` / ``proj_nodes`` hold the tree reducer's state, ``proj_candidates`` /
``proj_judgments`` the rows its events add beside it (:func:`m2store.reducer.rows`), and
the SQL views users query (``trees``, ``nodes``, ``edges``, ``trajectories``, migration 005;
``candidates``, ``judgments``, migration 006) read them: no view interprets a payload.
:func:`refresh` reads the events after the stored checkpoint, folds them onto the stored
state of each touched tree (the same :func:`m2store.reducer.apply` the miner uses),
rewrites only the rows of nodes those events touched, appends the events' rows, and moves
the checkpoint — all in one transaction; then each registered catalog with a projection of its
own (intent recycling's) catches up the same way.  Readers refresh before they query
(``m2`` read commands, the viewer's snapshots, exports).

:func:`verify` folds each tree from the log and compares the result with the projection
tables, the views over them, and an oracle: the same facts computed in SQL straight from
the events' payloads (:mod:`m2store.oracle`, the views of migration 002 kept as a test;
Q is the reducer's alone, the oracle checks N and the rewards); it also checks the
stream's invariants.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any, Iterable

import pyarrow as pa

from m2core.actions import action_from_json
from m2store.catalog import catalog_of, catalogs, shallow
from m2store.oracle import NODE_FACTS, ORACLE_CANDIDATES, ORACLE_JUDGMENTS, ORACLE_NODES, ORACLE_TREES
from m2store.reducer import ROW_TABLES, ROW_TYPES, InvalidStream, Node, TreeState, apply, rows, without_gc
from m2store.replay import frames
from m2store.store import Store

CHECKPOINT = "trees"
_warned: set[str] = set()  # event types without a catalog, warned about once per process

_TREE_COLS = (
    "tree_id", "version", "last_seq", "intent", "task", "config", "agents", "environment", "seed",
    "run_id", "finished", "outcome", "final_best_path", "iterations", "model_calls", "tokens",
    "env_steps", "env_failures", "rollouts", "error", "started_at", "finished_at",
)
_JSON_TREE = {"task", "config", "agents", "environment"}
_NULLABLE_JSON_TREE = {"error"}  # tree_errored (migration 004): NULL while the tree has no error
_NODE_COLS = (
    "node_id", "parent_id", "depth", "action", "description", "rank", "prior", "candidate",
    "children", "expanded", "ok", "observation", "snapshot", "status", "reward", "q", "n", "proposed",
    "valid_proposed", "error", "created_seq", "rounds",
)
_JSON_NODE = {"action", "observation"}

_TREE_SCHEMA = pa.schema([
    ("tree_id", pa.string()), ("version", pa.int32()), ("last_seq", pa.int64()), ("intent", pa.string()),
    ("task", pa.string()), ("config", pa.string()), ("agents", pa.string()), ("environment", pa.string()),
    ("seed", pa.int64()), ("run_id", pa.string()), ("finished", pa.bool_()), ("outcome", pa.string()),
    ("final_best_path", pa.list_(pa.int32())), ("iterations", pa.int32()), ("model_calls", pa.int64()),
    ("tokens", pa.int64()), ("env_steps", pa.int64()), ("env_failures", pa.int32()), ("rollouts", pa.int32()),
    ("error", pa.string()), ("started_at", pa.timestamp("us", tz="UTC")),
    ("finished_at", pa.timestamp("us", tz="UTC")),
])
_NODE_SCHEMA = pa.schema([
    ("tree_id", pa.string()), ("node_id", pa.int32()), ("parent_id", pa.int32()), ("depth", pa.int32()),
    ("action", pa.string()), ("description", pa.string()), ("rank", pa.int32()), ("prior", pa.float64()),
    ("candidate", pa.int32()), ("children", pa.list_(pa.int32())), ("expanded", pa.bool_()), ("ok", pa.bool_()),
    ("observation", pa.string()), ("snapshot", pa.string()), ("status", pa.string()), ("reward", pa.float64()),
    ("q", pa.float64()),
    ("n", pa.int32()), ("proposed", pa.int32()), ("valid_proposed", pa.int32()), ("error", pa.string()),
    ("created_seq", pa.int64()), ("rounds", pa.int32()),
])
# the tables of rows the tree's events add beside the state (m2store.reducer.rows), in order
_ROW_SCHEMAS = {
    "proj_candidates": pa.schema([
        ("tree_id", pa.string()), ("node_id", pa.int32()), ("candidate", pa.int32()), ("backend", pa.string()),
        ("raw", pa.string()), ("action", pa.string()), ("valid", pa.bool_()), ("error", pa.string()),
        ("description", pa.string()), ("thought", pa.string()), ("seq", pa.int64()),
    ]),
    "proj_judgments": pa.schema([
        ("tree_id", pa.string()), ("node_id", pa.int32()), ("status", pa.string()), ("reward", pa.float64()),
        ("rationale", pa.string()), ("outcome_backend", pa.string()), ("logit_valid", pa.float64()),
        ("logit_invalid", pa.float64()), ("process_reward", pa.float64()), ("seq", pa.int64()),
    ]),
}
_JSON_ROWS = {"action"}
assert all(tuple(_ROW_SCHEMAS[t].names) == cols for t, cols in ROW_TABLES.items())


def checkpoint(store: Store) -> int:
    """The seq of the last event the projection tables include (0: never built)."""
    row = store.con.execute(
        "SELECT last_seq FROM projection_checkpoints WHERE name = ?", [CHECKPOINT]
    ).fetchall()
    return row[0][0] if row else 0


def load_state(store: Store, tree_id: str) -> TreeState | None:
    """A tree's state as the projection tables hold it (None if not projected yet)."""
    row = store.con.execute(
        f"SELECT {', '.join(_TREE_COLS)} FROM proj_trees WHERE tree_id = ?", [tree_id]
    ).fetchall()
    if not row:
        return None
    values = dict(zip(_TREE_COLS, row[0]))
    for k in _JSON_TREE:
        values[k] = json.loads(values[k]) if values[k] is not None else {}
    for k in _NULLABLE_JSON_TREE:
        values[k] = json.loads(values[k]) if values[k] is not None else None
    state = TreeState(**values)
    state.final_best_path = list(values["final_best_path"]) if values["final_best_path"] is not None else None
    for r in store.con.execute(
        f"SELECT {', '.join(_NODE_COLS)} FROM proj_nodes WHERE tree_id = ? ORDER BY node_id", [tree_id]
    ).fetchall():
        v = dict(zip(_NODE_COLS, r))
        for k in _JSON_NODE:
            v[k] = json.loads(v[k]) if v[k] is not None else None
        if v["action"] is not None:
            v["action"] = action_from_json(v["action"])
        v["children"] = list(v["children"] or [])
        state.nodes[v["node_id"]] = Node(**v)
    state.successes = [i for i, n in state.nodes.items() if n.status == "success"]
    return state


@dataclass
class RefreshResult:
    events: int = 0
    trees: int = 0
    nodes_written: int = 0
    last_seq: int = 0


def refresh(store: Store, batch: int = 50_000) -> RefreshResult:
    """Bring ``proj_trees`` / ``proj_nodes`` up to the end of the log."""
    result = RefreshResult(last_seq=checkpoint(store))
    cache: dict[str, TreeState] = store.projection_cache
    while True:
        new = store.events_since(result.last_seq, limit=batch)
        if new:
            _project(store, new, cache, result)
        if len(new) < batch:  # the end of the log (no query more to find it empty)
            for cat in catalogs().values():
                if cat.projection is not None:
                    cat.projection(store)
            store.projected_seq = result.last_seq
            return result


def _project(store: Store, new: list[Any], cache: dict[str, TreeState], result: RefreshResult) -> None:
    """Fold one batch of the log onto the projection tables, in one transaction with the
    checkpoint that passes it."""
    states: dict[str, TreeState] = {}
    touched: dict[str, set[int]] = {}
    skip: set[str] = set()
    added: dict[str, list[dict[str, Any]]] = {t: [] for t in ROW_TABLES}
    projected: dict[str, int] = {}  # tree -> its highest node id already in proj_nodes
    with without_gc():
        _fold_new(store, new, cache, states, touched, skip, added, projected)
    tree_rows, node_rows, new_node_rows = [], [], []
    for sid, state in states.items():
        tree_rows.append(_tree_row(state))
        last = projected[sid]
        for i in sorted(touched[sid]):  # node ids only grow: a higher one has no row yet
            (node_rows if i <= last else new_node_rows).append(_node_row(sid, state.nodes[i]))
    con = store.con
    con.execute("BEGIN TRANSACTION")
    try:
        if states:
            con.register("_m2_trees", pa.Table.from_pylist(tree_rows, _TREE_SCHEMA))
            con.register("_m2_nodes", pa.Table.from_pylist(node_rows, _NODE_SCHEMA))
            con.register("_m2_new_nodes", pa.Table.from_pylist(new_node_rows, _NODE_SCHEMA))
            # rows keyed by their primary key: replaced in place, no scan for deletes (a tree's
            # few rows are deleted and written again: a fifth less than DuckDB's replace)
            con.execute("DELETE FROM proj_trees WHERE tree_id IN (SELECT tree_id FROM _m2_trees)")
            con.execute(f"INSERT INTO proj_trees ({', '.join(_TREE_COLS)}) "
                        f"SELECT {_casts(_TREE_COLS, _JSON_TREE | _NULLABLE_JSON_TREE)} FROM _m2_trees")
            if node_rows:
                con.execute(f"INSERT OR REPLACE INTO proj_nodes SELECT tree_id, {_casts(_NODE_COLS, _JSON_NODE)} "
                            "FROM _m2_nodes")
            if new_node_rows:  # a plain insert: a third of the replace's cost
                con.execute(f"INSERT INTO proj_nodes SELECT tree_id, {_casts(_NODE_COLS, _JSON_NODE)} "
                            "FROM _m2_new_nodes")
        for table, table_rows in added.items():
            if table_rows:  # appended once: the checkpoint below passes their events
                con.register("_m2_rows", pa.Table.from_pylist(table_rows, _ROW_SCHEMAS[table]))
                con.execute(f"INSERT INTO {table} SELECT {_casts(ROW_TABLES[table], _JSON_ROWS)} FROM _m2_rows")
                con.unregister("_m2_rows")
        moved = [new[-1].seq, datetime.now(timezone.utc), CHECKPOINT]
        # an update where the row exists (every refresh but the first): cheaper than a replace
        if not con.execute("UPDATE projection_checkpoints SET last_seq = ?, updated_at = ? WHERE name = ?",
                           moved).fetchall()[0][0]:
            con.execute("INSERT INTO projection_checkpoints (last_seq, updated_at, name) VALUES (?, ?, ?)", moved)
        con.execute("COMMIT")
    except BaseException:
        con.execute("ROLLBACK")
        cache.clear()
        raise
    finally:
        for name in ("_m2_trees", "_m2_nodes", "_m2_new_nodes", "_m2_rows"):
            try:
                con.unregister(name)
            except Exception:
                pass
    cache.update(states)
    result.events += len(new)
    result.trees += len(states)
    result.nodes_written += len(node_rows) + len(new_node_rows)
    result.last_seq = new[-1].seq


def _fold_new(store: Store, new: list[Any], cache: dict[str, TreeState], states: dict[str, TreeState],
              touched: dict[str, set[int]], skip: set[str], added: dict[str, list[dict[str, Any]]],
              projected: dict[str, int]) -> None:
    """Fold a batch of the log onto the stored (or cached) state of each tree it touches,
    and collect the rows its events add beside the state (``added``, by table) and, per
    tree, the highest node id its projection held before (``projected``)."""
    for ev in new:
        sid = ev.stream_id
        if catalog_of(ev.type) is None and ev.type not in _warned:
            _warned.add(ev.type)
            warnings.warn(f"events of type {ev.type!r} belong to no catalog registered in this process, so "
                          "the views over their projection may lag the log; import the package that owns "
                          "them (recycler, trainer) before reading the store", stacklevel=2)
        if sid in skip:
            continue
        state = states.get(sid)
        if state is None:
            cached = cache.get(sid)
            state = cached if cached is not None and cached.last_seq == _tree_seq(store, sid, cached) else None
            if state is None and ev.version != 1:  # a stream's first event: nothing is projected yet
                state = load_state(store, sid)
            if state is None:
                if ev.type != "tree_started":
                    skip.add(sid)
                    continue  # not a tree stream (e.g. the training loop's)
                state = TreeState(sid)
            states[sid] = state
            touched[sid] = set()
            projected[sid] = max(state.nodes, default=-1)
        if ev.type in ROW_TYPES:  # parsed once, for the reducer and the rows
            event = shallow(ev)
            apply(state, ev, event)
            for table, row in rows(event, sid, ev.seq):
                added[table].append(row)
        else:
            apply(state, ev)
        touched[sid].update(state.last_touched)


def _tree_seq(store: Store, sid: str, cached: TreeState) -> int:
    # the cache is only valid if no one else refreshed this tree meanwhile
    row = store.con.execute("SELECT last_seq FROM proj_trees WHERE tree_id = ?", [sid]).fetchall()
    return row[0][0] if row else -1


def _casts(cols: Iterable[str], json_cols: set[str]) -> str:
    return ", ".join(f"CAST({c} AS JSON)" if c in json_cols else c for c in cols)


def _tree_row(s: TreeState) -> dict[str, Any]:
    row = {c: getattr(s, c) for c in _TREE_COLS}
    for k in _JSON_TREE:
        row[k] = json.dumps(row[k])
    for k in _NULLABLE_JSON_TREE:
        row[k] = None if row[k] is None else json.dumps(row[k])
    return row


def _node_row(tree_id: str, n: Node) -> dict[str, Any]:
    row = {c: getattr(n, c) for c in _NODE_COLS}
    row["tree_id"] = tree_id
    if n.action is not None:
        row["action"] = n.action.to_args()  # the JSON the event's payload holds
    for k in _JSON_NODE:
        row[k] = None if row[k] is None else json.dumps(row[k])
    return row


# view -> (its oracle, its columns): the rows of both must be the same
_ROW_ORACLES = {"candidates": (ORACLE_CANDIDATES, ROW_TABLES["proj_candidates"]),
                "judgments": (ORACLE_JUDGMENTS, ROW_TABLES["proj_judgments"])}


# -- verification -------------------------------------------------------------
@dataclass
class VerifyReport:
    trees: int = 0
    events: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when the verification found no problem."""
        return not self.problems


def fold_checked(events: list[Any], tree_id: str, problems: list[str]) -> TreeState | None:
    """Fold a stream while checking the invariants after every event."""
    state = TreeState(tree_id)
    last_n: dict[int, int] = {}
    for ev in events:
        try:
            apply(state, ev)
        except InvalidStream as err:
            problems.append(f"{tree_id} v{ev.version} (seq {ev.seq}): {err}")
            return None
        for nid in state.last_touched:
            node = state.nodes[nid]
            if node.parent_id is not None and node.parent_id not in state.nodes:
                problems.append(f"{tree_id} node {nid}: parent {node.parent_id} does not exist")
            if not (0.0 <= node.q <= 1.0) or math.isnan(node.q):
                problems.append(f"{tree_id} node {nid}: Q = {node.q} is outside [0, 1] at seq {ev.seq}")
            if node.n < last_n.get(nid, 0):
                problems.append(f"{tree_id} node {nid}: N decreased at seq {ev.seq}")
            last_n[nid] = node.n
    return state


def _close(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        if a is None or b is None:
            return a is b
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def _node_facts(n: Node) -> dict[str, Any]:
    return {
        "parent_id": n.parent_id, "depth": n.depth, "action": None if n.action is None else n.action.to_args(),
        "rank": n.rank,
        "prior": n.prior, "expanded": n.expanded, "status": n.status, "reward": n.reward,
        "q": n.q, "n": n.n, "observation": n.observation,
    }


def _compare(tree_id: str, where: str, fold_nodes: dict[int, dict], sql_nodes: dict[int, dict],
             problems: list[str]) -> None:
    if set(fold_nodes) != set(sql_nodes):
        missing = sorted(set(fold_nodes) ^ set(sql_nodes))[:5]
        problems.append(f"{tree_id}: {where} and the fold disagree on which nodes exist (e.g. {missing})")
        return
    for nid, facts in fold_nodes.items():
        other = sql_nodes[nid]
        for k, v in facts.items():
            if not _close(v, other[k]):
                problems.append(f"{tree_id} node {nid}: {k} is {other[k]!r} in {where} but {v!r} in the fold")
                return


def _sql_nodes(store: Store, relation: str, tree_id: str, facts: tuple[str, ...] = (*NODE_FACTS, "q")
               ) -> dict[int, dict]:
    cols = ["node_id", *facts]
    out = {}
    for r in store.con.execute(
        f"SELECT {', '.join(cols)} FROM {relation} WHERE tree_id = ?", [tree_id]
    ).fetchall():
        d = dict(zip(cols, r))
        for k in ("action", "observation"):
            d[k] = json.loads(d[k]) if d[k] is not None else None
        d["prior"] = float(d["prior"]) if d["prior"] is not None else None
        out[d.pop("node_id")] = d
    return out


def verify(store: Store, tree_ids: list[str] | None = None) -> VerifyReport:
    """Fold every tree (or the given ones) and compare with the SQL views and projections."""
    if not store.read_only:
        refresh(store)
    report = VerifyReport()
    ids = tree_ids if tree_ids is not None else store.tree_ids()
    for tid in ids:
        events = store.events(tid)
        report.trees += 1
        report.events += len(events)
        versions = [e.version for e in events]
        if versions != list(range(1, len(events) + 1)):
            report.problems.append(f"{tid}: versions are not contiguous from 1")
            continue
        state = fold_checked(events, tid, report.problems)
        if state is None:
            continue
        facts = {i: _node_facts(n) for i, n in state.nodes.items()}
        # the oracle computes no Q (the reducer's alone): it checks N and the rewards Q is made of
        _compare(tid, "the payload oracle", {i: {k: f[k] for k in NODE_FACTS} for i, f in facts.items()},
                 _sql_nodes(store, f"({ORACLE_NODES})", tid, NODE_FACTS), report.problems)
        _compare(tid, "proj_nodes", facts, _sql_nodes(store, "proj_nodes", tid), report.problems)
        _compare(tid, "the nodes view", facts, _sql_nodes(store, "nodes", tid), report.problems)
        _compare_state(tid, state, load_state(store, tid), report.problems)
        _compare_replay(tid, state, frames(store, tid), report.problems)
        want = (state.version, state.iterations, len(state.nodes), state.outcome)
        for where in ("trees", f"({ORACLE_TREES})"):
            row = store.con.execute(
                f"SELECT version, iterations, nodes, outcome FROM {where} WHERE tree_id = ?", [tid]
            ).fetchall()
            row = row[0] if row else None
            if row != want:
                name = "the trees view" if where == "trees" else "the payload oracle"
                report.problems.append(
                    f"{tid}: {name} says (version, iterations, nodes, outcome) = {row}, the fold {want}")
        for view in _ROW_ORACLES:
            _compare_rows(store, tid, view, report.problems)
        paths = store.con.execute(
            "SELECT node_id, path FROM trajectories WHERE tree_id = ? AND source = 'mined'", [tid]
        ).fetchall()
        for nid, path in paths:
            if list(path) != state.path_to(nid):
                report.problems.append(f"{tid}: trajectory to node {nid} is {path}, the fold says {state.path_to(nid)}")
                break
        expected = sum(1 for n in state.nodes.values() if n.node_id != 0 and _reachable(state, n))
        if len(paths) != expected:
            report.problems.append(f"{tid}: {len(paths)} trajectories, the fold has {expected} expanded paths")
        for cat in catalogs().values():
            if cat.verify is not None:
                cat.verify(store, tid, events, report.problems)
    return report


def _compare_rows(store: Store, tid: str, view: str, problems: list[str]) -> None:
    """A view over rows the refresh appended (``candidates``, ``judgments``) against its
    payload oracle: the same rows, in the same order, value for value."""
    oracle, cols = _ROW_ORACLES[view]
    order = "seq, candidate" if "candidate" in cols else "seq"
    got, want = (store.con.execute(f"SELECT {', '.join(cols)} FROM {rel} WHERE tree_id = ? ORDER BY {order}",
                                   [tid]).fetchall() for rel in (view, f"({oracle})"))
    if len(got) != len(want):
        problems.append(f"{tid}: the {view} view has {len(got)} rows, the payload oracle {len(want)}")
        return
    for a, b in zip(got, want):
        for col, x, y in zip(cols, a, b):
            if col in _JSON_ROWS:
                x, y = (None if v is None else json.loads(v) for v in (x, y))
            if not _close(x, y):
                problems.append(f"{tid} seq {a[-1]}: {col} is {x!r} in the {view} view but {y!r} in the payload oracle")
                return


_NOT_COMPARED = {"nodes", "successes", "last_touched"}


def _compare_state(tid: str, fold: TreeState, projected: TreeState | None, problems: list[str]) -> None:
    """The whole state the projection tables hold (what the viewer loads) against the fold."""
    if projected is None:
        problems.append(f"{tid}: the projection tables do not hold the tree")
        return
    for f in dataclasses.fields(TreeState):
        if f.name not in _NOT_COMPARED and not _close(getattr(fold, f.name), getattr(projected, f.name)):
            problems.append(f"{tid}: {f.name} is {getattr(projected, f.name)!r} in proj_trees but "
                            f"{getattr(fold, f.name)!r} in the fold")
    if set(fold.successes) != set(projected.successes):
        problems.append(f"{tid}: proj_nodes has successes {projected.successes}, the fold {fold.successes}")
    if set(fold.nodes) != set(projected.nodes):
        problems.append(f"{tid}: proj_nodes and the fold disagree on which nodes exist")
        return
    for nid, node in fold.nodes.items():
        other = projected.nodes[nid]
        for f in dataclasses.fields(Node):
            if not _close(getattr(node, f.name), getattr(other, f.name)):
                problems.append(f"{tid} node {nid}: {f.name} is {getattr(other, f.name)!r} in proj_nodes but "
                                f"{getattr(node, f.name)!r} in the fold")
                return


def _compare_replay(tid: str, fold: TreeState, timeline: Iterable[Any], problems: list[str]) -> None:
    """Replay's timeline (``m2 replay``) ends where the fold does: each node's last frame
    holds its final status, Q and N; the last frame the node count and the best path."""
    last: dict[int, dict[str, Any]] = {}
    final = None
    for final in timeline:
        for view in final.touched:
            last[view["node"]] = view
    if final is None:
        problems.append(f"{tid}: replay has no frames")
        return
    if (final.version, final.nodes, list(final.best_path)) != (fold.version, len(fold.nodes), fold.best_path()):
        problems.append(f"{tid}: replay ends at (version, nodes, best path) "
                        f"{(final.version, final.nodes, list(final.best_path))}, the fold at "
                        f"{(fold.version, len(fold.nodes), fold.best_path())}")
    for nid, view in last.items():
        node = fold.nodes.get(nid)
        if node is None or (view["status"], view["n"]) != (node.status, node.n) or \
                not math.isclose(view["q"], round(node.q, 6), abs_tol=1e-9):
            problems.append(f"{tid} node {nid}: replay's last frame says {view}, the fold "
                            f"{None if node is None else (node.status, round(node.q, 6), node.n)}")
            return


def _reachable(state: TreeState, node: Node) -> bool:
    """A node is a trajectory end if it and all its ancestors were executed."""
    cur: Node | None = node
    while cur is not None:
        if not cur.expanded:
            return False
        cur = state.nodes[cur.parent_id] if cur.parent_id is not None else None
    return True


Store.catch_up = refresh

__all__ = ["ORACLE_CANDIDATES", "ORACLE_JUDGMENTS", "ORACLE_NODES", "ORACLE_TREES", "RefreshResult", "VerifyReport",
           "checkpoint", "fold_checked", "load_state", "refresh", "verify"]
