"""The model backends' prompts, one file each, hashed into the events that used them.

Every prompt is ``m2core/prompts/<name>.txt`` with ``${variable}`` placeholders
(:class:`string.Template` syntax: JSON braces in a prompt need no escaping; ``$$`` is a
literal ``$``).  :func:`load` returns a :class:`Prompt`; :meth:`Prompt.render` fails
loudly, with :class:`PromptError`, on a missing or an unexpected variable, so a prompt and
the code that fills it cannot drift apart silently.

=====================  ========================================================================
name                   used for
=====================  ========================================================================
``mobile_use_tool``    the Qwen2.5-VL ``mobile_use`` function schema (JSON; ``width``, ``height``)
``infer_system``       InferAgent system prompt: the tool list in Qwen's function-call format
``infer_user``         InferAgent user turn: intent, "Task progress ..." history, earlier proposals
``infer_previous``     the earlier proposals of this expansion, not to be repeated (paper, A.2)
``merge``              OrchestraAgent: which candidates are equivalent (JSON groups)
``rank``               OrchestraAgent: one multiple-choice question, answered by one letter
``outcome``            JudgeAgent outcome model: success / failure / intermediate
``process``            JudgeAgent process model: exactly "valid" or "invalid"
``recycle_filter``     intent recycling filter: trajectory quality score 0-10
``recycle_intent``     intent recycling: the user intent a trajectory accomplishes
``intent_basic``       model-in-the-loop stage 1: basic intents from an app's home screen
``intent_complex``     model-in-the-loop stage 2: complex intents from basic ones
=====================  ========================================================================
"""

from __future__ import annotations

import functools
import hashlib
import string
from dataclasses import dataclass
from importlib import resources
from typing import Any

from m2core.errors import NotFound

NAMES: tuple[str, ...] = (
    "mobile_use_tool",
    "infer_system",
    "infer_user",
    "infer_previous",
    "merge",
    "rank",
    "outcome",
    "process",
    "recycle_filter",
    "recycle_intent",
    "intent_basic",
    "intent_complex",
)


class PromptError(NotFound, KeyError):
    """A prompt that does not exist, or was rendered with the wrong variables."""


@dataclass(frozen=True)
class Prompt:
    name: str
    text: str
    sha256: str  # of the file's bytes: events record which prompt produced an answer

    @property
    def variables(self) -> frozenset[str]:
        """The names of the ``$variables`` the prompt's text uses."""
        t = string.Template(self.text)
        return frozenset(t.get_identifiers())

    def render(self, **variables: Any) -> str:
        """The prompt's text with every variable substituted; PromptError on a missing or unexpected one."""
        want = self.variables
        missing = sorted(want - set(variables))
        if missing:
            raise PromptError(f"prompt {self.name!r}: missing variable(s) {', '.join(missing)}")
        extra = sorted(set(variables) - want)
        if extra:
            raise PromptError(f"prompt {self.name!r}: unexpected variable(s) {', '.join(extra)}")
        return string.Template(self.text).substitute({k: str(v) for k, v in variables.items()})

    def ref(self) -> dict[str, str]:
        """What an event records of the prompt."""
        return {"name": self.name, "sha256": self.sha256}


@functools.cache
def load(name: str) -> Prompt:
    """The packaged prompt ``name`` (its text and sha256); PromptError for an unknown name."""
    if name not in NAMES:
        raise PromptError(f"unknown prompt {name!r}; expected one of {', '.join(NAMES)}")
    data = resources.files(__name__).joinpath(f"{name}.txt").read_bytes()
    text = data.decode("utf-8")
    if text.endswith("\n"):
        text = text[:-1]
    return Prompt(name=name, text=text, sha256=hashlib.sha256(data).hexdigest())


__all__ = ["NAMES", "Prompt", "PromptError", "load"]
