"""What the model-in-the-loop trains and evaluates on: the held-out split (templates and a
held-out app, none of them in the warm-up) and the recycled trajectories as demonstrations."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from environments.phone import TASKS
from trainer.loop import LoopConfig, LoopError, group_of, heldout_tasks, warmup_tasks


def _apps(task) -> frozenset[str]:
    return TASKS[task.template].touched


@pytest.mark.parametrize("apps,seeds", [(("maps",), 1), (("Music", "shop"), 2), ((), 3)])
def test_heldout_split_keeps_the_warmup_off_the_heldout_templates_and_apps(apps, seeds):
    cfg = LoopConfig(heldout=4, heldout_apps=apps, warmup_templates=100, heldout_seeds=seeds)
    held = heldout_tasks(cfg)
    ids = set(cfg.heldout_apps)
    groups = [group_of(t, cfg) for t in held]
    assert groups.count("templates") == 4 * seeds and (groups.count("app") > 0) == bool(apps)
    assert len({t.task_id for t in held}) == len(held)  # each template at distinct seeds
    for template in {t.template for t in held}:
        assert sorted(t.seed for t in held if t.template == template) == list(range(1000, 1000 + seeds))
    for t, g in zip(held, groups):
        assert t.length >= cfg.heldout_min_length
        assert (g == "app") == bool(_apps(t) & ids)
    warm = warmup_tasks(cfg, held)
    assert warm and not {t.template for t in warm} & {t.template for t in held}
    assert not any(_apps(t) & ids for t in warm)


def test_unknown_heldout_app_is_one_clear_error():
    with pytest.raises(LoopError, match="unknown held-out app 'nope'; apps are"):
        LoopConfig(heldout_apps=("nope",))


def test_recycled_trajectories_are_demonstrations(mined):
    import numpy as np

    from m2store import Store
    from recycler.recycle import recycled_intents
    from trainer.scorers import FeatureReader, from_recycled

    with Store.open(mined) as store:
        trees = [r[0] for r in store.sql("SELECT stream_id FROM events WHERE type = 'tree_finished' ORDER BY seq")[1]]
        records = recycled_intents(store, trees)
        assert records, "the shared store's trees recycle nothing"
        data = from_recycled(store, records, reader=FeatureReader(), max_negatives=5)
        again = from_recycled(store, records, reader=FeatureReader(), max_negatives=5)
    assert data.decisions and not data.judge
    assert data.fingerprint() == again.fingerprint()  # a function of the log
    assert len(data.decisions) <= sum(r["steps"] for r in records)
    by_tree = {r["tree_id"] for r in records}
    for d in data.decisions:
        assert d.group in by_tree and d.key.startswith(d.group + "/")
        assert 1 <= len(d.negatives) <= 5
        assert not any(np.array_equal(d.positive, n) for n in d.negatives) or len(d.negatives) > 1


@given(st.lists(st.one_of(st.none(), st.sampled_from("abcde")), max_size=30))
def test_loop_erasure_keeps_a_loop_free_path_from_the_first_screen(screens):
    from trainer.scorers import loop_erased

    kept = loop_erased(screens)
    if not screens:
        assert kept == []
        return
    assert kept == sorted(set(kept)) and kept[-1] == len(screens) - 1
    assert screens[kept[0]] == screens[0]
    known = [screens[i] for i in kept if screens[i] is not None]
    assert len(known) == len(set(known))  # no screen twice
    for a, b in zip(kept, kept[1:]):
        assert screens[b] == screens[a + 1]  # the kept step from a lands on b's screen
    if len(set(s for s in screens if s is not None)) == sum(s is not None for s in screens):
        assert kept == list(range(len(screens)))  # no loop: nothing cut


@pytest.mark.slow
def test_two_runs_of_one_loop_mine_and_train_the_same(tmp_path):
    """Tree ids are random; nothing the loop mines or trains may depend on them."""
    from m2agents.scorer_file import load as load_scorer_file
    from m2store import Store
    from trainer import events  # noqa: F401
    from trainer.loop import Loop

    cfg = LoopConfig(stages=("basic", "recycled"), tasks_per_stage=3, iterations=4, max_depth=6, heldout=1,
                     heldout_min_length=3, warmup_templates=2)
    seen = []
    for run in ("a", "b"):
        with Store.open(tmp_path / run / "store", create=True, durable=False) as store:
            Loop(store, tmp_path / run / "out", cfg, log=lambda m: None).run()
            evs = [(e.type, e.payload) for e in store.events("loop:default")]
        intents = [[t["intent"] for t in p["intents"]] for t, p in evs if t == "stage_started"]
        data = [p["data"]["decisions"] for t, p in evs if t == "training_run"]
        weights = [load_scorer_file(p["models"][k], k)["weights"] for t, p in evs if t == "stage_finished"
                   for k in ("infer", "judge")]
        seen.append((intents, data, weights))
    assert seen[0] == seen[1]
    assert seen[0][0][1], "the recycled stage found no intents to mine"
