"""The export tests read the suite's shared mined store (tests/mined.py, tests/conftest.py)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def mined(mined_store):
    return mined_store


@pytest.fixture
def reading(mined):
    """The mined store opened the way read commands open it (projections refreshed, read-only)."""
    from m2.cli._reading import open_for_reading

    store = open_for_reading(str(mined))
    yield store
    store.close()
