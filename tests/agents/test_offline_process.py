"""The offline JudgeAgent's process model separates right steps from wrong ones.

On seed-0 tasks (the shipped weights were warm-started on seeds 3-5), the screen after each
reference step is compared with the screens after the action scorer's best wrong options
there (what a search puts beside the right step): the learned process reward must rate the
wrong steps low enough that the search leaves them for the next-ranked sibling (below the
initial value 0.4 of the second-ranked child) while the right ones stay above it.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from environments.phone import TASKS, instantiate  # noqa: E402
from m2agents.offline import JUDGE_FEATURES, JUDGE_WEIGHTS  # noqa: E402
from m2core.agents import process_reward  # noqa: E402
from miner.search import SearchConfig, priors  # noqa: E402
from trainer.scorers import from_reference  # noqa: E402


def _reward(features: np.ndarray) -> float:
    lv = float(sum(JUDGE_WEIGHTS[n] * features[i] for i, n in enumerate(JUDGE_FEATURES)))
    return process_reward(lv, 0.0)


@pytest.mark.slow
def test_learned_process_reward_rates_wrong_steps_below_the_next_sibling():
    tasks = [instantiate(t, 0) for t in list(TASKS)[::4]]  # every fourth template, all apps
    data = from_reference(tasks, judge=True, judge_negatives=3)
    right = [_reward(s.features) for s in data.judge if s.label == 1]
    wrong = [_reward(s.features) for s in data.judge if s.label == 0]
    assert len(right) >= 20 and len(wrong) >= 20
    second = priors(SearchConfig(k=4), 4)[1]
    assert np.mean(wrong) < second < np.mean(right), (np.mean(wrong), second, np.mean(right))
    assert np.mean(right) - np.mean(wrong) >= 0.3
