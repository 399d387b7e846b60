"""Intent recycling on a constructed tree (real observations of the virtual phone) with the
real offline filter, describer and judge."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

from m2.cli import cli
from m2store import Store
from m2store.projections import refresh, verify
from m2store.reducer import InvalidStream
from recycler import events as recycling
from recycler.recycle import Recycler, recycled_intents

from .tree import build

RECYCLING = {"recycle_filtered", "recycled_intent_generated", "trajectory_recycled", "recycle_rejected"}


def canonical(store: Store, tree_id: str) -> list[tuple[str, dict]]:
    """The recycling events of a tree without what differs between runs (ids, times, latencies)."""
    out = []
    for ev in store.events(tree_id):
        if ev.type in RECYCLING:
            p = json.loads(json.dumps(ev.payload))
            p.pop("usage", None)
            if p.get("judgment"):
                p["judgment"].pop("usage", None)
            out.append((ev.type, p))
    return out


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """A store holding the constructed tree, not recycled yet."""
    d = tmp_path_factory.mktemp("pristine") / "store"
    with Store.open(d, durable=False) as store:
        build(store)
    return d


@pytest.fixture(scope="module")
def recycled(pristine, tmp_path_factory):
    """A copy of it recycled once: (store dir, summary, canonical events)."""
    d = tmp_path_factory.mktemp("recycled") / "store"
    shutil.copytree(pristine, d)
    with Store.open(d) as store:
        summary = Recycler(store).run()
        events = canonical(store, "t-constructed")
    return d, summary, events


def test_recycling_a_constructed_tree_yields_exactly_the_expected_events(recycled):
    _, summary, events = recycled
    steps = [(t, p["node_id"]) + ((p["passed"],) if t == "recycle_filtered" else
                                   (p["intent"],) if t in ("recycled_intent_generated", "trajectory_recycled") else
                                   (p["reason"],)) for t, p in events]
    assert steps == [
        ("recycle_filtered", 3, True), ("recycled_intent_generated", 3, "Turn on Bluetooth"),
        ("trajectory_recycled", 3, "Turn on Bluetooth"),
        ("recycle_filtered", 7, True), ("recycled_intent_generated", 7, "Play Golden Hour"),
        ("trajectory_recycled", 7, "Play Golden Hour"),
        ("recycle_filtered", 10, True), ("recycled_intent_generated", 10, "Open Compose in Mail"),
        ("trajectory_recycled", 10, "Open Compose in Mail"),
        ("recycle_filtered", 14, True), ("recycled_intent_generated", 14, "Open Display in Settings"),
        ("trajectory_recycled", 14, "Open Display in Settings"),
        ("recycle_filtered", 16, True), ("recycled_intent_generated", 16, "Play Golden Hour"),
        ("recycle_rejected", 16, "duplicate"),
        ("recycle_filtered", 8, True), ("recycled_intent_generated", 8, "Like Golden Hour"),
        ("trajectory_recycled", 8, "Like Golden Hour"),
        ("recycle_filtered", 13, False),  # a field tapped: the page of node 10 still
        ("recycle_filtered", 15, False),  # a dialog waiting for a choice
        # the one-step app openings last: only Calendar's, which no longer kept path starts with
        ("recycle_filtered", 12, True), ("recycled_intent_generated", 12, "Open Calendar"),
        ("trajectory_recycled", 12, "Open Calendar"),
    ]
    # node 4 is the original intent's success path, 5 changed nothing, 6 is a Back; the openings
    # of Settings (under 4 and 14), Music (under 7 and 8; 11 reached the same screen) and Mail
    # (under 10) are on the way of longer kept trajectories: not candidates
    assert dict(summary.skipped) == {"original": 1, "unchanged": 1, "undo": 1, "opening": 4}
    assert (summary.candidates, summary.filtered_out, summary.generated, summary.recycled) == (9, 2, 7, 6)
    filtered = {p["node_id"]: p for t, p in events if t == "recycle_filtered"}
    assert filtered[13]["score"] < filtered[13]["threshold"] == 0.5 and filtered[3]["path"] == [0, 1, 3]
    assert filtered[15]["score"] < 0.5 and "waits for a choice" in filtered[15]["rationale"]
    assert all(p["judgment"]["status"] == "success" and p["judgment"]["backend"] == "offline-judge"
               for t, p in events if t == "trajectory_recycled")


def test_the_fold_knows_each_nodes_recycled_intent(recycled):
    d, _, _ = recycled
    with Store.open(d) as store:
        state = recycling.fold(store.events("t-constructed"))
    assert state.recycled == {3: "Turn on Bluetooth", 7: "Play Golden Hour", 8: "Like Golden Hour",
                              10: "Open Compose in Mail", 12: "Open Calendar", 14: "Open Display in Settings"}
    assert state.stage[13] == "filtered_out" and state.stage[16] == "rejected"
    assert not {1, 2, 4, 9, 11} & set(state.stage)


def test_recycled_intents_are_the_verified_ones_and_recycling_them_is_idempotent(pristine, tmp_path):
    d = tmp_path / "store"
    shutil.copytree(pristine, d)
    with Store.open(d) as store:
        got = recycled_intents(store, ["t-constructed"])  # recycles first
        before = store.stream_version("t-constructed")
        again = recycled_intents(store, ["t-constructed"])
        assert store.stream_version("t-constructed") == before
        state = recycling.fold(store.events("t-constructed"))
    assert got == again
    assert {r["node_id"]: r["intent"] for r in got} == state.recycled
    assert all(r["steps"] == state.tree.nodes[r["node_id"]].depth and r["tree_id"] == "t-constructed" for r in got)


def test_a_second_run_appends_nothing(recycled, tmp_path):
    d, _, events = recycled
    copy = tmp_path / "store"
    shutil.copytree(d, copy)
    with Store.open(copy) as store:
        before = store.stream_version("t-constructed")
        again = Recycler(store).run()
        assert store.stream_version("t-constructed") == before
        assert canonical(store, "t-constructed") == events
    assert (again.candidates, again.already, again.recycled) == (0, 9, 0)
    assert again.skipped["opening"] == 4


def test_the_trajectories_view_shows_the_recycled_rows_and_verify_passes(recycled):
    d, _, _ = recycled
    with Store.open(d) as store:
        refresh(store)
        rows = store.sql("SELECT node_id, intent, status, path, length FROM trajectories "
                         "WHERE source = 'recycled' ORDER BY node_id")[1]
        mined = store.sql("SELECT count(*), min(intent), max(intent) FROM trajectories WHERE source = 'mined'")[1][0]
        cols = store.sql("SELECT * FROM trajectories LIMIT 0")[0]
        report = verify(store)
    assert [(r[0], r[1], r[2]) for r in rows] == [
        (3, "Turn on Bluetooth", "success"), (7, "Play Golden Hour", "success"), (8, "Like Golden Hour", "success"),
        (10, "Open Compose in Mail", "success"), (12, "Open Calendar", "success"),
        (14, "Open Display in Settings", "success")]
    assert rows[2][3] == [0, 2, 7, 8] and rows[2][4] == 3
    assert mined == (16, "Can you turn the Wi-Fi on?", "Can you turn the Wi-Fi on?")  # mined rows unchanged
    assert cols == ["tree_id", "node_id", "source", "intent", "length", "status", "q", "n", "path", "actions",
                    "descriptions", "observations"]
    assert report.ok, report.problems
    r = CliRunner().invoke(cli, ["db", "verify", "--store", str(d)])
    assert r.exit_code == 0 and r.output.startswith("ok:")


def test_verify_catches_a_projection_that_lost_a_recycled_intent(recycled, tmp_path):
    copy = tmp_path / "store"
    shutil.copytree(recycled[0], copy)
    with Store.open(copy) as store:
        refresh(store)
        store.con.execute("DELETE FROM proj_recycling WHERE tree_id = 't-constructed' AND node_id <> 3")
        report = verify(store)
    assert not report.ok and any("recycled" in p for p in report.problems)


def test_show_marks_recycled_paths(recycled):
    d, _, _ = recycled
    r = CliRunner().invoke(cli, ["show", "t-constructed", "--store", str(d)], color=True)
    assert r.exit_code == 0
    line = next(ln for ln in r.output.splitlines() if "[8]" in ln)
    assert "\x1b[31m" in line and "♻ recycled: Like Golden Hour" in line and "+[8]" in line
    assert "+ a recycled path" in r.output
    j = json.loads(CliRunner().invoke(cli, ["show", "t-constructed", "--json", "--store", str(d)]).output)
    by_id = {n["node_id"]: n for n in j["nodes"]}
    assert by_id[7]["on_recycled_path"] and by_id[7]["recycled_intent"] == "Play Golden Hour"
    assert not by_id[13]["on_recycled_path"] and by_id[13]["recycled_intent"] is None
    assert {"node_id": 3, "intent": "Turn on Bluetooth", "path": [0, 1, 3]} in j["recycled"]


class RefusingJudge:
    """The real offline judge, except that it never verifies an intent about Mail."""

    name = "refusing-judge"

    def __init__(self):
        from m2agents.offline import OfflineJudgeAgent

        self.inner = OfflineJudgeAgent()

    def outcome(self, intent, observation, history):
        from m2core.agents import Outcome

        if "Mail" in intent:
            return Outcome(status="intermediate", rationale="not about Mail")
        return self.inner.outcome(intent, observation, history)


def test_no_path_is_recycled_whose_last_node_the_judge_did_not_verify(pristine, tmp_path):
    copy = tmp_path / "store"
    shutil.copytree(pristine, copy)
    with Store.open(copy) as store:
        summary = Recycler(store, judge=RefusingJudge()).run()
        state = recycling.fold(store.events("t-constructed"))
        events = canonical(store, "t-constructed")
    verdicts = {p["node_id"]: (t, p) for t, p in events if t in ("trajectory_recycled", "recycle_rejected")}
    assert verdicts[10][0] == "recycle_rejected" and verdicts[10][1]["reason"] == "judge"
    # no longer trajectory starts with the opening of Mail now: it is asked (and refused) too
    assert verdicts[9][0] == "recycle_rejected" and verdicts[9][1]["reason"] == "judge"
    assert "intermediate" in verdicts[10][1]["detail"]
    assert 9 not in state.recycled and 10 not in state.recycled
    for t, p in verdicts.values():
        if p.get("reason") != "duplicate":  # a duplicate is rejected before the judge is asked
            assert (t == "trajectory_recycled") == (p["judgment"]["status"] == "success")
    assert summary.rejected["judge"] == 2 and summary.recycled == 5 and summary.skipped["opening"] == 3


def test_unfinished_trees_are_not_recycled(tmp_path):
    with Store.open(tmp_path / "s", durable=False) as store:
        build(store, "t-running", finish=False)
        summary = Recycler(store, judge=RefusingJudge()).run()
        assert summary.unfinished == 1 and summary.candidates == 0
        assert not any(e.type in RECYCLING for e in store.events("t-running"))


def test_the_reducer_refuses_a_node_considered_twice(recycled):
    d, _, _ = recycled
    with Store.open(d) as store:
        evs = store.events("t-constructed")
    first = next(i for i, e in enumerate(evs) if e.type == "recycle_filtered")
    from m2store.events import RecordedEvent

    again = RecordedEvent(evs[-1].seq + 1, evs[first].event_id, "t-constructed", evs[-1].version + 1,
                          evs[first].type, evs[first].payload)
    with pytest.raises(InvalidStream, match="recycling stage"):
        recycling.fold(evs + [again], "t-constructed")
    early = [e for e in evs if e.type != "tree_finished"]
    early = [RecordedEvent(e.seq, e.event_id, e.stream_id, i + 1, e.type, e.payload) for i, e in enumerate(early)]
    with pytest.raises(InvalidStream, match="has not finished"):
        recycling.fold(early, "t-constructed")


def test_cli_recycle(pristine, tmp_path):
    copy = tmp_path / "store"
    shutil.copytree(pristine, copy)
    run = CliRunner().invoke
    r = run(cli, ["recycle", "--store", str(copy)])
    assert r.exit_code == 1 and r.output.strip().startswith("m2: give tree ids")
    r = run(cli, ["recycle", "--all", "--min-score", "1.5", "--store", str(copy)])
    assert r.exit_code == 1 and "between 0 and 1" in r.output
    r = run(cli, ["recycle", "nope", "--store", str(copy)])
    assert r.exit_code == 1 and "no tree 'nope'" in r.output
    r = run(cli, ["recycle", "--all", "--store", str(tmp_path / "missing")])
    assert r.exit_code == 1 and "no m2 store" in r.output
    cfg = tmp_path / "r.toml"
    cfg.write_text('[recycle]\nmin_score = 0.7\n[recycle.filter]\nbackend = "offline"\n')
    r = run(cli, ["recycle", "t-constr", "--config", str(cfg), "--json", "--store", str(copy)])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output[r.output.index("{"):])
    # threshold 0.7: the pages and app openings (0.6) are filtered out, the effects (0.9) recycled;
    # the openings of Mail and Calendar start no kept trajectory now, so they are considered
    assert (out["candidates"], out["filtered_out"], out["recycled"]) == (10, 6, 3)
    r = run(cli, ["recycle", "--all", "--store", str(copy)])
    assert r.exit_code == 0 and "considered by an earlier run" in r.output and "0 trajectories recycled" in r.output
    cfg.write_text('[recycle]\nmin_scor = 1\n')
    r = run(cli, ["recycle", "--all", "--config", str(cfg), "--store", str(copy)])
    assert r.exit_code == 1 and "unknown key recycle.min_scor" in r.output


@pytest.mark.slow
def test_resume_after_sigkill_ends_with_the_events_of_an_uninterrupted_run(pristine, recycled, tmp_path):
    copy = tmp_path / "store"
    shutil.copytree(pristine, copy)
    rng = random.Random(int(os.environ.get("M2_KILL_SEED", "6")))
    cmd = [sys.executable, "-m", "m2", "recycle", "--all", "--store", str(copy)]
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    # time an uninterrupted run on another copy, so the kills land inside a run however fast
    # or slow this machine is
    timing = tmp_path / "timing"
    shutil.copytree(pristine, timing)
    started = time.perf_counter()
    subprocess.run(cmd[:-1] + [str(timing)], capture_output=True, env=env, timeout=600, check=True)
    whole = time.perf_counter() - started
    killed, attempts, scale = 0, 0, 1.0
    while killed < 3 and attempts < 10:
        attempts += 1
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                                start_new_session=True)
        time.sleep(rng.uniform(0.3, 0.85) * whole * scale)
        if proc.poll() is not None:  # it finished before the kill: start over, kill sooner
            proc.wait()
            shutil.rmtree(copy)
            shutil.copytree(pristine, copy)
            scale *= 0.6
            continue
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        killed += 1
        with Store.open(copy) as store:  # whatever was committed is whole candidates
            got = canonical(store, "t-constructed")
        assert got == recycled[2][:len(got)]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    with Store.open(copy) as store:
        assert canonical(store, "t-constructed") == recycled[2]
        assert verify(store).ok
    assert killed >= 1
