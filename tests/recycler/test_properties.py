"""Properties of the offline recycling backends over random walks on the virtual phone.

A walk starts on the home screen and taps what hypothesis picks among the tappable
elements of each screen (waiting through loading screens).  After every step the walk so far
is a candidate path: the offline filter scores it, the describer writes its intent, the
offline judge is asked, and the ground-truth rule (:func:`evaluation.recycling.judge_on`,
which the recycler never sees) says whether that intent names what the phone did.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from environments.phone import VirtualPhone, instantiate  # noqa: E402
from evaluation.recycling import judge_on  # noqa: E402
from m2agents.offline import OfflineJudgeAgent  # noqa: E402
from m2agents.offline.screen import is_chrome, is_key  # noqa: E402
from m2core.actions import Action  # noqa: E402
from m2core.agents import Step  # noqa: E402
from recycler.agents import DEFAULT_MIN_SCORE, describe_reading, filter_score  # noqa: E402
from recycler.path_reading import CandidatePath, PathStep, read_path, read_screen  # noqa: E402

JUDGE = OfflineJudgeAgent()


def _tappable(obs):
    return [e for e in obs.elements if e.clickable and e.label and e.enabled and not is_chrome(e) and not is_key(e)]


def walk(picks: list[int]):
    """Yield (candidate path, history, phone) after each step of the walk ``picks`` chooses."""
    phone = VirtualPhone(seed=0)
    obs = phone.reset(instantiate("settings.wifi", 0))  # any task: the walk starts on the home screen
    steps: list[PathStep] = []
    history: list[Step] = []
    observations = [obs]
    for pick in picks:
        options = _tappable(obs)
        if not options:
            break
        el = options[pick % len(options)]
        todo = [(Action(action="click", coordinate=el.center), f"click '{el.label}'")]
        for action, description in todo:
            phone.execute(action)
            history.append(Step(action=action, description=description, observation=obs))
            steps.append(PathStep(action, description))
            obs = phone.observe()
            observations.append(obs)
            if read_screen(obs).loading and len(todo) < 3:
                todo.append((Action(action="wait", time=2.0), "wait 2 s"))
        yield CandidatePath(tuple(steps), tuple(observations)), list(history), phone


@pytest.mark.slow
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.integers(min_value=0, max_value=40), min_size=1, max_size=6))
def test_what_the_filter_passes_and_the_judge_verifies_is_correct(picks):
    for traj, history, phone in walk(picks):
        reading = read_path(traj)
        score, why = filter_score(reading)
        if not reading.effects and (reading.awaiting or not reading.moved):
            # a dialog or menu waiting for a choice, a step that stayed on its page: never kept
            assert score < DEFAULT_MIN_SCORE, why
        intent = describe_reading(reading)
        if score < DEFAULT_MIN_SCORE or not intent:
            continue
        outcome = JUDGE.outcome(intent, traj.observations[-1], history)
        verdict = judge_on(phone, intent)
        # strict where the rule can be met at all: its on / off test reads the whole intent, so
        # two settings flipped opposite ways ("Turn on Wi-Fi, then turn off Location") fail it
        # whatever the wording; and an app may confirm on screen what it records no effect for
        # ("All conversations marked as read"; "Added to Workout" for a song already there), which
        # no reader of screens can tell (the bench measures those paths against the >= 90% target)
        unbacked = len(reading.effects) > len(verdict.effects)
        if outcome.status == "success" and len(verdict.effects) <= 1 and not unbacked:
            assert verdict.correct, (intent, [s.description for s in traj.steps], verdict.why)
