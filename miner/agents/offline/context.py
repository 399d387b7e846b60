"""What one decision sees: the intent, the screen, the path (each step with the screen it was
taken on), and the embedder; with what the path tells (loops, steps that led nowhere,
targets acted on, text typed).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Iterable, Sequence

from miner.agents.base import Step
from miner.agents.embedding import Embedder
from miner.agents.offline.intent import Intent, norm
from miner.agents.offline.screen import Screen

def step_target(step: Step) -> str:
    """The label a step acted on, from its description ("click 'Route'" → "Route")."""
    m = re.search(r"'(.*)'", step.description or "")
    if m:
        return m.group(1).split("' into '")[0] if step.action.action == "type" else m.group(1)
    a = step.action
    return a.text or a.button or ""




@dataclass
class Context:
    intent: Intent
    screen: Screen
    history: Sequence[Step]
    path: list[Screen | None]  # the screen before each step, where remembered
    embedder: Embedder

    # lazily filled
    _sims: dict[str, float] = field(default_factory=dict)

    def sims(self, texts: Iterable[str]) -> list[float]:
        texts = list(texts)
        missing = [t for t in dict.fromkeys(texts) if t not in self._sims]
        if missing:
            for t, s in zip(missing, self.embedder.similarity(self.intent.text, missing)):
                self._sims[t] = float(s)
        return [self._sims[t] for t in texts]

    def sims_between(self, a: str, b: str) -> float:
        """Cosine of two texts (cached vectors)."""
        va, vb = self.embedder.encode([a, b])
        return float(va @ vb)

    # -- the path ----------------------------------------------------------------
    @property
    def last(self) -> Step | None:
        return self.history[-1] if self.history else None

    @property
    def path_screens(self) -> list[str | None]:
        return [p.hash if p else None for p in self.path]

    @property
    def parent(self) -> Screen | None:
        return self.path[-1] if self.path else None

    def new_lines(self) -> list[str] | None:
        """Screen lines the last step made appear (None when the parent screen is unknown)."""
        if self.parent is None:
            return None
        return [x for x in self.screen.text.splitlines() if x and norm(x) not in self.parent.lines]

    def last_led_nowhere(self) -> bool:
        return bool(self.history) and self.path_screens[-1] == self.screen.hash

    def loop_steps(self) -> list[Step]:
        """Steps taken earlier from a screen identical to the current one."""
        return [s for s, h in zip(self.history, self.path_screens) if h == self.screen.hash]

    def acted_on(self) -> dict[str, int]:
        """How many times the path acted on each target label."""
        out: dict[str, int] = {}
        for s in self.history:
            t = norm(step_target(s))
            if t:
                out[t] = out.get(t, 0) + 1
        return out

    def typed(self) -> list[str]:
        return [s.action.text or "" for s in self.history if s.action.action == "type"]


