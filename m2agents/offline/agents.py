"""The offline InferAgent, OrchestraAgent and JudgeAgent: pure functions of what they are
shown (the intent, the observation's UI tree, the path), scored with a real sentence
embedder and the linear scorers of :mod:`~m2agents.offline.features`.
"""

from __future__ import annotations

import hashlib
import math
import random
import re
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

from m2agents.embedding import Embedder, get_embedder
from m2agents.offline.context import Context
from m2agents.offline.features import (
    FEATURES,
    JUDGE_FEATURES,
    JUDGE_HIDDEN,
    JUDGE_WEIGHTS,
    ResidualScorer,
    Scorer,
    default_scorer,
)
from m2agents.offline.intent import STOP, norm, parse_intent
from m2agents.offline.options import Option, describe, enumerate_options, option_for_action, shorten, swipe
from m2agents.offline.outcome import Assessment, assess
from m2agents.offline.screen import element_label, field_label, read_screen, tap_point
from m2core.actions import Action, equivalent, format_action, group_equivalent
from m2core.agents import Candidate, Choice, MergeResult, Outcome, ProcessJudgment, Step, Usage
from m2core.environment import Observation


def _stable_seed(*parts: object) -> int:
    h = hashlib.sha256("\x1f".join(map(str, parts)).encode()).digest()
    return int.from_bytes(h[:8], "big")


@dataclass
class _Reading:
    """One decision's reading: its context, the judge's assessment and the options with their
    feature matrix (filled on first use).  ``keep`` holds the observations whose ids key it."""

    ctx: Context
    keep: tuple
    judged: Assessment | None = None
    options: list[Option] | None = None
    matrix: np.ndarray | None = None


# A pure cache: the K proposals, the K-1 ranking questions and the judge's two questions at one
# node all read the same screen and path; reading them once keeps an iteration cheap.
_READINGS: "OrderedDict[tuple, _Reading]" = OrderedDict()
_READINGS_SIZE = 16


class _OfflineBase:
    def __init__(self, embedder: Embedder | None = None):
        self._embedder = embedder

    @property
    def embedder(self) -> Embedder:
        if self._embedder is None:
            self._embedder = get_embedder()
        return self._embedder

    def _context(self, intent: str, obs: Observation, history: Sequence[Step]) -> Context:
        return self._reading(intent, obs, history).ctx

    def _reading(self, intent: str, obs: Observation, history: Sequence[Step]) -> _Reading:
        key = (id(self.embedder), intent, id(obs),
               tuple((id(s.observation), s.action, s.description) for s in history))
        got = _READINGS.get(key)
        if got is not None:
            _READINGS.move_to_end(key)
            return got
        ctx = Context(
            intent=parse_intent(intent),
            screen=read_screen(obs),
            history=list(history),
            path=[read_screen(s.observation) if s.observation is not None else None for s in history],
            embedder=self.embedder,
        )
        got = _READINGS[key] = _Reading(ctx, keep=(obs, *(s.observation for s in history)))
        while len(_READINGS) > _READINGS_SIZE:
            _READINGS.popitem(last=False)
        return got

    def _assessed(self, r: _Reading) -> Assessment:
        if r.judged is None:
            r.judged = assess(r.ctx)
        return r.judged

    def _scored(self, r: _Reading, scorer: Scorer) -> tuple[list[Option], np.ndarray, Assessment]:
        judged = self._assessed(r)
        if r.options is None:
            r.options = enumerate_options(r.ctx, judged.done)
            r.matrix = np.stack([o.vector() for o in r.options]) if r.options else np.zeros((0, len(FEATURES)))
        scores = scorer(r.matrix) if r.options else np.zeros(0)
        return r.options, np.asarray(scores, dtype=np.float64), judged


Policy = Literal["scored", "random"]


class OfflineInferAgent(_OfflineBase):
    """Propose the best action (by :data:`WEIGHTS`) not equivalent to any earlier candidate.

    ``policy="random"`` makes the vanilla-MCTS expansion policy instead: uniform over the
    screen's plain actions (click a clickable, swipe a list, type an intent value into the
    focused field, Back).  ``temperature > 0`` samples the scored policy instead of taking
    its maximum (diversity across several offline InferAgents with different seeds).
    """

    def __init__(
        self,
        seed: int = 0,
        *,
        policy: Policy = "scored",
        temperature: float = 0.0,
        scorer: Scorer | None = None,
        name: str | None = None,
        embedder: Embedder | None = None,
    ):
        if policy not in ("scored", "random"):
            raise ValueError(f"policy must be 'scored' or 'random', not {policy!r}")
        if temperature < 0 or not math.isfinite(temperature):
            raise ValueError("temperature must be a finite number >= 0")
        super().__init__(embedder)
        self.seed = seed
        self.policy = policy
        self.temperature = temperature
        self.scorer: Scorer = scorer if scorer is not None else default_scorer()
        self.name = name or ("offline-random" if policy == "random" else "offline-infer")

    def propose(
        self,
        intent: str,
        observation: Observation,
        history: Sequence[Step],
        previous: Sequence[Candidate],
    ) -> Candidate:
        """The best-scoring option not equivalent to ``previous`` (sampled at a temperature; random by policy)."""
        t0 = time.perf_counter()
        reading = self._reading(intent, observation, history)
        ctx = reading.ctx
        rng = random.Random(_stable_seed(self.seed, self.policy, intent, ctx.screen.hash,
                                         *(format_action(s.action) for s in history), len(previous)))
        els = observation.elements
        taken = [c.action for c in previous if c.action is not None]
        if self.policy == "random":
            options = [o for o in _plain_options(ctx, rng) if not any(equivalent(o.action, p, els) for p in taken)]
            pick = rng.choice(options) if options else None
            thought = "I pick one of the screen's actions at random." if pick else ""
        else:
            options, scores, _ = self._scored(reading, self.scorer)
            keep = [i for i, o in enumerate(options) if not any(equivalent(o.action, p, els) for p in taken)]
            pick = None
            if keep:
                s = scores[keep] - REPEAT_PENALTY * np.array([_repeats(options[i].action, taken) for i in keep])
                if self.temperature > 0:
                    z = (s - s.max()) / self.temperature
                    w = np.exp(z)
                    i = keep[_weighted_index(rng, w / w.sum())]
                else:
                    # ties: a seeded, stable jitter far below any real difference
                    jitter = np.array([rng.random() for _ in keep]) * 1e-9
                    i = keep[int(np.argmax(s + jitter))]
                pick = options[i]
                thought = _thought(pick, ctx)
        latency = time.perf_counter() - t0
        usage = Usage(calls=1, latency_s=latency)
        if pick is None:
            return Candidate(
                raw="Thought: every action I can see on this screen has been proposed already.",
                action=None,
                backend=self.name,
                error="no action left that is not equivalent to an earlier candidate",
                usage=usage,
            )
        raw = f"Thought: {thought}\n{format_action(pick.action)}"
        return Candidate(raw=raw, action=pick.action, backend=self.name, description=pick.description,
                         thought=thought, usage=usage)

    def rank(self, intent: str, observation: Observation, history: Sequence[Step]) -> list[tuple[Option, float]]:
        """Every option on the screen with its score, best first (for inspection and training)."""
        options, scores, _ = self._scored(self._reading(intent, observation, history), self.scorer)
        order = sorted(range(len(options)), key=lambda i: -scores[i])
        return [(options[i], float(scores[i])) for i in order]


# Several proposals of one kind of move (type a value into the focused field, each with
# another text; scroll one list each way; terminate either way) crowd out the screen's other
# moves when a search asks for K of them: the paper gets its K from distinct models, so that
# they differ.  Each earlier candidate of the same kind lowers an option's score by this much.
REPEAT_PENALTY = 2.0


def _repeats(action: Action, taken: Sequence[Action]) -> int:
    """How many earlier candidates make the same kind of move as ``action`` without being
    equivalent to it: typing into the focused field (whatever the text), a swipe (any
    direction), a terminate (either status).  Taps on different elements are different moves."""
    kind = action.action
    if kind not in ("type", "swipe", "terminate"):
        return 0
    return sum(1 for p in taken if p.action == kind)


def _weighted_index(rng: random.Random, p: np.ndarray) -> int:
    r, acc = rng.random(), 0.0
    for i, pi in enumerate(p):
        acc += float(pi)
        if r < acc:
            return i
    return len(p) - 1


def _plain_options(ctx: Context, rng: random.Random) -> list[Option]:
    """The random policy's action set: clicks, swipes on lists, typing into the focused field, Back."""
    scr = ctx.screen
    els = scr.elements
    out: list[Option] = []
    for el, label in scr.clickables:
        p = tap_point(el, els, "clickable" if el.clickable else "editable")
        if p is None or not (0 <= p[0] < scr.width and 0 <= p[1] < scr.height):
            continue
        a = Action(action="click", coordinate=p)
        if not any(equivalent(a, o.action, els) for o in out):
            out.append(Option(a, describe(a, label), label, {}))
    for el in scr.scrollables:
        for d in ("up", "down", "left", "right"):
            a = swipe(el, d)
            out.append(Option(a, describe(a, element_label(el, els) or "list"), "", {}))
    if scr.focused is not None:
        pool = [v.text for v in ctx.intent.values] or [
            w for w in re.findall(r"[A-Za-z0-9]+", ctx.intent.text) if w.casefold() not in STOP]
        pool = [t for t in pool if norm(t) != norm(scr.focused.text)]
        if pool:
            a = Action(action="type", text=rng.choice(pool))
            out.append(Option(a, describe(a, field_name=field_label(scr.focused)), a.text or "", {}))
    if not scr.home:
        a = Action(action="system_button", button="Back")
        out.append(Option(a, "press Back", "Back", {}))
    return out


def _thought(o: Option, ctx: Context) -> str:
    f = o.features
    a = o.action.action
    if o.why:
        return f"I should type into the focused field: {o.why}."
    if f.get("loading"):
        return "The screen is still loading; I should wait."
    if a == "terminate":
        return ("The screen shows the task is done." if o.action.status == "success"
                else "Nothing here can achieve the task.")
    if a == "open":
        return f"The task needs the {o.target} app, and no icon for it is on this screen."
    if a == "swipe":
        return "What the task needs is not visible; I should scroll the list."
    if a == "system_button" and o.action.button == "Back":
        return "This screen does not look relevant to the task; I should go back."
    if a == "system_button" and o.action.button == "Enter":
        return "The field holds what the task asks for; I should submit it."
    if a in ("click", "long_press"):
        verb = "long-press" if a == "long_press" else "tap"
        if f.get("toggle"):
            return f"The task asks to switch '{shorten(o.target)}'; I should {verb} it."
        if f.get("submit", 0) > 0.5:
            return f"The task's values are entered; I should {verb} '{shorten(o.target)}' to confirm."
        if f.get("field_fit", 0) > 0:
            return f"I should {verb} the '{shorten(o.target)}' field to enter the task's value."
        return f"'{shorten(o.target)}' is the element on this screen closest to the task; I should {verb} it."
    return f"I should {o.description}."


class OfflineOrchestraAgent(_OfflineBase):
    """Merge equivalent candidates; answer "which option is most likely to achieve the intent?"
    with the InferAgent's scoring."""

    name = "offline-orchestra"

    def __init__(self, *, scorer: Scorer | None = None, embedder: Embedder | None = None):
        super().__init__(embedder)
        self.scorer: Scorer = scorer if scorer is not None else default_scorer()

    def merge(self, intent: str, observation: Observation, candidates: Sequence[Candidate]) -> MergeResult:
        """Group the candidates whose actions are equivalent on this screen (no model involved)."""
        t0 = time.perf_counter()
        groups = group_equivalent([c.action for c in candidates], observation.elements)
        raw = "\n".join(
            f"group {n + 1}: " + ", ".join(f"[{i}] {candidates[i].description or _raw_head(candidates[i])}" for i in g)
            for n, g in enumerate(groups)
        )
        return MergeResult(groups=groups, raw=raw,
                           usage=Usage(calls=1, latency_s=time.perf_counter() - t0))

    def choose(self, intent: str, observation: Observation, history: Sequence[Step],
               options: Sequence[Candidate]) -> Choice:
        """The option the scorer rates highest (the earliest on ties), as a letter answer."""
        t0 = time.perf_counter()
        if not options:
            raise ValueError("choose needs at least one option")
        scores = self.scores(intent, observation, history, options)
        best = int(np.argmax(scores))  # ties: the earliest option
        letter = _letter(best)
        raw = f"Answer: ({letter}) {options[best].description or _raw_head(options[best])}"
        return Choice(index=best, raw=raw, usage=Usage(calls=1, latency_s=time.perf_counter() - t0))

    def scores(self, intent: str, observation: Observation, history: Sequence[Step],
               options: Sequence[Candidate]) -> np.ndarray:
        """The score of each option (``-inf`` for an invalid one)."""
        reading = self._reading(intent, observation, history)
        ctx = reading.ctx
        enumerated, _, _ = self._scored(reading, self.scorer)
        out = np.full(len(options), -np.inf)
        valid = [(i, c.action) for i, c in enumerate(options) if c.action is not None]
        if valid:
            opts = [option_for_action(a, ctx, enumerated) for _, a in valid]
            s = self.scorer(np.stack([o.vector() for o in opts]))
            for (i, _), si in zip(valid, s):
                out[i] = float(si)
        return out


def _letter(i: int) -> str:
    return chr(ord("A") + i) if i < 26 else str(i + 1)


def _raw_head(c: Candidate) -> str:
    return (c.raw or "").strip().splitlines()[-1][:60] if c.raw else "(empty)"


class OfflineJudgeAgent(_OfflineBase):
    """Outcome from confirmation / error cues and the intent's values on screen; process reward
    from how close the screen and the path are to the intent."""

    name = "offline-judge"

    def __init__(self, *, weights: dict[str, float] | None = None, hidden: dict[str, list] | None = None,
                 embedder: Embedder | None = None, scorer: Scorer | None = None):
        super().__init__(embedder)
        # the action scorer, to read how sensible the last step was where it was taken
        self.scorer: Scorer = scorer if scorer is not None else default_scorer()
        if weights is None:  # the shipped process model (and its hidden layer, when it was learned with one)
            w, hidden = JUDGE_WEIGHTS, JUDGE_HIDDEN
        else:
            w = weights
        unknown = set(w) - set(JUDGE_FEATURES)
        if unknown:
            raise ValueError(f"unknown judge feature(s): {', '.join(sorted(unknown))}")
        self.weights = {n: float(w.get(n, 0.0)) for n in JUDGE_FEATURES}
        # the process logit: the weighted sum of the features, plus the hidden layer's share
        self.process_model = ResidualScorer(self.weights, hidden, JUDGE_FEATURES)

    def outcome(self, intent: str, observation: Observation, history: Sequence[Step]) -> Outcome:
        """The outcome model's status of the path (:func:`~m2agents.offline.outcome.assess`)."""
        t0 = time.perf_counter()
        a = self._assessed(self._reading(intent, observation, history))
        raw = f"Status: {a.status}\nReason: {a.rationale}"
        return Outcome(status=a.status, rationale=a.rationale, raw=raw,
                       usage=Usage(calls=1, latency_s=time.perf_counter() - t0))

    def _features(self, intent: str, observation: Observation, history: Sequence[Step]) -> dict[str, float]:
        reading = self._reading(intent, observation, history)
        a = self._assessed(reading)
        return {**a.features, **self._policy(intent, history, reading)}

    def _policy(self, intent: str, history: Sequence[Step], reading: _Reading) -> dict[str, float]:
        """How the action scorer saw the last step: its softmax probability among the options of
        the screen it was taken on (a step the scorer would have taken is on track until the
        screens say otherwise), whether it was the first choice, and how well the best option
        here scores against the best there (a step onto a screen that affords a fitting next
        step is promising; one onto a screen with nothing fitting is not)."""
        if not history or history[-1].observation is None:
            return {}
        last = history[-1]
        parent = self._reading(intent, last.observation, history[:-1])
        options, scores, _ = self._scored(parent, self.scorer)
        if not options:
            return {}
        mine = option_for_action(last.action, parent.ctx, options)
        s = float(self.scorer(mine.vector()[None, :])[0])
        z = np.exp(np.concatenate([scores, [s]]) - max(float(scores.max()), s))
        out = {"policy": float(z[-1] / (z[:-1].sum() + (0.0 if any(o is mine for o in options) else z[-1]))),
               "policy_top": float(s >= float(scores.max()) - 1e-6)}
        here, here_scores, judged = self._scored(reading, self.scorer)
        if here and judged.status == "intermediate":
            # the next step's best plain option (not Back, Home, wait or terminate)
            plain = [float(x) for o, x in zip(here, here_scores)
                     if o.action.action not in ("terminate", "wait") and not (
                         o.action.action == "system_button" and o.action.button in ("Back", "Home"))]
            if plain:
                best = max(plain)
                out["ahead"] = math.tanh(best / 3.0)
                out["lookahead"] = math.tanh((best - float(scores.max())) / 3.0)
        return out

    def features(self, intent: str, observation: Observation, history: Sequence[Step]) -> np.ndarray:
        """The process model's feature vector (over ``JUDGE_FEATURES``): what its logit weighs."""
        f = self._features(intent, observation, history)
        return np.array([f.get(n, 0.0) for n in JUDGE_FEATURES], dtype=np.float32)

    def process(self, intent: str, observation: Observation, history: Sequence[Step]) -> ProcessJudgment:
        """The process model's logit for the last step, with the three features that weigh most."""
        t0 = time.perf_counter()
        f = self._features(intent, observation, history)
        lv = float(self.process_model(np.array([[f.get(n, 0.0) for n in JUDGE_FEATURES]], dtype=np.float32))[0])
        top = sorted(((self.weights[n] * f.get(n, 0.0), n) for n in JUDGE_FEATURES if n != "bias"),
                     key=lambda p: -abs(p[0]))[:3]
        rationale = ", ".join(f"{n} {v:+.2f}" for v, n in top)
        raw = f"{'valid' if lv >= 0 else 'invalid'}\n({rationale})"
        return ProcessJudgment(logit_valid=float(lv), logit_invalid=0.0, rationale=rationale, raw=raw,
                               usage=Usage(calls=1, latency_s=time.perf_counter() - t0))


def offline_agents(seed: int = 0, *,
                   policy: Policy = "scored") -> tuple[OfflineInferAgent, OfflineOrchestraAgent, OfflineJudgeAgent]:
    """The three offline agents sharing one embedder."""
    embedder = get_embedder()
    return (
        OfflineInferAgent(seed, policy=policy, embedder=embedder),
        OfflineOrchestraAgent(embedder=embedder),
        OfflineJudgeAgent(embedder=embedder),
    )


__all__ = [
    "OfflineInferAgent",
    "OfflineJudgeAgent",
    "OfflineOrchestraAgent",
    "REPEAT_PENALTY",
    "offline_agents",
]
