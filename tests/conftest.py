import gc
import os
import random
import shutil

import pytest
from hypothesis import settings

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
# The suite's torch work is tiny (the test model, the scorers, one sentence at a time): a
# second intra-op thread costs more than it gives, and on a shared CPU the threads contend
# (the LoRA tests take 2.5x as long on two threads here).  Set before anything imports torch,
# and inherited by the CLI processes the tests start; an explicit setting wins.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

# Property tests draw the same examples on every run, so a run passes or fails on the code
# alone; M2_HYPOTHESIS_EXPLORE=1 draws fresh ones (to look for new counterexamples, then
# pin what it finds with @example).
settings.register_profile("m2", derandomize=not os.environ.get("M2_HYPOTHESIS_EXPLORE"))
settings.load_profile("m2")


# The suite's heap is large (torch, transformers, the embedding model, session fixtures) and
# lives to the end, yet every full collection walks all of it — automatic ones, the one
# accelerate runs after each training step, pytest's at exit.  After collection and after
# each test module (its fixtures torn down), collect once and freeze what survives, so that
# later collections walk only what the next tests allocate.  Refcounting still frees frozen
# objects; only a reference cycle among them would outlive the session.
def _collect_and_freeze():
    gc.collect()
    gc.freeze()


def pytest_collection_finish(session):
    _collect_and_freeze()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item, nextitem):
    result = yield
    if nextitem is None or nextitem.path != item.path:
        _collect_and_freeze()
    return result


@pytest.fixture
def store_dir(tmp_path):
    return tmp_path / "store"


@pytest.fixture(scope="session")
def synthetic_trees(tmp_path_factory):
    """A store with three synthetic trees (two finished, one still running), built once."""
    from m2store import Store
    from m2store.synthetic import tree_batches

    store_dir = tmp_path_factory.mktemp("synthetic") / "store"
    ids = []
    with Store.open(store_dir, durable=False) as store:
        for i, (iters, finish) in enumerate([(30, True), (60, True), (10, False)]):
            tid = f"t-synthetic{i}"
            v = 0
            for batch in tree_batches(random.Random(i), iters, finish=finish):
                v = store.append(tid, v, batch).version
            ids.append(tid)
    return store_dir, ids


@pytest.fixture
def populated(synthetic_trees, store_dir):
    """A test's own copy of the synthetic store: (store dir, tree ids)."""
    src, ids = synthetic_trees
    shutil.copytree(src, store_dir)
    return store_dir, ids


@pytest.fixture(scope="session")
def mined_store(tmp_path_factory):
    """The suite's one mined store (tests/mined.py), mined once.  Shared: a test may read it
    (projections refreshed included) but must not append to it — one that writes takes
    ``mined_copy``; the session's end checks that its log is as it was mined."""
    from tests.mined import log_digest, mine_store

    store_dir = mine_store(tmp_path_factory.mktemp("mined") / "store")
    before = log_digest(store_dir)
    yield store_dir
    assert log_digest(store_dir) == before, "a test appended to the shared mined store; give it mined_copy"


@pytest.fixture
def mined_copy(mined_store, tmp_path):
    """A private copy of the shared mined store, for a test that writes to it."""
    from tests.mined import copy_store

    return copy_store(mined_store, tmp_path / "mined-copy")


@pytest.fixture(scope="session")
def tiny_qwen(tmp_path_factory):
    """A tiny random Qwen2.5-VL checkpoint, built once (its directory is only read)."""
    pytest.importorskip("transformers")
    from m2agents.tiny_qwen import build_tiny_qwen25vl

    return build_tiny_qwen25vl(tmp_path_factory.mktemp("tiny-qwen") / "model", seed=0)
