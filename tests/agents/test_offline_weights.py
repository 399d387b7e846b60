"""Shipped weights learned before a feature was added still load: the new feature keeps its hand
weight and the hidden layer does not read it; a weights file that names a feature the agents no
longer have is not used at all."""

from __future__ import annotations

import json

import numpy as np

from m2agents.offline import features as F


def _write(tmp_path, names, hidden=True):
    rng = np.random.default_rng(0)
    entry = {"features": list(names), "weights": [float(i) for i in range(len(names))]}
    if hidden:
        entry["hidden"] = {"w1": rng.normal(size=(3, len(names))).tolist(), "b1": [0.1, 0.2, 0.3],
                           "w2": [1.0, -1.0, 0.5], "b2": 0.0}
    path = tmp_path / "weights.json"
    path.write_text(json.dumps({"infer": entry}), encoding="utf-8")
    return path, entry


def test_weights_learned_before_a_feature_was_added(tmp_path, monkeypatch):
    older = [n for n in F.FEATURES if n != "step"]
    path, entry = _write(tmp_path, older)
    monkeypatch.setattr(F, "LEARNED", path)
    w = F._learned("infer", F.FEATURES, F.HAND_WEIGHTS)
    assert list(w) == list(F.FEATURES)
    assert w["step"] == F.HAND_WEIGHTS["step"]
    assert all(w[n] == float(i) for i, n in enumerate(older))
    hidden = F._learned_hidden("infer", F.FEATURES)
    w1 = np.asarray(hidden["w1"])
    assert w1.shape == (3, len(F.FEATURES))
    assert np.all(w1[:, F.FEATURES.index("step")] == 0.0)
    np.testing.assert_allclose(np.delete(w1, F.FEATURES.index("step"), axis=1), np.asarray(entry["hidden"]["w1"]))
    # the scorer built from them runs on today's feature vectors
    scorer = F.ResidualScorer(w, hidden)
    assert scorer(np.ones((2, len(F.FEATURES)), dtype=np.float32)).shape == (2,)


def test_weights_that_name_a_feature_gone_are_not_used(tmp_path, monkeypatch):
    path, _ = _write(tmp_path, [*F.FEATURES, "a_feature_gone"])
    monkeypatch.setattr(F, "LEARNED", path)
    assert F._learned("infer", F.FEATURES, F.HAND_WEIGHTS) == F.HAND_WEIGHTS
    assert F._learned_hidden("infer", F.FEATURES) is None
