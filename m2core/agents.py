"""The three agents of M²-Miner as small interfaces; backends implement them.

* :class:`InferAgent` proposes one candidate action per call; the search calls it K times,
  each time showing the earlier proposals so it does not repeat them (paper, A.2).
* :class:`OrchestraAgent` merges equivalent candidates and answers one multiple-choice
  question ("which of these is most likely to achieve the intent?"); the search asks it
  K-1 times to rank the candidates (paper, A.3).
* :class:`JudgeAgent` labels a node success / failure / intermediate (outcome model) and,
  for an intermediate node, gives the logits of "valid" and "invalid" (process model);
  the reward is ``softmax(logit_valid, logit_invalid)[valid]`` (paper, eq. 1).

Every answer carries its raw text and a :class:`Usage`, so the events record exactly what
each model said and what it cost.  Agents see observations and the path so far, never
the phone's ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Protocol, Sequence

from m2core.actions import Action
from m2core.environment import Observation

Status = Literal["success", "failure", "intermediate"]


@dataclass(frozen=True)
class Usage:
    """Cost of one model call (zero tokens for the offline backend, but still one call)."""

    calls: int = 1
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0

    def to_dict(self) -> dict:
        """The usage as a plain dict (calls, tokens, latency), as the log stores it."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class Step:
    """One executed step of the path from the root to the current node, with the screen it
    was taken on (agents must be pure functions of what they are given: a resumed search
    asks them again and must get the same answers)."""

    action: Action
    description: str
    observation: Observation | None = field(default=None, repr=False, compare=False)


@dataclass(frozen=True)
class Candidate:
    """One proposal of the InferAgent.  ``action`` is None when the output did not parse;
    ``error`` then says why (the search records it as an invalid candidate and goes on)."""

    raw: str
    action: Action | None
    backend: str
    description: str = ""  # the action in words, e.g. "click 'Route'"
    thought: str = ""
    error: str | None = None
    usage: Usage = field(default_factory=Usage)

    @property
    def valid(self) -> bool:
        """Whether the model's output parsed into an action."""
        return self.action is not None


@dataclass(frozen=True)
class Choice:
    """The answer to one multiple-choice ranking question: an index into the options."""

    index: int
    raw: str = ""
    usage: Usage = field(default_factory=Usage)


@dataclass(frozen=True)
class MergeResult:
    """Groups of equivalent candidate indices; each group's first index is kept."""

    groups: tuple[tuple[int, ...], ...]
    raw: str = ""
    usage: Usage = field(default_factory=Usage)


@dataclass(frozen=True)
class Outcome:
    status: Status
    rationale: str = ""
    raw: str = ""
    usage: Usage = field(default_factory=Usage)


@dataclass(frozen=True)
class ProcessJudgment:
    logit_valid: float
    logit_invalid: float
    rationale: str = ""
    raw: str = ""
    usage: Usage = field(default_factory=Usage)

    @property
    def reward(self) -> float:
        """The process reward: the softmax probability of "valid" over the two logits."""
        return process_reward(self.logit_valid, self.logit_invalid)


def process_reward(logit_valid: float, logit_invalid: float) -> float:
    """``exp(lv) / (exp(lv) + exp(li))``, computed stably."""
    d = logit_invalid - logit_valid
    if d > 0:
        e = math.exp(-d)
        return e / (1.0 + e)
    return 1.0 / (1.0 + math.exp(d))


class InferAgent(Protocol):
    name: str

    def propose(
        self,
        intent: str,
        observation: Observation,
        history: Sequence[Step],
        previous: Sequence[Candidate],
    ) -> Candidate:
        """Propose one next action for ``intent`` on this screen, given the candidates ``previous`` to it."""


class OrchestraAgent(Protocol):
    name: str

    def merge(
        self, intent: str, observation: Observation, candidates: Sequence[Candidate]
    ) -> MergeResult:
        """Group the candidates that do the same thing on this screen."""

    def choose(
        self,
        intent: str,
        observation: Observation,
        history: Sequence[Step],
        options: Sequence[Candidate],
    ) -> Choice:
        """Pick the option that best advances ``intent`` (an index into ``options``)."""


class JudgeAgent(Protocol):
    name: str

    def outcome(self, intent: str, observation: Observation, history: Sequence[Step]) -> Outcome:
        """Judge whether the path so far achieved ``intent``: success, failure or intermediate."""

    def process(
        self, intent: str, observation: Observation, history: Sequence[Step]
    ) -> ProcessJudgment:
        """Score the path's last step: the logits of "valid" and "invalid"."""


__all__ = [
    "Candidate",
    "Choice",
    "InferAgent",
    "JudgeAgent",
    "MergeResult",
    "OrchestraAgent",
    "Outcome",
    "ProcessJudgment",
    "Status",
    "Step",
    "Usage",
    "process_reward",
]
