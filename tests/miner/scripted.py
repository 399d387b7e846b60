"""Scripted agents: deterministic backends of the agent interfaces for constructed cases
(like mctx's golden tests drive a search with a fixed fake model)."""

from __future__ import annotations

from m2core.actions import ActionError, group_equivalent, parse_action
from m2core.agents import Candidate, Choice, MergeResult, Outcome, ProcessJudgment


class ScriptedInfer:
    """Answers from a list of raw outputs, in turn (cycling)."""

    def __init__(self, outputs, name="scripted-infer"):
        self.outputs = list(outputs)
        self.name = name
        self.calls = 0

    def propose(self, intent, observation, history, previous):
        raw = self.outputs[self.calls % len(self.outputs)]
        self.calls += 1
        try:
            action = parse_action(raw)
            return Candidate(raw=raw, action=action, backend=self.name, description=action.describe())
        except ActionError as err:
            return Candidate(raw=raw, action=None, backend=self.name, error=str(err))


class ScriptedOrchestra:
    """Merges by the action-equivalence test; prefers candidates by a list of action types."""

    name = "scripted-orchestra"

    def __init__(self, preference=("click", "type", "swipe", "system_button", "wait", "terminate")):
        self.preference = list(preference)
        self.queries = []

    def merge(self, intent, observation, candidates):
        groups = group_equivalent([c.action for c in candidates], observation.elements)
        return MergeResult(groups=groups, raw=str([list(g) for g in groups]))

    def choose(self, intent, observation, history, options):
        self.queries.append([o.action.action for o in options])
        ranks = [self.preference.index(o.action.action) if o.action.action in self.preference else 99 for o in options]
        return Choice(index=ranks.index(min(ranks)), raw=str(ranks))


class ScriptedJudge:
    """Success when the foreground app / a screen label says so; constant process logits."""

    name = "scripted-judge"

    def __init__(self, success_label=None, logits=(1.0, 0.0)):
        self.success_label = success_label
        self.logits = logits

    def outcome(self, intent, observation, history):
        labels = {e.label for e in observation.elements}
        if self.success_label and self.success_label in labels:
            return Outcome(status="success", rationale="label seen")
        return Outcome(status="intermediate")

    def process(self, intent, observation, history):
        return ProcessJudgment(logit_valid=self.logits[0], logit_invalid=self.logits[1])
