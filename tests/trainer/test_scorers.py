"""The CPU scorers: datasets from a mined store, training improves held-out accuracy, the saved
scorer loads through the offline backend's config."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def data(mined_more):
    from m2store import Store
    from trainer.scorers import from_store

    with Store.open(mined_more) as store:
        data = from_store(store)
        # tree ids are random: name each tree by the order it was mined in, so the split is fixed
        data.names = {tid: f"{i:03d}" for i, (tid,) in enumerate(store.sql(
            "SELECT stream_id FROM events WHERE type = 'tree_started' ORDER BY seq")[1])}
        return data


def _stable(key: str, names: dict[str, str]) -> tuple[str, int]:
    tree, _, node = key.rpartition("/")
    return names[tree], int(node)


def _split(items, names, test_every=3):
    """A fixed held-out split: every third decision point, in the order of (when its tree was
    mined, node) — the same split in every run of the suite."""
    items = sorted(items, key=lambda d: _stable(d.key, names))
    test = items[::test_every]
    train = [d for i, d in enumerate(items) if i % test_every]
    return train, test


def test_dataset_from_mined_store(data):
    assert data.decisions and data.judge
    assert {s.label for s in data.judge} == {0, 1}
    for d in data.decisions:
        assert d.negatives.ndim == 2 and len(d.negatives) >= 1
        assert not any(np.array_equal(d.positive, n) for n in d.negatives) or len(d.negatives) > 1


def test_infer_scorer_training_improves_heldout_accuracy(data):
    import dataclasses

    from m2agents.offline import FEATURES, LinearScorer
    from trainer.scorers import ScorerHyper, decision_accuracy, pair_accuracy, train_infer

    train, test = _split(data.decisions, data.names)
    train = [dataclasses.replace(d, group="train") for d in train]  # the split is fixed above
    # a start that knows nothing: every weight 0 scores every candidate alike, so it orders
    # no held-out pair and picks no decision (strict comparisons); the trained scorer must
    # order most held-out pairs and pick the right action at most held-out decisions
    init = {k: 0.0 for k in FEATURES}
    module, metrics = train_infer(train, init, hyper=ScorerHyper(test_fraction=0.0))
    start = LinearScorer(init, FEATURES).to_torch()
    assert pair_accuracy(start, test) == 0.0 and decision_accuracy(start, test) == 0.0
    assert pair_accuracy(module, test) >= 0.55  # a random scorer orders half the pairs
    assert decision_accuracy(module, test) >= 0.4  # a random pick among the candidates: ~1/K
    assert metrics["accuracy_after"]["train"] > metrics["accuracy_before"]["train"]


def test_judge_scorer_training_improves_heldout_accuracy(data):
    import dataclasses

    from m2agents.offline import JUDGE_FEATURES, JUDGE_WEIGHTS, LinearScorer
    from trainer.scorers import ScorerHyper, judge_accuracy, train_judge

    # a start that knows nothing: every weight 0, so every step is called valid (balanced
    # accuracy exactly 0.5); training must find the signal in the mined data, by a margin.
    # Three folds (every sample held out once): one fold of ~23 samples swings by +-0.2
    init = {k: 0.0 for k in JUDGE_WEIGHTS}
    start = LinearScorer(init, JUDGE_FEATURES).to_torch()
    items = sorted(data.judge, key=lambda d: _stable(d.key, data.names))
    scores = []
    for fold in range(3):
        test = items[fold::3]
        train = [dataclasses.replace(s, group="train") for i, s in enumerate(items) if i % 3 != fold]
        module, _ = train_judge(train, init, hyper=ScorerHyper(test_fraction=0.0))

        def balanced(m):
            a = judge_accuracy(m, test)
            return (a["positive"] + a["negative"]) / 2

        assert balanced(start) == pytest.approx(0.5)
        scores.append(balanced(module))
    assert sum(scores) / len(scores) >= 0.55, scores


def test_saved_scorer_loads_through_config(data, tmp_path):
    from m2agents import backends
    from m2agents.offline import OfflineInferAgent
    from miner import config as mconfig
    from trainer import scorers as S

    module, metrics = S.train_infer(data.decisions, hyper=S.ScorerHyper(epochs=20))
    path = S.save(module, "infer", tmp_path / "infer.pt", metrics)
    agent = backends.make_agent("infer", {"backend": "offline", "scorer": str(path)}, 0)
    assert isinstance(agent, OfflineInferAgent)
    x = np.stack([d.positive for d in data.decisions])
    assert np.allclose(agent.scorer(x), module(__import__("torch").from_numpy(x)).detach().numpy().reshape(-1),
                       atol=1e-5)
    jm, _ = S.train_judge(data.judge, hyper=S.ScorerHyper(epochs=20))
    jp = S.save(jm, "judge", tmp_path / "judge.pt")
    judge = backends.make_agent("judge", {"backend": "offline", "scorer": str(jp)}, 0)
    assert judge.weights == pytest.approx(S.weights_of(jm, "judge"))
    with pytest.raises(mconfig.ConfigError, match="holds a infer scorer"):
        backends.make_agent("judge", {"backend": "offline", "scorer": str(path)}, 0)
    with pytest.raises(mconfig.ConfigError, match="does not exist"):
        backends.make_agent("infer", {"backend": "offline", "scorer": str(tmp_path / "nope.pt")}, 0)


def test_residual_scorer_starts_as_its_linear_part_and_learns_past_it(data, tmp_path):
    """The residual action scorer (the shipped kind): before training it scores exactly as its
    linear part; trained, it fits the training decisions at least as well as the linear scorer
    trained alike; numpy inference equals the torch module; a saved one loads through the config."""
    import dataclasses

    import torch

    from m2agents import backends
    from m2agents.offline import FEATURES, WEIGHTS, LinearScorer, ResidualScorer
    from m2agents.offline.features import hidden_of, residual_module
    from trainer import scorers as S

    x = np.stack([d.positive for d in data.decisions] + [n for d in data.decisions for n in d.negatives])
    fresh = residual_module(len(FEATURES), 16)
    with torch.no_grad():
        fresh.linear.weight.copy_(torch.tensor([[WEIGHTS[n] for n in FEATURES]]))
    assert np.allclose(ResidualScorer(WEIGHTS, hidden_of(fresh))(x), LinearScorer(WEIGHTS)(x), atol=1e-5)

    train = [dataclasses.replace(d, group="train") for d in data.decisions]
    hyper = S.ScorerHyper(test_fraction=0.0, epochs=150)
    linear, lm = S.train_infer(train, hyper=hyper)
    residual, rm = S.train_infer(train, hyper=dataclasses.replace(hyper, hidden=16))
    assert rm["accuracy_after"]["train"] >= lm["accuracy_after"]["train"]
    scorer = ResidualScorer(S.weights_of(residual, "infer"), hidden_of(residual))
    with torch.no_grad():
        want = residual(torch.from_numpy(x)).numpy().reshape(-1)
    assert np.allclose(scorer(x), want, atol=1e-4)
    assert np.allclose(scorer.to_torch()(torch.from_numpy(x)).detach().numpy().reshape(-1), want, atol=1e-4)

    path = S.save(residual, "infer", tmp_path / "residual.pt", rm)
    agent = backends.make_agent("infer", {"backend": "offline", "scorer": str(path)}, 0)
    assert np.allclose(agent.scorer(x), want, atol=1e-4)

