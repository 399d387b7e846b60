"""The offline JudgeAgent never calls a wrong path a success, on every template's reference
"wrong or incomplete paths": every proper prefix of the reference solution, and the solution
with Back in place of its last step (the paths tests/phone/test_tasks.py proves fail)."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from miner.actions import Action  # noqa: E402
from miner.agents.base import Step  # noqa: E402
from miner.agents.offline import OfflineJudgeAgent, element_label  # noqa: E402
from miner.environment import element_at  # noqa: E402
from miner.phone import TASKS, VirtualPhone, instantiate, reference_solution  # noqa: E402

SEEDS = (0, 1, 2)


def described(action: Action, obs) -> str:
    """The step in words, as the InferAgent describes its candidates ("click 'Route'")."""
    if action.action in ("click", "long_press") and action.coordinate:
        el = element_at(obs.elements, *action.coordinate, want="enabled")
        verb = "click" if action.action == "click" else "long press"
        return f"{verb} '{element_label(el, obs.elements)}'" if el is not None else action.describe()
    if action.action == "type":
        return f"type '{action.text}'"
    return action.describe()


@pytest.fixture(scope="module")
def judge():
    return OfflineJudgeAgent()


@pytest.mark.slow
@pytest.mark.parametrize("template", list(TASKS))
def test_judge_never_calls_an_incomplete_or_wrong_path_a_success(judge, template):
    for seed in SEEDS:
        task = instantiate(template, seed)
        phone = VirtualPhone(seed=seed)
        obs = phone.reset(task)
        history: list[Step] = []
        actions = reference_solution(task, phone)
        for i, action in enumerate(actions):
            out = judge.outcome(task.intent, obs, history)
            assert out.status != "success", (f"{task.task_id}: after {i} of {len(actions)} reference steps the "
                                             f"judge says success: {out.rationale}")
            if i == len(actions) - 1:  # Back instead of the last step
                snap = phone.snapshot()
                assert phone.execute(Action(action="system_button", button="Back")).ok
                back = judge.outcome(task.intent, phone.observe(),
                                     history + [Step(Action(action="system_button", button="Back"), "press Back", obs)])
                assert back.status != "success", f"{task.task_id}: Back in place of the last step: {back.rationale}"
                phone.restore(snap)
            assert phone.execute(action).ok
            history.append(Step(action, described(action, obs), obs))
            obs = phone.observe()
