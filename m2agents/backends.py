"""The agent backends, by the name a config table gives (``backend = "..."``): the one place
that turns ``(role, table)`` into an agent, for mining, recycling and evaluation alike.

    offline       the default: CPU, no server (``m2agents.offline``); ``scorer = FILE``
                  loads a trained scorer (:mod:`m2agents.scorer_file`)
    random        the offline InferAgent proposing at random (the vanilla baseline's); infer only
    simulated     agents of set quality reading the virtual phone's ground truth (needs the env)
    openai        an OpenAI-compatible server (``m2agents.openai_backend``)
    transformers  a local Qwen2.5-VL directory (``m2agents.hf_backend``)

A ``[agents.judge]`` table of a model backend may hold a ``process`` sub-table with its own
model backend: the paper's outcome model is the 72B, its process model the trained 7B
(:class:`SplitJudgeAgent`).
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

from m2agents import hf_backend, offline, openai_backend, scorer_file, simulated
from m2agents.embedding import get_embedder
from m2core.agents import Step
from m2core.environment import Observation
from m2core.errors import ConfigError

ROLES = ("infer", "orchestra", "judge")
# model backends: they answer free-form prompts (``ask``) and can judge the process separately
MODEL_BACKENDS: dict[str, Callable[[str, Mapping[str, Any], int], Any]] = {
    "openai": openai_backend.make_agent,
    "transformers": hf_backend.make_agent,
}
BACKENDS = ("offline", "random", "openai", "transformers", "simulated")


def check_spec(spec: Any, role: str, where: str) -> None:
    """What can be checked of an ``[agents.ROLE]`` table before anything is built."""
    if not isinstance(spec, dict) or "backend" not in spec:
        raise ConfigError(f"{where}: agents.{role} needs a backend, e.g. backend = \"offline\"")
    if spec["backend"] not in BACKENDS:
        raise ConfigError(f"{where}: agents.{role}: unknown backend {spec['backend']!r}; "
                          f"expected one of {', '.join(BACKENDS)}")
    if spec["backend"] == "random" and role != "infer":
        raise ConfigError(f"{where}: the random backend is only an InferAgent (the vanilla baseline's)")
    if spec["backend"] == "simulated":
        bad = set(spec) - {"backend", "count", *simulated.KEYS[role]}
        if bad:
            raise ConfigError(f"{where}: agents.{role}: unknown key {sorted(bad)[0]!r} for the simulated backend; "
                              f"expected {', '.join(simulated.KEYS[role])}")
        try:
            simulated.Quality(**{k: v for k, v in spec.items() if k in simulated.KEYS[role]})
        except (TypeError, ValueError) as err:
            raise ConfigError(f"{where}: agents.{role}: {err}") from None


def make_agent(role: str, spec: Mapping[str, Any], seed: int, env=None):
    """The agent for ``role`` (infer, orchestra, judge) from its config table; the simulated
    backend also needs the environment (a virtual phone: its agents read what really happened on it)."""
    backend = spec["backend"]
    if backend == "simulated":
        return simulated.agent_on(role, dict(spec), seed, env)
    if backend in ("offline", "random"):
        return _offline_agent(role, dict(spec), seed)
    if backend not in MODEL_BACKENDS:
        raise ConfigError(f"agents.{role}: unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")
    if role == "judge" and "process" in spec:
        return _split_judge(spec, seed)
    return MODEL_BACKENDS[backend](role, spec, seed)


def model_agent(spec: Mapping[str, Any], seed: int, where: str):
    """A model backend's agent that answers free-form prompts (``ask``): the recycler's
    filter and describer.  ``where`` names the table in messages."""
    if spec.get("backend") not in MODEL_BACKENDS:
        raise ConfigError(f"{where}: unknown backend {spec.get('backend')!r}; expected offline, "
                          f"{' or '.join(MODEL_BACKENDS)}")
    agent = make_agent("judge", dict(spec), seed)
    if not hasattr(agent, "ask"):
        raise ConfigError(f"{where}: the {spec['backend']} agent cannot answer free-form prompts")
    return agent


# -- offline --------------------------------------------------------------------------------
def _offline_agent(role: str, spec: dict[str, Any], seed: int):
    opts = {k: v for k, v in spec.items() if k not in ("backend", "count")}
    embedder = get_embedder()  # one model per process, shared by the offline agents
    if isinstance(opts.get("scorer"), str):  # a scorer trained by trainer.scorers (m2 loop / m2 train)
        loaded = scorer_file.load(opts.pop("scorer"), "judge" if role == "judge" else "infer")
        if role == "judge":
            opts["weights"] = loaded["weights"]
            opts["hidden"] = loaded.get("hidden")
        else:
            opts["scorer"] = offline.TorchScorer(loaded["module"])
    try:
        if role == "infer":
            policy = "random" if spec["backend"] == "random" else "scored"
            return offline.OfflineInferAgent(seed, policy=policy, embedder=embedder, **opts)
        cls = offline.OfflineOrchestraAgent if role == "orchestra" else offline.OfflineJudgeAgent
        return cls(embedder=embedder, **opts)
    except TypeError as err:
        raise ConfigError(f"agents.{role}: {err}") from None


# -- a judge on two backends ----------------------------------------------------------------
class SplitJudgeAgent:
    """Outcome from one JudgeAgent, process reward from another."""

    def __init__(self, outcome_agent: Any, process_agent: Any):
        self.outcome_agent = outcome_agent
        self.process_agent = process_agent
        self.name = f"{outcome_agent.name}+{process_agent.name}"

    @property
    def prompts(self) -> dict[str, str]:
        """The prompts (name → sha256) of both agents, the process agent's winning a clash."""
        return {**getattr(self.outcome_agent, "prompts", {}), **getattr(self.process_agent, "prompts", {})}

    def outcome(self, intent: str, observation: Observation, history: Sequence[Step]):
        """The outcome agent's judgment of the path."""
        return self.outcome_agent.outcome(intent, observation, history)

    def process(self, intent: str, observation: Observation, history: Sequence[Step]):
        """The process agent's judgment of the path's last step."""
        return self.process_agent.process(intent, observation, history)

    def process_batch(self, intent: str, observations: Sequence[Observation], histories: Sequence[Sequence[Step]]):
        """The process agent's judgments of several paths (one call each when it has no batch call)."""
        batch = getattr(self.process_agent, "process_batch", None)
        if batch is not None:
            return batch(intent, observations, histories)
        return [self.process_agent.process(intent, o, h) for o, h in zip(observations, histories)]


def _split_judge(spec: Mapping[str, Any], seed: int) -> SplitJudgeAgent:
    """``[agents.judge]`` with a ``[agents.judge.process]`` sub-table: the outcome model from
    the table itself, the process model from the sub-table, whatever its model backend."""
    sub = spec["process"]
    if not isinstance(sub, Mapping) or "backend" not in sub:
        raise ConfigError("agents.judge.process needs a backend, e.g. backend = \"transformers\"")
    if sub["backend"] not in MODEL_BACKENDS:
        raise ConfigError(f"agents.judge.process: unknown backend {sub['backend']!r}; expected openai or transformers")
    outer = {k: v for k, v in spec.items() if k != "process"}
    return SplitJudgeAgent(MODEL_BACKENDS[spec["backend"]]("judge", outer, seed),
                           MODEL_BACKENDS[sub["backend"]]("judge", dict(sub), seed))


__all__ = ["BACKENDS", "MODEL_BACKENDS", "ROLES", "SplitJudgeAgent", "check_spec", "make_agent", "model_agent"]
