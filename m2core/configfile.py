"""Reading a TOML configuration file: the one place that turns a missing file or bad TOML
into a user's one-line error (mining configs, recycling configs, price tables)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from m2core.errors import ConfigError, M2Error


def read_toml(path: str | Path, error: type[M2Error] = ConfigError) -> dict[str, Any]:
    """The parsed file; ``error`` (a kind of :class:`~m2core.errors.M2Error`) when it is missing
    or not TOML."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"config file {p} does not exist") from None
    except tomllib.TOMLDecodeError as err:
        raise error(f"{p} is not valid TOML: {err}") from None


__all__ = ["read_toml"]
