"""The recycling filter and the intent describer: offline backends, and model backends
that ask an OpenAI-compatible or transformers agent the ``recycle_filter`` /
``recycle_intent`` prompts through its ``ask(text, observation)``.

Offline filter (:class:`OfflineFilter`)
    Scores the :class:`~recycler.path_reading.PathReading` of the path, 0..1: 0.9 when the
    path's steps left a completed effect on screen (a switch flipped, a confirmation, a
    control that changed its label, a message shown as sent, a dialog confirmed, a value
    set, a result page) and the last screen still shows it; 0.6 for opening an app; 0.45 a
    search; 0.4 other navigation; then low scores for what is not worth keeping — an error
    on the last screen (0.1), the home screen (0.1), a form still being filled in (0.25), a
    loading screen (0.2), a path whose last screen it had already been on (a loop, 0.15) —
    and 0.15 off for each wasted step (no change, Back, back to a screen left earlier).

Offline describer (:class:`OfflineDescriber`)
    Writes the signs as one imperative ("Turn on Bluetooth", "Send \"hi\" to Rick", "Add
    USB-C cable to the cart"), several effects joined with ", then"; an effect whose
    object a later one names again is left out ("Play X" before "Like X").  A path without
    an effect gets the navigation it did ("Open Mail", "Search for Yoga mat in Shop",
    "Open Display in Settings").
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Mapping, Protocol

from m2agents import backends, qwen
from m2core import prompts
from m2core.agents import Step, Usage
from m2core.errors import ConfigError
from recycler.path_reading import CandidatePath, PathReading, norm, read_path

DEFAULT_MIN_SCORE = 0.5


@dataclass(frozen=True)
class FilterVerdict:
    score: float  # 0..1
    rationale: str = ""
    raw: str = ""
    usage: Usage = Usage()
    prompt: dict[str, str] | None = None


@dataclass(frozen=True)
class Description:
    intent: str
    raw: str = ""
    usage: Usage = Usage()
    prompt: dict[str, str] | None = None


class Filter(Protocol):
    name: str

    def score(self, traj: CandidatePath) -> FilterVerdict:
        """Score the path 0..1 by how clearly it achieves something worth an intent, with the reason."""


class Describer(Protocol):
    name: str

    def describe(self, traj: CandidatePath) -> Description:
        """The intent the path achieves, in words."""


_READINGS: dict[int, tuple[CandidatePath, PathReading]] = {}


def reading_of(traj: CandidatePath) -> PathReading:
    """The reading of a trajectory (the filter and the describer share the last one)."""
    hit = _READINGS.get(id(traj))
    if hit is not None and hit[0] is traj:
        return hit[1]
    r = read_path(traj)
    _READINGS.clear()
    _READINGS[id(traj)] = (traj, r)
    return r


# -- offline ----------------------------------------------------------------------------
class OfflineFilter:
    name = "offline-recycle-filter"

    def score(self, traj: CandidatePath) -> FilterVerdict:
        """Score the path's reading with :func:`filter_score` (no model)."""
        t0 = time.perf_counter()
        score, why = filter_score(reading_of(traj))
        raw = f"Rationale: {why}\nScore: {score * 10:.1f}"
        return FilterVerdict(score=score, rationale=why, raw=raw,
                             usage=Usage(calls=1, latency_s=time.perf_counter() - t0))


def filter_score(r: PathReading) -> tuple[float, str]:
    """(score 0..1, why) of a path's reading: low for dead ends, highest for effects, less per wasted step."""
    final = r.final
    effects = r.effects
    if final.home:
        return 0.1, "the path ends on the home screen"
    if r.error:
        return 0.1, f"the last screen shows an error ({r.error!r})"
    if r.loop:
        return 0.15, "the last screen is one the path had already been on (a loop)"
    if final.loading:
        return 0.2, "the last screen is still loading"
    if r.unsent:
        return 0.25, "a form is still being filled in (typed text not submitted)"
    if not r.signs:
        return 0.2, "no step changed anything a user would want"
    if r.unseen:
        i, label = r.unseen[0]
        return 0.3, f"step {i + 1} ({label!r}) changed what the page shows with no sign of what it did"
    last = r.signs[-1]
    if effects and last.effect:
        score, why = 0.9, f"the last screen shows the effect: {effects[-1].phrase}"
    elif effects:
        score, why = 0.45, f"the path did '{effects[-1].phrase}' and then moved on to an unrelated screen"
    elif r.returned:  # a loop, or a step that did something unseen and closed its page (a purchase)
        return 0.2, "the last step went back to a page the path had left, and no screen shows anything done"
    elif r.silent:
        i, label = r.silent[-1]
        return 0.3, f"step {i + 1} tapped {label!r} and no screen shows what it did: the path may have done more"
    elif r.awaiting:
        return 0.25, f"the last screen waits for a choice ({r.awaiting!r}): the action is not done"
    elif last.step != len(r.screens) - 2 or not r.moved:
        # a scroll, a tapped field, a tab that kept the title: the shorter path says the same
        return 0.3, f"the last step stayed on the page ({last.phrase}): the shorter path's intent"
    elif last.kind == "opened" and len(r.signs) == 1:
        score, why = 0.6, f"the path opens {final.app_name}"
    elif last.kind == "searched":
        score, why = 0.65, f"the path searches and shows the results ({last.phrase})"
    elif last.objects and len(last.objects) > 1:  # a page of the app, named: an item, a section
        score, why = 0.6, f"the path reaches a page of {final.app_name} ({last.phrase})"
    else:
        score, why = 0.4, f"navigation only ({last.phrase})"
    if r.wasted:
        score -= 0.15 * len(r.wasted)
        why += f"; {len(r.wasted)} wasted step(s): " + ", ".join(f"step {i + 1} {w}" for i, w in r.wasted[:3])
    return round(max(0.0, min(1.0, score)), 4), why


class OfflineDescriber:
    name = "offline-recycle-describer"

    def describe(self, traj: CandidatePath) -> Description:
        """The intent of the path's reading (:func:`describe_reading`; no model)."""
        t0 = time.perf_counter()
        intent = describe_reading(reading_of(traj))
        return Description(intent=intent, raw=f"Intent: {intent}",
                           usage=Usage(calls=1, latency_s=time.perf_counter() - t0))


def describe_reading(r: PathReading) -> str:
    """The intent a path's reading says it achieved: its effects joined by "then" (else its last sign)."""
    effects = r.effects
    if effects:
        kept = []
        for n, s in enumerate(effects):
            later = " ".join(norm(x.phrase) for x in effects[n + 1:])
            if later and s.objects and all(norm(o) in later for o in s.objects if o):
                continue  # a later effect names the same thing ("Play X" before "Like X")
            if any(norm(k.phrase) == norm(s.phrase) for k in kept):
                continue
            kept.append(s)
        phrases = [s.phrase for s in kept]
    elif r.signs:
        phrases = [r.signs[-1].phrase]
    else:
        return ""
    text = phrases[0] + "".join(f", then {p[:1].lower() + p[1:]}" for p in phrases[1:])
    return text[:1].upper() + text[1:]


# -- model backends ---------------------------------------------------------------------
def _history(traj: CandidatePath) -> list[Step]:
    return [Step(action=s.action, description=s.description, observation=traj.observations[i])
            for i, s in enumerate(traj.steps)]


class ModelFilter:
    """The ``recycle_filter`` prompt (score 0-10, scaled to 0..1) asked of a model agent."""

    def __init__(self, agent: Any) -> None:
        self.agent = agent
        self.name = f"{getattr(agent, 'name', type(agent).__name__)}:recycle_filter"

    def score(self, traj: CandidatePath) -> FilterVerdict:
        """Ask the model to score the path's steps out of 10 (0 when the answer has no score)."""
        p = prompts.load("recycle_filter")
        final = traj.observations[-1]
        text = p.render(steps=qwen.history_text(_history(traj), final))
        raw, usage = self.agent.ask(text, final)
        value = qwen.parse_score(raw)
        if value is None:
            return FilterVerdict(0.0, "no score in the answer; took 0", raw, usage, p.ref())
        rationale = next((ln.split(":", 1)[1].strip() for ln in raw.splitlines()
                          if ln.lower().startswith("rationale")), "")
        return FilterVerdict(round(value / 10.0, 4), rationale, raw, usage, p.ref())


class ModelDescriber:
    """The ``recycle_intent`` prompt asked of a model agent."""

    def __init__(self, agent: Any) -> None:
        self.agent = agent
        self.name = f"{getattr(agent, 'name', type(agent).__name__)}:recycle_intent"

    def describe(self, traj: CandidatePath) -> Description:
        """Ask the model for the intent the path's steps achieve."""
        p = prompts.load("recycle_intent")
        final = traj.observations[-1]
        raw, usage = self.agent.ask(p.render(steps=qwen.history_text(_history(traj), final)), final)
        return Description(qwen.parse_intent(raw), raw, usage, p.ref())


# -- factories --------------------------------------------------------------------------
def _model_agent(spec: Mapping[str, Any], seed: int, role: str):
    return backends.model_agent(spec, seed, f"recycle.{role}")


def make_filter(spec: Mapping[str, Any] | None = None, seed: int = 0) -> Filter:
    """The filter of ``spec`` (the offline one by default)."""
    spec = dict(spec or {"backend": "offline"})
    if spec.get("backend", "offline") == "offline":
        _no_options(spec, "filter")
        return OfflineFilter()
    return ModelFilter(_model_agent(spec, seed, "filter"))


def make_describer(spec: Mapping[str, Any] | None = None, seed: int = 0) -> Describer:
    """The describer of ``spec`` (the offline one by default)."""
    spec = dict(spec or {"backend": "offline"})
    if spec.get("backend", "offline") == "offline":
        _no_options(spec, "describer")
        return OfflineDescriber()
    return ModelDescriber(_model_agent(spec, seed, "describer"))


def _no_options(spec: Mapping[str, Any], role: str) -> None:
    extra = sorted(set(spec) - {"backend"})
    if extra:
        raise ConfigError(f"recycle.{role}: the offline backend takes no option {extra[0]!r}")


__all__ = ["DEFAULT_MIN_SCORE", "Description", "Describer", "Filter", "FilterVerdict", "ModelDescriber",
           "ModelFilter", "OfflineDescriber", "OfflineFilter", "describe_reading", "filter_score", "make_describer",
           "make_filter", "reading_of"]
