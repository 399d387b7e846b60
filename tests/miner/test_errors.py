"""A failure stays inside its tree (issue 12): an unexpected exception while one tree is
searched is recorded as that tree's `tree_errored`, the run goes on with the next tree, and
`--resume` leaves the errored tree alone unless `--retry-errored`."""

from __future__ import annotations

import dataclasses
import json
import signal

import pytest
from click.testing import CliRunner

from environments.phone import VirtualPhone
from environments.phone.app import Ctx
from environments.phone.apps import APPS
from environments.phone.apps import settings as settings_app
from m2.cli import cli
from m2core.actions import Action, format_action
from m2core.environment import Task
from m2store import Store
from m2store.projections import refresh, verify
from miner.search import Agents, SearchConfig
from miner.session import MiningSession, run_to_resume, trees_of_run

from .scripted import ScriptedJudge, ScriptedOrchestra

CONFIG = SearchConfig(k=1, iterations=4, max_depth=5)


class PlannedInfer:
    """Proposes the next step of the plan for the intent (by the history's length)."""

    name = "planned-infer"

    def __init__(self, plans: dict[str, list[Action]]):
        self.plans = plans

    def propose(self, intent, observation, history, previous):
        from m2core.agents import Candidate

        plan = self.plans[intent]
        action = plan[len(history)] if len(history) < len(plan) else Action(action="wait", time=1.0)
        return Candidate(raw=format_action(action), action=action, backend=self.name, description=action.describe())


def _at(phone: VirtualPhone, label: str, kind: str = "click") -> Action:
    el = next(e for e in phone.elements()
              if e.label == label and (e.long_clickable if kind == "long_press" else e.clickable))
    action = Action(action=kind, coordinate=el.center, **({"time": 1.0} if kind == "long_press" else {}))
    assert phone.execute(action).ok
    return action


def _issue_steps() -> list[Action]:
    """Long-press Settings on the home screen, tap App info, tap Force stop (issue 12)."""
    phone = VirtualPhone()
    phone.reset(None)
    return [_at(phone, "Settings", "long_press"), _at(phone, "App info"), _at(phone, "Force stop")]


def _old_force_stop(ctx: Ctx, app: str) -> None:
    ctx.state["stacks"].pop(app, None)  # the handler before the fix: Settings could empty its own stack


OLD_SETTINGS = dataclasses.replace(settings_app.APP, handlers={**settings_app.APP.handlers,
                                                               "force_stop": _old_force_stop})
OLD_PHONE_APPS = [OLD_SETTINGS if a.id == "settings" else a for a in APPS.values() if a.id != "launcher"]
OPEN_SETTINGS = "Open the settings"
STOP_SETTINGS = "Force-stop the Settings app"
TASKS = [Task(task_id=f"t{i}", intent=intent) for i, intent in
         enumerate([OPEN_SETTINGS, STOP_SETTINGS, OPEN_SETTINGS + " again"])]


def _agents(judge=None) -> Agents:
    phone = VirtualPhone()
    phone.reset(None)
    open_settings = [_at(phone, "Settings")]
    plans = {OPEN_SETTINGS: open_settings, OPEN_SETTINGS + " again": open_settings, STOP_SETTINGS: _issue_steps()}
    return Agents(infer=[(PlannedInfer(plans), 1)], judge=judge or ScriptedJudge(success_label="Airplane mode"),
                  orchestra=ScriptedOrchestra())


def _session(store, env=None, agents=None, **kw) -> MiningSession:
    return MiningSession(store, env or VirtualPhone(), agents or _agents(), CONFIG, seed=1,
                         environment_info={"kind": "test"}, **kw)


def test_issue_12_reproduction_errors_one_tree_and_the_run_goes_on(tmp_path):
    """The phone as it was (the old force-stop): the scripted agent's three steps raise
    AssertionError inside the environment; that tree is errored, the others are mined."""
    with Store.open(tmp_path / "s", durable=False) as store:
        summary = _session(store, VirtualPhone(apps=OLD_PHONE_APPS)).run(TASKS, config_record={})
        first, broken, last = summary.trees
        assert first.success and last.success
        assert broken.errored and not broken.success and [t.tree_id for t in summary.errored] == [broken.tree_id]
        assert broken.error.startswith("AssertionError") and "execute" in broken.error
        assert summary.totals()["errored"] == 1

        state = store.fold(broken.tree_id)
        assert state.finished and state.outcome == "errored"
        err = state.error
        assert (err["kind"], err["phase"], err["node_id"]) == ("AssertionError", "execute", 3)
        assert err["where"].startswith("environments/phone/phone.py:") and err["where"].endswith("in _build")
        assert "assert frame is not None" in store.get_blob(err["traceback"]).decode()
        # the two committed iterations are kept whole; the one in flight left nothing
        assert [n.node_id for n in state.nodes.values() if n.expanded] == [0, 1, 2]
        types = [e.type for e in store.events(broken.tree_id)]
        assert types[-1] == "tree_errored" and types.count("node_selected") == 2 == types.count("backpropagated")

        refresh(store)
        assert verify(store).ok, verify(store).problems
        cols, rows = store.sql("SELECT tree_id, outcome, success, error_kind, error_phase, error_where FROM trees "
                               "ORDER BY started_at")
        assert [r[1:5] for r in rows] == [("success", True, None, None),
                                          ("errored", False, "AssertionError", "execute"),
                                          ("success", True, None, None)]
        assert store.sql("SELECT error ->> '$.kind' FROM proj_trees WHERE tree_id = ?", [broken.tree_id])[1] == \
            [("AssertionError",)]
        run = [e.type for e in store.events(f"run:{summary.run_id}")]
        assert run == ["run_started", "run_finished"]
        tree_id = broken.tree_id

    shown = CliRunner().invoke(cli, ["show", tree_id, "--store", str(tmp_path / "s")])
    assert shown.exit_code == 0, shown.output
    assert "outcome errored" in shown.output and "errored in execute at node 3 (created in the iteration that " \
        "failed: not in the tree): AssertionError" in shown.output
    assert "[3]" not in shown.output and "✗" not in shown.output  # node 3 was never recorded
    tb = CliRunner().invoke(cli, ["show", tree_id, "--traceback", "--store", str(tmp_path / "s")])
    assert "assert frame is not None" in tb.output
    listed = CliRunner().invoke(cli, ["trees", "--store", str(tmp_path / "s"), "--json"])
    assert [t["outcome"] for t in json.loads(listed.output)] == ["success", "errored", "success"]
    assert json.loads(listed.output)[1]["error"].startswith("AssertionError")


def test_the_fixed_phone_mines_the_same_steps_without_error(tmp_path):
    with Store.open(tmp_path / "s", durable=False) as store:
        summary = _session(store).run(TASKS, config_record={})
        assert not summary.errored
        stopped = store.fold(summary.trees[1].tree_id)
        assert stopped.outcome == "budget" and stopped.nodes[3].expanded


class RaisingJudge(ScriptedJudge):
    def __init__(self, intent, where="outcome", exc=ConnectionError("the model server closed the connection")):
        super().__init__(success_label="Airplane mode")
        self.intent, self.where, self.exc = intent, where, exc

    def outcome(self, intent, observation, history):
        if intent == self.intent and self.where == "outcome":
            raise self.exc
        return super().outcome(intent, observation, history)

    def process(self, intent, observation, history):
        if intent == self.intent and self.where == "process":
            raise self.exc
        return super().process(intent, observation, history)


class RaisingOrchestra(ScriptedOrchestra):
    def merge(self, intent, observation, candidates):
        raise KeyError("merge groups")


@pytest.mark.parametrize("agents,kind,phase", [
    (lambda: _agents(RaisingJudge(STOP_SETTINGS)), "ConnectionError", "judge"),
    (lambda: _agents(RaisingJudge(STOP_SETTINGS, "process", ValueError("no 'valid' logit"))), "ValueError", "judge"),
    (lambda: dataclasses.replace(_agents(), orchestra=RaisingOrchestra()), "KeyError", "order_candidates"),
])
def test_an_agent_backend_that_raises_errors_its_tree_only(tmp_path, agents, kind, phase):
    config = dataclasses.replace(CONFIG, k=2)
    with Store.open(tmp_path / "s", durable=False) as store:
        session = MiningSession(store, VirtualPhone(), agents(), config, seed=1, environment_info={"kind": "test"})
        summary = session.run(TASKS, config_record={})
        errored = summary.errored
        assert errored and errored[0].error.startswith(kind)
        assert all(store.fold(t.tree_id).error["phase"] == phase for t in errored)
        if phase == "judge":  # only the tree whose intent the judge chokes on
            assert [t.task.task_id for t in errored] == ["t1"] and summary.trees[0].success
        assert verify(store).ok


class FailingReset:
    """The virtual phone, except that resetting to one task raises (a broken device image)."""

    name = "virtual-phone"
    supports_snapshot = True

    def __init__(self, bad_task_id):
        self.phone, self.bad = VirtualPhone(), bad_task_id

    def reset(self, task):
        if task.task_id == self.bad:
            raise OSError(28, "No space left on device")
        return self.phone.reset(task)

    def __getattr__(self, name):
        return getattr(self.phone, name)


def test_a_tree_whose_start_fails_is_recorded_errored(tmp_path):
    with Store.open(tmp_path / "s", durable=False) as store:
        summary = _session(store, FailingReset("t0")).run(TASKS, config_record={})
        assert [t.errored for t in summary.trees] == [True, False, False]
        state = store.fold(summary.trees[0].tree_id)
        assert state.nodes[0].observation is None and state.iterations == 0
        assert (state.error["kind"], state.error["phase"]) == ("OSError", "start")
        assert "No space left on device" in state.error["message"]
        assert verify(store).ok


def test_resume_leaves_errored_trees_unless_retry_errored(tmp_path):
    with Store.open(tmp_path / "s", durable=False) as store:
        first = _session(store, agents=_agents(RaisingJudge(STOP_SETTINGS))).run(TASKS, config_record={})
        run_id, errored_id = first.run_id, first.trees[1].tree_id
        assert run_to_resume(store) is None  # the run finished
        assert run_to_resume(store, retry_errored=True)[0] == run_id
        version = store.stream_version(errored_id)

        again = _session(store).resume(run_id, TASKS)
        assert [t.tree_id for t in again.trees] == [t.tree_id for t in first.trees]
        assert again.trees[1].skipped and again.trees[1].errored
        assert store.stream_version(errored_id) == version  # nothing appended to it

        retried = _session(store).resume(run_id, TASKS, retry_errored=True)
        new_id = retried.trees[1].tree_id
        assert new_id != errored_id and not retried.errored
        assert store.fold(new_id).outcome == "budget" and store.fold(errored_id).outcome == "errored"
        assert trees_of_run(store, run_id)[1] == new_id
        assert run_to_resume(store, retry_errored=True) is None
        last = store.events(f"run:{run_id}")[-1]
        assert last.type == "run_finished" and last.payload["trees"][1] == new_id
        assert verify(store).ok


class InterruptingJudge(ScriptedJudge):
    """Ctrl-C arrives while the judge of the third tree's second iteration is thinking."""

    def __init__(self):
        super().__init__(success_label="Never shown")

    def outcome(self, intent, observation, history):
        if intent == TASKS[2].intent and len(history) == 2:
            raise KeyboardInterrupt
        return super().outcome(intent, observation, history)


def test_keyboard_interrupt_stops_the_run_between_iterations(tmp_path):
    agents = _agents(InterruptingJudge())
    agents.infer[0][0].plans[TASKS[2].intent] = [Action(action="wait", time=1.0)] * 5
    with Store.open(tmp_path / "s", durable=False) as store:
        with pytest.raises(KeyboardInterrupt):
            _session(store, agents=agents).run(TASKS, config_record={})
        run_id = run_to_resume(store)[0]  # unfinished: resumable
        trees = trees_of_run(store, run_id)
        third = store.fold(trees[2])
        assert not third.finished and third.iterations == 1  # the second iteration left nothing
        assert [e.type for e in store.events(trees[2])][-1] == "backpropagated"
        assert verify(store).ok

        done = _session(store, agents=_agents(RaisingJudge(STOP_SETTINGS))).resume(run_id, TASKS)
        assert [t.tree_id for t in done.trees] == [trees[0], trees[1], trees[2]]
        assert store.fold(trees[2]).finished and verify(store).ok


# -- the command line ---------------------------------------------------------------------------
@pytest.fixture
def scripted_cli(monkeypatch):
    """`m2 mine` with the scripted agents instead of the configured backends; the phone and
    the store are the real ones."""
    import miner.config as mconfig

    agents = {"now": _agents(RaisingJudge(STOP_SETTINGS))}
    monkeypatch.setattr(mconfig, "build_agents", lambda cfg, env=None: agents["now"])
    tasks = [{"task_id": t.task_id, "intent": t.intent} for t in TASKS]
    monkeypatch.setattr("m2.cli.mine._choose_tasks", lambda *a: [Task.from_dict(t) for t in tasks])
    return agents


def test_the_summary_and_exit_status_say_how_many_trees_errored(tmp_path, scripted_cli):
    store = str(tmp_path / "s")
    r = CliRunner().invoke(cli, ["mine", "--store", store, "--iterations", "4", "--k", "1"])
    assert r.exit_code == 3, r.output + r.stderr
    assert "3 trees, 2 successes" in r.output and "; 1 errored" in r.output
    lines = r.stderr.strip().splitlines()
    assert "m2: 1 of 3 trees errored; see m2 show TREE for each:" in lines
    assert any(line.strip().startswith("m2 show t-") and "t1: ConnectionError" in line for line in lines)

    r = CliRunner().invoke(cli, ["mine", "--store", store, "--resume"])
    assert r.exit_code == 1 and "m2 mine --resume --retry-errored mines them again" in r.stderr
    r = CliRunner().invoke(cli, ["mine", "--store", store, "--retry-errored"])
    assert r.exit_code == 1 and "--retry-errored goes with --resume" in r.stderr

    scripted_cli["now"] = _agents()  # the model server is back
    r = CliRunner().invoke(cli, ["mine", "--store", store, "--resume", "--retry-errored"])
    assert r.exit_code == 0, r.output + r.stderr
    assert "3 trees, 2 successes" in r.output and "errored" not in r.output


@pytest.mark.slow
@pytest.mark.parametrize("sig,said", [(signal.SIGTERM, "terminated (SIGTERM)"),
                                      (signal.SIGINT, "interrupted (Ctrl-C)")],
                         ids=["sigterm", "ctrl-c"])
def test_sigterm_stops_the_run_cleanly_and_resume_finishes_it(tmp_path, sig, said):
    """A real `m2 mine` process gets SIGTERM (or Ctrl-C) after a few committed iterations: it
    exits 128 + the signal with one line saying how to go on, the store is closed cleanly,
    every tree holds whole iterations, and --resume finishes."""
    import os
    import subprocess
    import sys
    import time

    store_dir = tmp_path / "s"
    # long tasks and a budget the run cannot spend before the signal arrives (the agents mine
    # short tasks in a few iterations, and a run that ends by itself proves nothing)
    cmd = [sys.executable, "-m", "m2", "mine", "--store", str(store_dir), "--task", "maps.route",
           "--task", "contacts.add_full_contact", "--task", "cross.ride_to_contact", "--seed", "5",
           "--iterations", "20", "--k", "3"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    # a shell's background job (a CI runner's, or `pytest &`) ignores SIGINT, and a child inherits
    # that: the child gets the default disposition back, as an interactive m2 has it
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 240
        while True:  # read snapshots of the store while it is written, until iterations are in
            assert proc.poll() is None, "the run ended before it could be stopped"
            assert time.monotonic() < deadline, "no iteration was committed in time"
            if (store_dir / "m2.duckdb").exists():
                try:
                    # a private snapshot, never the file itself: between creating the store and opening
                    # it the miner does not hold it yet, and a reader that opened it then held its lock
                    with Store.open(store_dir, create=False, snapshot=True) as s:
                        done = s.sql("SELECT count(*) FROM events WHERE type = 'backpropagated'")[1][0][0]
                except Exception:  # caught between the file's creation and its schema
                    done = 0
                if done >= 3:
                    break
            time.sleep(0.2)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + sig, err
    assert err.strip().splitlines()[-1] == f"m2: {said}; every committed iteration is kept: m2 mine --resume continues"
    assert not (store_dir / "m2.duckdb.wal").exists()  # closed cleanly: the log was checkpointed
    with Store.open(store_dir) as store:
        assert verify(store).ok
        assert run_to_resume(store) is not None
        for tid in store.tree_ids():  # whole iterations only: no batch was cut short
            assert store.events(tid)[-1].type in ("tree_started", "backpropagated", "candidates_proposed",
                                                  "candidates_ranked", "tree_finished")
    done = subprocess.run(cmd[:6] + ["--resume"], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    with Store.open(store_dir) as store:
        assert len(store.tree_ids()) == 3 and all(store.fold(t).finished for t in store.tree_ids())
        assert verify(store).ok
