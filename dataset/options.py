"""What an export selects and how it splits.

Splits are by **tree** by default (every trajectory of a tree in the same split: siblings
and shared prefixes show the same screens) or by trajectory, decided by a hash of the seed
and the key, so a tree keeps its split when the store grows.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any

from m2core.errors import UsageError

_SPLIT_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


class ExportError(UsageError):
    """A request the user must change (bad filter, bad split, existing output); one line."""


@dataclass(frozen=True)
class Split:
    names: tuple[str, ...]
    fractions: tuple[float, ...]

    @classmethod
    def parse(cls, spec: str | None) -> "Split | None":
        """``"train=0.9,test=0.1"`` (fractions summing to 1)."""
        if spec is None or not spec.strip():
            return None
        names, fracs = [], []
        for part in spec.split(","):
            name, eq, value = part.strip().partition("=")
            name = name.strip()
            if not eq or not _SPLIT_NAME.match(name):
                raise ExportError(f"bad split {part.strip()!r}; write NAME=FRACTION pairs, e.g. train=0.9,test=0.1")
            try:
                f = float(value)
            except ValueError:
                raise ExportError(f"split {name}: {value.strip()!r} is not a number") from None
            if not 0 < f <= 1:
                raise ExportError(f"split {name}: fraction must be in (0, 1], not {value.strip()}")
            if name in names:
                raise ExportError(f"split {name!r} is named twice")
            names.append(name)
            fracs.append(f)
        if abs(sum(fracs) - 1.0) > 1e-6:
            raise ExportError(f"split fractions sum to {sum(fracs):g}, not 1")
        return cls(tuple(names), tuple(fracs))

    def assign(self, key: str, seed: int) -> str:
        """The split of ``key``: a seeded hash of it, placed along the cumulative fractions."""
        u = int(hashlib.sha256(f"{seed}\x00{key}".encode()).hexdigest()[:16], 16) / float(1 << 64)
        acc = 0.0
        for name, f in zip(self.names, self.fractions):
            acc += f
            if u < acc:
                return name
        return self.names[-1]

    def spec(self) -> str:
        """The split as its command-line spec ("train=0.9,test=0.1")."""
        return ",".join(f"{n}={f:g}" for n, f in zip(self.names, self.fractions))


DEFAULT_SPLIT_NAME = "data"


@dataclass(frozen=True)
class ExportOptions:
    trees: tuple[str, ...] = ()  # tree ids (or unique prefixes)
    apps: tuple[str, ...] = ()
    since: str | None = None  # a seq (integer) or an ISO timestamp: trajectories completed after it
    include_recycled: bool = False
    include_simulated: bool = False  # trees mined with the simulated backend (agents that read ground truth)
    split: Split | None = None
    split_by: str = "tree"  # tree | trajectory
    seed: int = 0
    link: bool = False  # hard-link screenshots instead of copying them
    terminate: bool = True  # close each success trajectory with terminate(success)
    min_pixels: int | None = None  # the model's image limits (coordinates in SFT targets)
    max_pixels: int | None = None
    force: bool = False  # replace an existing output directory


def parse_since(value: str | None) -> tuple[str, Any] | None:
    """("seq", int) or ("time", aware datetime)."""
    if value is None or not str(value).strip():
        return None
    v = str(value).strip()
    if re.fullmatch(r"\d+", v):
        return ("seq", int(v))
    try:
        t = datetime.fromisoformat(v.replace("Z", "+00:00"))
    except ValueError:
        raise ExportError(f"--since {v!r} is neither a seq (an integer) nor an ISO timestamp "
                          "such as 2026-01-31T12:00:00Z") from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=timezone.utc)
    return ("time", t)


__all__ = ["DEFAULT_SPLIT_NAME", "ExportError", "ExportOptions", "Split", "parse_since"]
