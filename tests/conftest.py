import os
import random

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")


@pytest.fixture
def store_dir(tmp_path):
    return tmp_path / "store"


@pytest.fixture
def populated(store_dir):
    """A store with three synthetic trees (two finished, one still running)."""
    from m2store import Store
    from m2store.synthetic import tree_batches

    ids = []
    with Store.open(store_dir, durable=False) as store:
        for i, (iters, finish) in enumerate([(30, True), (60, True), (10, False)]):
            tid = f"t-synthetic{i}"
            v = 0
            for batch in tree_batches(random.Random(i), iters, finish=finish):
                v = store.append(tid, v, batch).version
            ids.append(tid)
    return store_dir, ids
