"""Resume equals an uninterrupted run, in process: the log of a finished run is cut at every
transaction boundary (what a crash can leave behind: whole batches only), the run is
resumed from each cut, and every resumed store must end with the same trees.

The slow tier keeps one real SIGKILL test (tests/miner/test_mine.py); this one covers every
boundary instead of a few random moments, at a fraction of the cost."""

from __future__ import annotations

import shutil

import pytest

from environments.phone import instantiate
from m2store import Store
from m2store.projections import verify
from miner import config as mconfig
from miner.search import SearchConfig
from miner.session import MiningSession, unfinished_run

from .canon import canonical_trees

TASKS = ("settings.wifi", "notes.create_note")
# A batch of a tree's stream opens with one of these (one iteration, or the tree's start/end).
_OPENERS = {"tree_started", "node_selected", "tree_finished"}


@pytest.fixture(scope="module")
def setup():
    cfg = mconfig.MiningConfig(search=SearchConfig(k=3, iterations=5, stop_on_success=False), seed=5)
    return cfg, mconfig.build_agents(cfg)


def _session(store, setup):
    cfg, agents = setup
    return MiningSession(store, mconfig.build_environment(cfg), agents, cfg.search, seed=cfg.seed)


def _tasks():
    return [instantiate(t, seed=5 + i) for i, t in enumerate(TASKS)]


def _batches(store: Store) -> list[tuple[str, list]]:
    """The committed transactions of the whole log, in commit order: (stream, events)."""
    out: list[tuple[str, list]] = []
    for ev in store.events_since(0):
        opens = ev.stream_id.startswith("run:") or ev.type in _OPENERS
        if out and out[-1][0] == ev.stream_id and not opens:
            out[-1][1].append(ev)
        else:
            out.append((ev.stream_id, [ev]))
    return out


def _copy_prefix(src_root, batches, n: int, dst_root) -> None:
    """A store holding exactly the events of the first ``n`` transactions of ``batches`` (and
    the blobs), at the same positions; consecutive batches of one stream are appended as one
    (what a resumed run reads is the events, not where transactions were cut)."""
    shutil.copytree(src_root / "blobs", dst_root / "blobs")
    runs: list[tuple[str, list]] = []
    for stream, evs in batches[:n]:
        if runs and runs[-1][0] == stream and runs[-1][1][0].run_id == evs[0].run_id:
            runs[-1][1].extend(evs)
        else:
            runs.append((stream, list(evs)))
    with Store.open(dst_root, durable=False) as dst:
        for stream, evs in runs:
            dst.append(stream, evs[0].version - 1, [e.typed() for e in evs], run_id=evs[0].run_id)


def test_resume_from_every_transaction_boundary_equals_the_uninterrupted_run(tmp_path, setup):
    base = tmp_path / "base"
    with Store.open(base, durable=False) as store:
        _session(store, setup).run(_tasks(), config_record=setup[0].to_dict(), run_id="r-cut")
        expected = canonical_trees(store)
        batches = _batches(store)
    assert len(expected) == len(TASKS)
    # The run's first batch records it; a cut before that leaves nothing to resume.
    tree_cuts = range(1, len(batches))
    assert len(tree_cuts) > 2 * 5, "each tree should contribute several iterations' batches"
    for n in tree_cuts:
        d = tmp_path / f"cut{n}"
        _copy_prefix(base, batches, n, d)
        with Store.open(d, durable=False) as store:
            pending = unfinished_run(store)
            assert pending is not None and pending[0] == "r-cut"
            _session(store, setup).resume("r-cut", _tasks())
            got = canonical_trees(store)
            assert verify(store).ok
        assert got == expected, f"resumed after transaction {n} of {len(batches)}: the trees differ"
