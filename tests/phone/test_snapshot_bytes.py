"""A snapshot's bytes are a function of the phone's state alone: the same step taken on a
phone that restored a snapshot cold and on the phone that took it (its layout cached, its
state reached live) gives byte-identical snapshots.  Snapshot digests are recorded in the
log, so a tree resumed on another device must record the same ones (the Ray kill test
compares the two runs event by event)."""

from __future__ import annotations

import pytest

from environments.phone import VirtualPhone, instantiate, list_templates, reference_solution

TEMPLATES = sorted(t.id for t in list_templates())


@pytest.mark.parametrize("template", TEMPLATES)
def test_a_step_from_a_cold_restore_snapshots_to_the_same_bytes(template):
    task = instantiate(template, seed=3)
    steps = reference_solution(task, VirtualPhone(seed=3))
    live = VirtualPhone(seed=3, render=False)
    live.reset(task)
    for step in steps:
        snap = live.snapshot()
        cold = VirtualPhone(seed=3, render=False)
        cold.restore(snap)
        live.execute(step)
        cold.execute(step)
        assert live.snapshot() == cold.snapshot(), step.describe()
