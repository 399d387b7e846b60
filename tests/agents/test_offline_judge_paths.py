"""The offline JudgeAgent never calls a wrong path a success, on every template's reference
"wrong or incomplete paths": every proper prefix of the reference solution, and the solution
with Back in place of its last step (the paths tests/phone/test_tasks.py proves fail)."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from environments.phone import TASKS, VirtualPhone, instantiate, reference_solution  # noqa: E402
from m2agents.offline import OfflineJudgeAgent, element_label  # noqa: E402
from m2core.actions import Action  # noqa: E402
from m2core.agents import Step  # noqa: E402
from m2core.environment import element_at  # noqa: E402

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


def _judged(judge, task, solve) -> tuple[str, bool]:
    """Drive ``solve`` on a fresh phone, then replay its steps to the judge: (its final status,
    whether the phone's ground truth passes)."""
    from environments.phone.tasks.base import Driver

    phone = VirtualPhone(seed=task.seed)
    phone.reset(task)
    driver = Driver(phone)
    solve(driver, task.params)
    replay = VirtualPhone(seed=task.seed)
    obs = replay.reset(task)
    history: list[Step] = []
    for action in driver.actions:
        assert replay.execute(action).ok
        history.append(Step(action, described(action, obs), obs))
        obs = replay.observe()
    return judge.outcome(task.intent, obs, history).status, replay.check(task)


def _name_elsewhere(d, p):  # the first name in its field, the whole name in another
    d.open("Contacts")
    d.tap("Create contact")
    d.fill("First name", p["first"])
    d.fill("Phone", p["phone"])
    d.fill("Address", p["name"])
    d.fill("Email", p["email"])
    d.tap("Save")


def _first_name_only(d, p):
    d.open("Contacts")
    d.tap("Create contact")
    d.fill("First name", p["first"])
    d.fill("Phone", p["phone"])
    d.fill("Email", p["email"])
    d.tap("Save")


def _code_never_applied(d, p):  # the code typed into its field, its Apply never tapped
    from environments.phone.tasks.shop import find_product

    d.open("Shop")
    find_product(d, p["query"], p["item"])
    d.tap("Buy now")
    d.wait_loaded()
    d.fill("Promo code", p["code"])
    d.tap("Place order")
    d.tap("Pay")


def _place_typed_by_hand(d, p):  # the place's name typed into a message, not shared from Maps
    d.open("Maps")
    d.open("Messages")
    d.tap("Start chat")
    d.fill("To: name or number", p["to"])
    d.tap(p["full"])
    d.fill("Text message", p["place"])
    d.tap("Send")


@pytest.mark.parametrize("template, solve", [("contacts.add_contact", _name_elsewhere),
                                             ("cross.share_place", _place_typed_by_hand),
                                             ("contacts.add_contact", _first_name_only),
                                             ("shop.buy_with_coupon", _code_never_applied)])
def test_judge_never_calls_a_mined_wrong_path_a_success(judge, template, solve):
    """Wrong paths the search once mined as successes (issue 13's data-quality figure)."""
    for seed in SEEDS:
        task = instantiate(template, seed)
        status, passes = _judged(judge, task, solve)
        assert not passes, f"{task.task_id}: the wrong path passes the phone's check"
        assert status != "success", f"{task.task_id}: the judge calls the wrong path a success"


@pytest.mark.slow
def test_judge_recognises_the_reference_solutions(judge):
    """Recall: a reference solution the judge does not call a success can never be mined.  Measured
    when written: 162 of the 171 template x seed 0-2 solutions (the misses: a mute the chat page
    does not show, a route to an address carried from Contacts, 'add what it says to my Shop cart')."""
    missed = []
    tasks = [instantiate(t, s) for t in TASKS for s in SEEDS]
    for task in tasks:
        phone = VirtualPhone(seed=task.seed)
        obs = phone.reset(task)
        history: list[Step] = []
        for action in reference_solution(task, phone):
            assert phone.execute(action).ok
            history.append(Step(action, described(action, obs), obs))
            obs = phone.observe()
        if judge.outcome(task.intent, obs, history).status != "success":
            missed.append(task.task_id)
    assert len(missed) <= 0.06 * len(tasks), missed
