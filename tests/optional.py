"""Skipping tests whose optional packages are not installed, without importing them.

``pytest.importorskip`` at a module's top imports the package while the suite is collected:
torch, transformers, peft and trl take seconds, paid even by a run that selects none of those
tests.  :func:`requires` only looks the packages up; the tests import them when they run."""

from __future__ import annotations

from importlib.util import find_spec

import pytest


def requires(*packages: str, extra: str):
    """A ``skipif`` mark for a module (``pytestmark``) or test: skip unless every package is installed."""
    missing = [p for p in packages if find_spec(p) is None]
    return pytest.mark.skipif(bool(missing), reason=f"{', '.join(missing)} not installed (pip install -e '.[{extra}]')")
