"""The store's commands through click's CliRunner, on a real store."""

import csv
import io
import json

from click.testing import CliRunner

from m2.cli import cli
from m2store import Store
from m2store.reducer import fold


def run(*args, input=None):
    result = CliRunner().invoke(cli, [str(a) for a in args], input=input)
    return result


def test_db_migrate_creates_and_reports(store_dir):
    from m2store.store import known_migrations

    n = len(known_migrations())
    r = run("db", "migrate", "--store", store_dir)
    assert r.exit_code == 0 and f"schema version {n} of {n}" in r.output
    r = run("db", "migrate", "--store", store_dir)  # idempotent
    assert r.exit_code == 0


def test_store_from_environment_variable(populated, monkeypatch):
    store_dir, ids = populated
    monkeypatch.setenv("M2_STORE", str(store_dir))
    r = run("trees", "--json")
    assert r.exit_code == 0 and {t["tree_id"] for t in json.loads(r.output)} == set(ids)


def test_db_info(populated):
    store_dir, ids = populated
    r = run("db", "info", "--json", "--store", store_dir)
    assert r.exit_code == 0, r.output
    info = json.loads(r.output)
    from m2store.store import known_migrations

    assert info["trees"] == 3 and info["finished_trees"] == 2
    assert info["schema_version"] == len(known_migrations())
    with Store.open(store_dir) as store:
        assert info["events"] == store.last_seq == info["projection_checkpoint"]


def test_db_verify_ok(populated):
    store_dir, _ = populated
    r = run("db", "verify", "--no-blobs", "--store", store_dir)
    assert r.exit_code == 0, r.output + r.stderr
    assert "ok: 3 trees" in r.output


def test_db_verify_catches_a_projection_that_disagrees(populated):
    store_dir, ids = populated
    run("db", "verify", "--no-blobs", "--store", store_dir)  # projections refreshed
    with Store.open(store_dir) as store:
        store.con.execute("UPDATE proj_nodes SET n = n + 1 WHERE tree_id = ? AND node_id = 0", [ids[0]])
    r = run("db", "verify", "--no-blobs", "--store", store_dir)
    assert r.exit_code == 1
    assert "proj_nodes" in r.stderr and "n is" in r.stderr


def test_trees_table(populated):
    store_dir, ids = populated
    r = run("trees", "--store", store_dir)
    assert r.exit_code == 0
    assert all(i in r.output for i in ids)


def test_sql_formats(populated):
    store_dir, ids = populated
    q = "select tree_id, count(*) as nodes from nodes group by tree_id order by tree_id"
    as_json = json.loads(run("sql", q, "--json", "--store", store_dir).output)
    as_csv = list(csv.DictReader(io.StringIO(run("sql", q, "--csv", "--store", store_dir).output)))
    table = run("sql", q, "--store", store_dir).output
    with Store.open(store_dir) as store:
        expected = {t: len(fold(store.events(t), t).nodes) for t in ids}
    assert {r["tree_id"]: r["nodes"] for r in as_json} == expected
    assert {r["tree_id"]: int(r["nodes"]) for r in as_csv} == expected
    assert all(t in table for t in ids)
    from_stdin = run("sql", "-", "--json", "--store", store_dir, input=q)
    assert json.loads(from_stdin.output) == as_json


def test_sql_cannot_change_the_log(populated):
    store_dir, _ = populated
    r = run("sql", "delete from events", "--store", store_dir)
    assert r.exit_code == 1 and "read-only" in r.stderr
    with Store.open(store_dir) as store:
        assert (store.last_seq > 0
                and store.con.execute("select count(*) from events").fetchall()[0][0] == store.last_seq)


def test_sql_error_is_one_line(populated):
    store_dir, _ = populated
    r = run("sql", "select * from no_such_table", "--store", store_dir)
    assert r.exit_code == 1 and len(r.stderr.strip().splitlines()) == 1 and "SQL error" in r.stderr


def test_trajectories_view_has_every_executed_path(populated):
    store_dir, ids = populated
    r = run("sql", f"select node_id, path, length from trajectories where tree_id = '{ids[1]}'", "--json",
            "--store", store_dir)
    rows = json.loads(r.output)
    with Store.open(store_dir) as store:
        state = fold(store.events(ids[1]), ids[1])
    for row in rows:
        assert row["path"] == state.path_to(row["node_id"]) and row["length"] == len(row["path"]) - 1
    assert len(rows) == sum(1 for n in state.nodes.values() if n.expanded) - 1


def test_replay_timeline_and_until(populated):
    store_dir, ids = populated
    tid = ids[0]
    with Store.open(store_dir) as store:
        events = store.events(tid)
    lines = run("replay", tid, "--json", "--store", store_dir).output.splitlines()
    frames = [json.loads(line) for line in lines]
    assert [f["seq"] for f in frames] == [e.seq for e in events]
    assert frames[0]["type"] == "tree_started" and frames[-1]["type"] == "tree_finished"
    cut = events[len(events) // 2].seq
    part = [json.loads(line) for line in run("replay", tid[:10] + tid[10:], "--until", cut, "--json",
                                             "--store", store_dir).output.splitlines()]
    assert part == frames[: len(events) // 2 + 1]
    # the state after each frame agrees with a fold up to that event
    state = fold(events[: len(part)], tid)
    assert part[-1]["nodes"] == len(state.nodes) and part[-1]["best_path"] == state.best_path()
    text = run("replay", tid, "--store", store_dir).output
    assert "select node" in text and "backpropagate" in text


def test_replay_verify(populated):
    store_dir, ids = populated
    r = run("replay", ids[1], "--verify", "--store", store_dir)
    assert r.exit_code == 0 and "verified" in r.stderr


def test_replay_unknown_tree(populated):
    store_dir, _ = populated
    r = run("replay", "nope", "--store", store_dir)
    assert r.exit_code == 1 and "no tree 'nope'" in r.stderr and "m2 trees" in r.stderr


def test_replay_ambiguous_prefix(populated):
    store_dir, _ = populated
    r = run("replay", "t-synth", "--store", store_dir)
    assert r.exit_code == 1 and "several trees" in r.stderr
