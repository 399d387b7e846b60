"""The offline backend: InferAgent, OrchestraAgent and JudgeAgent without a model server.

They read the observation's UI element tree (never the screenshot, never ground truth)
and score things against the intent with a real sentence embedder (all-MiniLM-L6-v2,
:mod:`m2agents.embedding`) plus features that any phone UI has.  Honest and weak:
enough to run the whole miner on a CPU, on the virtual phone, in tests and demos.

One module per concern:

=============  =========================================================================
``features``   the scorers' features and weights (learned: ``trainer.scorers.warm_start``)
``intent``     reading the intent: values, content words, app names, switch direction
``screen``     the one screen reader (also the recycler's and intent generation's)
``context``    what one decision sees: intent, screen, the path with its screens
``options``    every action a screen affords, with its feature vector
``outcome``    the JudgeAgent's outcome model and process features
``agents``     the three agents
=============  =========================================================================

How a proposal is made
    Every action the screen affords becomes an :class:`Option` with a feature vector; a
    :data:`Scorer` maps the matrix of feature vectors to scores (:class:`ResidualScorer`:
    :data:`WEIGHTS` and a small learned hidden layer, by default; a trained ``torch.nn.Module`` can replace it,
    :class:`TorchScorer`).  ``propose`` returns the best option not equivalent to an
    earlier candidate; ``choose`` returns the best option among the given candidates.

The path
    Every step of the history carries the screen it was taken on, so the agents know
    whether the last step changed the screen ("led nowhere"), whether the path is back on
    a screen it has visited (a loop), and what each step made appear.  They keep no
    memory between calls: a resumed search asks them again and gets the same answers.
"""

from m2agents.offline.agents import OfflineInferAgent, OfflineJudgeAgent, OfflineOrchestraAgent, offline_agents
from m2agents.offline.features import (
    FEATURES,
    JUDGE_FEATURES,
    JUDGE_WEIGHTS,
    WEIGHTS,
    LinearScorer,
    ResidualScorer,
    Scorer,
    TorchScorer,
    default_scorer,
)
from m2agents.offline.intent import Intent, Value, parse_intent
from m2agents.offline.options import Option
from m2agents.offline.screen import Screen, element_label, read_screen

__all__ = [
    "FEATURES",
    "JUDGE_FEATURES",
    "JUDGE_WEIGHTS",
    "WEIGHTS",
    "Intent",
    "LinearScorer",
    "ResidualScorer",
    "OfflineInferAgent",
    "OfflineJudgeAgent",
    "OfflineOrchestraAgent",
    "Option",
    "Scorer",
    "Screen",
    "TorchScorer",
    "Value",
    "default_scorer",
    "element_label",
    "offline_agents",
    "parse_intent",
    "read_screen",
]
