"""The README's first command: ``m2 mine`` with its defaults (five sampled tasks, the embedded
offline agents, the default search) mines at least four of them, every mined trajectory
confirmed by the phone's ground truth, and says where the data is and what to run next."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from evaluation.ground_truth import confirmed
from m2.cli import cli
from m2core.environment import Task
from m2store import Store


@pytest.mark.slow
def test_the_first_run_mines_four_of_its_five_tasks(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(cli, ["mine"])
    assert r.exit_code == 0, r.output
    assert "m2data/" in r.output and all(c in r.output for c in ("m2 show", "m2 export", "m2 recycle"))
    with Store.open(tmp_path / "m2data") as store:
        states = [store.fold(t) for t in store.tree_ids()]
    assert len(states) == 5
    mined = [s for s in states if s.successes]
    assert len(mined) >= 4, [s.task.get("task_id") for s in states if not s.successes]
    for s in mined:
        task = Task.from_dict(s.task)
        assert all(confirmed(s, nid, task) for nid in s.successes), f"{task.task_id}: a success the phone denies"
