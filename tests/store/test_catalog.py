"""Streams' catalogs: typed events, one reducer per stream, views over the projections."""

from __future__ import annotations

import json
import random
import warnings
from typing import ClassVar

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from m2store import Store, readers, runs
from m2store import events as E
from m2store.catalog import Catalog, catalog_of, catalogs, register, shallow, typed
from m2store.events import RecordedEvent
from m2store.projections import ORACLE_CANDIDATES, ORACLE_JUDGMENTS, verify
from m2store.reducer import ROW_TABLES, TREE, TreeState, fold, rows
from m2store.replay import summarize
from m2store.synthetic import tree_batches


def _recorded(batches, stream="t"):
    out, seq = [], 1
    for b in batches:
        for ev in b:
            out.append(RecordedEvent(seq, ev.event_id, stream, seq, ev.TYPE, ev.payload()))
            seq += 1
    return out


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 40))
def test_a_recorded_event_is_built_into_the_object_validation_gives(seed, iterations):
    for rec in _recorded(tree_batches(random.Random(seed), iterations, finish=True)):
        built = typed(rec)
        assert type(built) is E.CATALOG[rec.type]
        assert built.model_dump(mode="json") == rec.typed().model_dump(mode="json") == rec.payload


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 30))
def test_a_shallow_event_reads_as_the_typed_one(seed, iterations):
    """What the fold of the log reads (catalog.shallow: nested parts as the payload holds
    them) says what the typed event says: the same summary, the same projected rows."""
    events = [ev for b in tree_batches(random.Random(seed), iterations, finish=True) for ev in b]
    for ev, rec in zip(events, _recorded([events])):
        flat = shallow(rec)
        assert type(flat) is type(ev)
        assert getattr(flat, "node_id", None) == getattr(ev, "node_id", None)
        assert summarize(RecordedEvent(*rec[:8], event=flat)) == summarize(rec) == readers.summary(ev)
        assert rows(flat, "t", rec.seq) == rows(typed(rec), "t", rec.seq) == rows(ev, "t", rec.seq)
        # the readers beside the reducer say the same of both: node details, what was spent
        assert readers.details(flat, rec) == readers.details(ev, rec) == readers.facts(rec)
        assert readers.spent(flat) == readers.spent(ev)


def test_a_payload_written_before_a_field_existed_gets_its_default():
    rec = RecordedEvent(1, "00000000-0000-0000-0000-000000000001", "t", 1, "node_selected",
                        {"node_id": 0, "path": [0]})  # no 'uct': an older payload
    assert typed(rec).uct == []


def test_every_stream_has_one_catalog_and_each_type_one_reducer():
    names = set(catalogs())
    assert {"tree", "run"} <= names
    assert catalog_of("children_created") is TREE and catalog_of("tree_assigned") is runs.RUN
    assert register(TREE) is TREE  # the same catalog again: nothing changes
    with pytest.raises(ValueError, match="already belongs"):
        register(Catalog("other", (E.NodeJudged,), TREE.reducer))


def test_the_tree_ignores_events_of_other_catalogs_in_its_stream():
    events = _recorded(tree_batches(random.Random(4), 12, finish=True))
    alone = fold(events, "t")
    foreign = RecordedEvent(len(events) + 1, "00000000-0000-0000-0000-0000000000ff", "t", len(events) + 1,
                            "some_other_packages_event", {"node_id": 1})
    state = fold(events + [foreign], "t")
    assert state.version == alone.version + 1 and state.last_touched == ()
    assert {i: (n.q, n.n, n.status) for i, n in state.nodes.items()} == \
        {i: (n.q, n.n, n.status) for i, n in alone.nodes.items()}


def test_the_live_fold_of_typed_events_equals_the_fold_of_the_log(tmp_path):
    from m2store.reducer import commit

    with Store.open(tmp_path / "s", durable=False) as store:
        live = TreeState("t-live")
        for batch in tree_batches(random.Random(9), 25, finish=True):
            res = store.append("t-live", live.version, batch)
            commit(live, res.first_seq, batch)
        logged = store.fold("t-live")
    for name in ("version", "iterations", "model_calls", "tokens", "env_steps", "outcome", "successes"):
        assert getattr(live, name) == getattr(logged, name)
    assert {i: (n.q, n.n, n.status, n.observation, n.action) for i, n in live.nodes.items()} == \
        {i: (n.q, n.n, n.status, n.observation, n.action) for i, n in logged.nodes.items()}


def test_the_views_read_the_projections_and_sql_catches_them_up(tmp_path):
    with Store.open(tmp_path / "s", durable=False) as store:
        v = 0
        batches = list(tree_batches(random.Random(2), 20, finish=True))
        for batch in batches[:10]:
            v = store.append("t-a", v, batch).version
        assert store.sql("SELECT nodes, version FROM trees")[1] == [(len(store.fold("t-a").nodes), v)]
        for batch in batches[10:]:
            v = store.append("t-a", v, batch).version
        state = store.fold("t-a")
        assert store.sql("SELECT nodes, version, outcome FROM trees")[1] == [(len(state.nodes), v, state.outcome)]
        # the views hold what the tables hold: damage a table and the view shows it
        store.con.execute("UPDATE proj_nodes SET q = 0.123 WHERE tree_id = 't-a' AND node_id = 0")
        assert store.sql("SELECT q FROM nodes WHERE node_id = 0")[1] == [(0.123,)]


@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 10_000), every=st.integers(1, 6))
@example(seed=1034, every=1)  # trees with no judgment
def test_the_candidates_and_judgments_views_equal_their_payload_oracles(seed, every, tmp_path_factory):
    """The rows the refresh appends (refreshing after every few batches, across trees) are
    the rows migration 002's payload SQL gives, value for value; verify compares both."""
    rng = random.Random(seed)
    with Store.open(tmp_path_factory.mktemp("s") / "s", durable=False) as store:
        streams = {t: iter(tree_batches(random.Random(seed + i), rng.randint(1, 10), k=rng.randint(1, 4),
                                        finish=rng.random() < 0.5)) for i, t in enumerate(("t-a", "t-b"))}
        versions = dict.fromkeys(streams, 0)
        n = 0
        while streams:
            t = rng.choice(sorted(streams))
            batch = next(streams[t], None)
            if batch is None:
                del streams[t]
                continue
            versions[t] = store.append(t, versions[t], batch).version
            n += 1
            if n % every == 0:
                store.sql("SELECT 1")  # a refresh, mid-way
        for view, oracle in (("candidates", ORACLE_CANDIDATES), ("judgments", ORACLE_JUDGMENTS)):
            cols = ", ".join(ROW_TABLES["proj_" + view])
            order = "seq, candidate" if view == "candidates" else "seq"
            got = store.sql(f"SELECT {cols} FROM {view} ORDER BY {order}")[1]
            want = store.con.execute(f"SELECT {cols} FROM ({oracle}) ORDER BY {order}").fetchall()
            if view == "candidates":  # JSON: the same value (DuckDB may format a number its own way)
                got, want = ([r[:5] + (json.loads(r[5]),) + r[6:] for r in rows] for rows in (got, want))
            assert got == want
            types = store.con.execute(f"SELECT column_name, column_type FROM (DESCRIBE {view})").fetchall()
            assert types == store.con.execute(f"SELECT column_name, column_type FROM (DESCRIBE ({oracle}))").fetchall()
        assert verify(store).ok
        # the views read the tables: damage one and verify names it (a draw may have judged
        # nothing, seed 1034 with every=1: then there is no row to damage)
        if store.con.execute("SELECT count(*) FROM proj_judgments").fetchall()[0][0]:
            store.con.execute("UPDATE proj_judgments SET reward = 0.5 - reward "
                              "WHERE seq = (SELECT min(seq) FROM proj_judgments)")
            assert any("judgments view" in p for p in verify(store).problems)


class _Unowned(E.Event):
    TYPE: ClassVar[str] = "test_unowned_event"
    node_id: int


def test_a_refresh_says_when_no_catalog_holds_an_event_type(tmp_path):
    E.register(_Unowned)  # in the event registry, but no catalog gives it a meaning or a projection
    try:
        with Store.open(tmp_path / "s", durable=False) as store:
            v = 0
            for batch in tree_batches(random.Random(3), 3, finish=True):
                v = store.append("t-u", v, batch).version
            store.append("t-u", v, [_Unowned(node_id=0)])
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                store.sql("SELECT 1")
            assert any("test_unowned_event" in str(w.message) for w in caught)
            assert store.sql("SELECT version FROM trees")[1] == [(v + 1,)]
    finally:
        E.CATALOG.pop(_Unowned.TYPE)


def test_the_run_stream_folds_to_its_state():
    evs = [E.RunStarted(run_id="r1", config={"k": 3}, tasks=[{"task_id": "a"}], seed=2),
           E.PoolStarted(engine="threads", devices=[E.DeviceInfo(name="phone-0", kind="virtual-phone")]),
           E.TreeAssigned(tree_id="t-1", run_index=0, device="phone-0"),
           E.RunFinished(run_id="r1", trees=["t-1"], totals={"errored": 1}),
           E.PoolStarted(engine="threads", devices=[E.DeviceInfo(name="phone-0", kind="virtual-phone")])]
    recs = [RecordedEvent(i + 1, ev.event_id, "run:r1", i + 1, ev.TYPE, ev.payload()) for i, ev in enumerate(evs)]
    done = runs.fold(recs[:4])
    assert done.ended and done.errored == 1 and done.trees == ["t-1"] and done.owner == {"t-1": "phone-0"}
    assert done.record() == {"run_id": "r1", "config": {"k": 3}, "tasks": [{"task_id": "a"}], "seed": 2}
    again = runs.fold(recs)
    assert again.finished and not again.ended  # resumed after its end


def test_an_observation_ref_holds_plain_values_only():
    # the reducer copies an ObservationRef's __dict__ as its dump (m2store.reducer._ref)
    assert all(f.annotation in (str, int) for f in E.ObservationRef.model_fields.values())
