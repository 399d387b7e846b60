"""The trainer's stores: copies of the suite's shared mined store (training records its runs in
the store's loop stream), and a larger one for the scorers' held-out accuracy."""

from __future__ import annotations

import pytest

from tests.mined import TASKS, copy_store, mine_store


@pytest.fixture(scope="module")
def mined(mined_store, tmp_path_factory):
    return copy_store(mined_store, tmp_path_factory.mktemp("trainer-mined") / "store")


@pytest.fixture(scope="session")
def tiny(tiny_qwen):
    return tiny_qwen


@pytest.fixture(scope="session")
def mined_more(mined_store, tmp_path_factory):
    """A larger store for the scorers' held-out accuracy: the shared store's trees and six more
    short tasks, mined the same way."""
    from environments.phone import TASKS as TEMPLATES

    more = ("settings.font_size", "settings.app_notifications", "music.play_song", "contacts.favourite",
            "music.like_song", "settings.dark")
    store = copy_store(mined_store, tmp_path_factory.mktemp("trainer-mined-more") / "store")
    return mine_store(store, tasks=tuple(t for t in more if t in TEMPLATES), iterations=10, first=len(TASKS))
