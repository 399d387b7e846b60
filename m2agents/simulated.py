"""The ``simulated`` backend: agents of set quality, to measure the search apart from the agents.

A real InferAgent, OrchestraAgent or JudgeAgent is as good as its model; how good the
*search* is cannot be read off a run with them.  These agents read the virtual phone's
ground truth through :class:`environments.phone.oracle.Oracle` (and nothing else) and are wrong
exactly as often as their parameters say (:class:`Quality`).  "Correct" is the oracle's
definition (the next step of the reference solution on its path; off it, a step back onto
it without losing progress; ``terminate`` once the task's check passes).

* **InferAgent** — each proposal is, with probability ``duplicate_rate`` (from the second
  on), an equivalent of an earlier one (the same element tapped at another point, or the
  same action again); otherwise a fresh action that is a correct step with probability
  ``hit_rate`` while no correct step has been offered at this node yet, and else a wrong
  element action not offered before.  So the K proposals of a node hold a correct step
  with probability ``1 - (1 - hit_rate)^(fresh proposals)``.
* **OrchestraAgent** — merges by element equivalence on the screen (what it is shown);
  each ranking question is answered with a correct option with probability
  ``ranking_accuracy`` when the options hold both kinds, else uniformly.
* **JudgeAgent** — outcome: a node where the task's check passes is called success with
  probability ``outcome_recall``; any other node with probability
  ``outcome_recall * (1 - outcome_precision) / outcome_precision``, which is the rate that
  gives precision ``outcome_precision`` on a set with as many successes as not (in a search,
  where most nodes are not successes, the measured precision is lower: the bench reports
  it).  Process: the reward of a correct step is drawn from N(``reward_correct``,
  ``reward_noise``), of a wrong one from N(``reward_wrong``, ``reward_noise``), clipped to
  [0.001, 0.999] and given as the logits of "valid" and "invalid".

Every answer is a pure function of the inputs and the seed (a resumed search asks again
and gets the same answer).  The backend needs no model, so a search runs at hundreds of
iterations a second.  It works only on the virtual phone; trees mined with it are marked
(``agents.simulated`` in ``tree_started``) and never reach an export, recycling or training
unless ``--include-simulated`` says so.
"""

from __future__ import annotations

import hashlib
import math
import random
from dataclasses import asdict, dataclass, fields
from typing import Any, Sequence

from environments.phone.oracle import Oracle, OracleError, Situation
from m2core.actions import Action, equivalent, format_action, group_equivalent
from m2core.agents import Candidate, Choice, MergeResult, Outcome, ProcessJudgment, Step, Usage
from m2core.environment import Observation, element_at
from m2core.errors import ConfigError

NAME = "simulated"


@dataclass(frozen=True)
class Quality:
    """How good the simulated agents are (see the module docstring for each parameter)."""

    hit_rate: float = 0.5
    duplicate_rate: float = 0.2
    ranking_accuracy: float = 0.8
    outcome_precision: float = 0.999
    outcome_recall: float = 0.95
    reward_correct: float = 0.8
    reward_wrong: float = 0.3
    reward_noise: float = 0.15

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                raise ValueError(f"{f.name} must be a number, not {v!r}")
            if f.name == "reward_noise":
                if v < 0:
                    raise ValueError("reward_noise must not be negative")
            elif not 0.0 <= v <= 1.0:
                raise ValueError(f"{f.name} must lie in [0, 1], not {v}")
        if self.outcome_precision <= 0.0:
            raise ValueError("outcome_precision must be above 0")

    @property
    def false_success_rate(self) -> float:
        """P(judge says success | the check does not pass)."""
        return min(1.0, self.outcome_recall * (1.0 - self.outcome_precision) / self.outcome_precision)

    def to_dict(self) -> dict[str, float]:
        """The quality's rates as a dict."""
        return asdict(self)


KEYS = {
    "infer": ("hit_rate", "duplicate_rate"),
    "orchestra": ("ranking_accuracy",),
    "judge": ("outcome_precision", "outcome_recall", "reward_correct", "reward_wrong", "reward_noise"),
}


def _rng(seed: int, *parts: Any) -> random.Random:
    h = hashlib.sha256(repr((seed, *parts)).encode()).digest()
    return random.Random(int.from_bytes(h[:8], "big"))


def _path(history: Sequence[Step]) -> tuple[Action, ...]:
    return tuple(s.action for s in history)


def _key(actions: Sequence[Action]) -> tuple:
    return tuple(format_action(a) for a in actions)


class _Simulated:
    name = NAME
    role = ""
    simulated = True  # trees mined with it are marked and kept out of datasets by default

    def __init__(self, oracle: Oracle, quality: Quality = Quality(), seed: int = 0) -> None:
        self.oracle = oracle
        self.quality = quality
        self.seed = seed

    def describe(self) -> dict[str, Any]:
        q = self.quality.to_dict()
        return {"backend": NAME, "quality": {k: q[k] for k in KEYS[self.role]}}

    def _at(self, observation: Observation, path: tuple[Action, ...]) -> Situation:
        sit = self.oracle.at(path)
        if observation.foreground_app != sit.package:
            raise RuntimeError("the simulated agent was shown a screen its history does not lead to")
        return sit


class SimulatedInferAgent(_Simulated):
    role = "infer"

    def propose(self, intent: str, observation: Observation, history: Sequence[Step],
                previous: Sequence[Candidate]) -> Candidate:
        """A seeded candidate: a duplicate, the oracle's correct step, or a wrong one, at the quality's rates."""
        path = _path(history)
        sit = self._at(observation, path)
        q = self.quality
        rng = _rng(self.seed, "propose", intent, _key(path), [c.raw for c in previous])
        earlier = [c for c in previous if c.action is not None]
        if earlier and rng.random() < q.duplicate_rate:
            return self._candidate(self._duplicate(sit, rng.choice(earlier).action, rng))
        if rng.random() < q.hit_rate and not any(self.oracle.is_correct(sit, c.action) for c in earlier):
            right = self.oracle.correct_step(sit)
            if right is not None:
                return self._candidate(right)
        return self._candidate(self._wrong(sit, earlier, rng))

    def _candidate(self, action: Action) -> Candidate:
        return Candidate(raw=format_action(action), action=action, backend=NAME, description=action.describe(),
                         usage=Usage(calls=1))

    def _wrong(self, sit: Situation, earlier: Sequence[Candidate], rng: random.Random) -> Action:
        moves = self.oracle.moves(sit)
        rng.shuffle(moves)
        for m in moves:
            if not any(equivalent(m, c.action, sit.elements) for c in earlier) and not self.oracle.is_correct(sit, m):
                return m
        # nothing wrong is left to offer: repeat an earlier wrong proposal, else wait
        for c in earlier:
            if not self.oracle.is_correct(sit, c.action):
                return c.action
        return Action(action="wait", time=1.0)

    def _duplicate(self, sit: Situation, action: Action, rng: random.Random) -> Action:
        """The same element at another point (an equivalent action the OrchestraAgent must merge)."""
        if action.action not in ("click", "long_press"):
            return action
        want = "long_clickable" if action.action == "long_press" else "clickable"
        el = element_at(sit.elements, *action.coordinate, want=want)
        if el is None:
            return action
        left, t, r, b = el.bounds
        for _ in range(12):
            x = rng.randint(left + (r - left) // 5, r - 1 - (r - left) // 5)
            y = rng.randint(t + (b - t) // 5, b - 1 - (b - t) // 5)
            if (x, y) != tuple(action.coordinate) and self.oracle.same_element(sit, action, (x, y)):
                return Action(action=action.action, coordinate=(x, y), time=action.time)
        return action


class SimulatedOrchestraAgent(_Simulated):
    role = "orchestra"

    def merge(self, intent: str, observation: Observation, candidates: Sequence[Candidate]) -> MergeResult:
        """Group the candidates whose actions are equivalent on this screen."""
        groups = group_equivalent([c.action for c in candidates], observation.elements)
        return MergeResult(groups=groups, raw=str([list(g) for g in groups]), usage=Usage(calls=1))

    def choose(self, intent: str, observation: Observation, history: Sequence[Step],
               options: Sequence[Candidate]) -> Choice:
        """A correct option at the quality's ranking accuracy, else a wrong one (seeded)."""
        path = _path(history)
        sit = self._at(observation, path)
        right = [i for i, o in enumerate(options) if self.oracle.is_correct(sit, o.action)]
        wrong = [i for i in range(len(options)) if i not in right]
        rng = _rng(self.seed, "choose", intent, _key(path), [o.raw for o in options])
        if right and wrong:
            pick = rng.choice(right) if rng.random() < self.quality.ranking_accuracy else rng.choice(wrong)
        else:
            pick = rng.randrange(len(options))
        return Choice(index=pick, raw=str(pick), usage=Usage(calls=1))


class SimulatedJudgeAgent(_Simulated):
    role = "judge"

    def outcome(self, intent: str, observation: Observation, history: Sequence[Step]) -> Outcome:
        """Success at the quality's recall on a solved task (its false-success rate otherwise), seeded."""
        path = _path(history)
        sit = self._at(observation, path)
        q = self.quality
        rng = _rng(self.seed, "outcome", intent, _key(path))
        says = rng.random() < (q.outcome_recall if sit.success else q.false_success_rate)
        return Outcome(status="success" if says else "intermediate", raw="success" if says else "intermediate",
                       usage=Usage(calls=1))

    def process(self, intent: str, observation: Observation, history: Sequence[Step]) -> ProcessJudgment:
        """A noisy reward around the quality's mean for a correct or wrong last step, as a logit."""
        path = _path(history)
        self._at(observation, path)
        q = self.quality
        correct = bool(path) and self.oracle.is_correct(path[:-1], path[-1])
        rng = _rng(self.seed, "process", intent, _key(path))
        r = rng.gauss(q.reward_correct if correct else q.reward_wrong, q.reward_noise)
        r = min(0.999, max(0.001, r))
        return ProcessJudgment(logit_valid=math.log(r / (1.0 - r)), logit_invalid=0.0,
                               raw="valid" if correct else "invalid", usage=Usage(calls=1))


ROLES = {"infer": SimulatedInferAgent, "orchestra": SimulatedOrchestraAgent, "judge": SimulatedJudgeAgent}


def make_agent(role: str, spec: dict[str, Any], seed: int, oracle: Oracle):
    """The simulated agent for ``role`` from its config table (``backend = "simulated"``)."""
    opts = {k: v for k, v in spec.items() if k not in ("backend", "count")}
    bad = set(opts) - set(KEYS[role])
    if bad:
        raise ValueError(f"unknown key {sorted(bad)[0]!r} for the simulated {role} agent; "
                         f"expected {', '.join(KEYS[role])}")
    return ROLES[role](oracle, Quality(**opts), seed)


_ORACLES: dict[int, Oracle] = {}  # one oracle per environment, shared by its simulated agents


def agent_on(role: str, spec: dict[str, Any], seed: int, env) -> Any:
    """The simulated agent for ``role`` reading ``env``'s ground truth (a virtual phone's)."""
    if env is None:
        raise ConfigError(f"agents.{role}: the simulated backend needs the environment it reads "
                          "(build_agents(cfg, env))")
    try:
        oracle = _ORACLES.get(id(env))
        if oracle is None or oracle.phone is not env:
            oracle = _ORACLES[id(env)] = Oracle(env)
        return make_agent(role, spec, seed, oracle)
    except OracleError:
        raise ConfigError(f"agents.{role}: the simulated backend reads the virtual phone's ground truth; "
                          f"it cannot drive {getattr(env, 'name', type(env).__name__)!r}") from None
    except (TypeError, ValueError) as err:
        raise ConfigError(f"agents.{role}: {err}") from None


def is_simulated(agents: dict[str, Any] | None) -> bool:
    """Did the tree whose ``tree_started.agents`` this is use a simulated agent?"""
    return bool((agents or {}).get("simulated"))


# the loopback model server stands in for a model with these agents, through this one door
__all__ = ["KEYS", "NAME", "Oracle", "OracleError", "Quality", "SimulatedInferAgent", "SimulatedJudgeAgent",
           "SimulatedOrchestraAgent",
           "agent_on", "is_simulated", "make_agent"]
