"""A mined store for the trainer's tests: real mining on the virtual phone with the offline
agents, siblings explored so that wrong branches exist (the export tests' recipe)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def mined(tmp_path_factory):
    from tests.export.conftest import mine_store

    return mine_store(tmp_path_factory.mktemp("trainer-mined") / "store")


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    pytest.importorskip("transformers")
    from miner.agents.tiny_qwen import build_tiny_qwen25vl

    return build_tiny_qwen25vl(tmp_path_factory.mktemp("tiny-qwen") / "model", seed=0)


@pytest.fixture(scope="session")
def mined_more(tmp_path_factory):
    """A larger store for the scorers' held-out accuracy: seven short tasks, siblings explored."""
    from tests.export.conftest import mine_store

    tasks = ("settings.wifi", "notes.pin_note", "settings.bluetooth", "settings.font_size",
             "settings.app_notifications", "music.play_song", "contacts.favourite", "music.like_song", "settings.dark")
    from miner.phone import TASKS

    return mine_store(tmp_path_factory.mktemp("trainer-mined-more") / "store",
                      tasks=tuple(t for t in tasks if t in TASKS), iterations=10)
