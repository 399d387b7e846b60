"""The file of a trained offline scorer, as ``trainer.scorers.save`` writes it and the offline
backend's ``scorer = FILE`` reads it: ``torch.save`` of ``{"kind": "infer" | "judge",
"features": [...], "state_dict": {"weight": ...}, "metrics": {...}}``.

It is read here, beside the offline agents whose features it names, because mining (below
the trainer in the layers) loads it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from m2.errors import ConfigError
from miner.agents import offline

KINDS = ("infer", "judge")  # infer: the action scorer (also the OrchestraAgent's); judge: the process scorer


def load(path: str | Path, kind: str) -> dict[str, Any]:
    """``{"weights", "module", "metrics"}`` of the scorer file at ``path``; its kind must be
    ``kind`` and its feature names the offline backend's."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"scorer file {p} does not exist")
    try:
        import torch

        data = torch.load(p, map_location="cpu", weights_only=True)
        names = list(data["features"])
        weight = data["state_dict"]["weight"].reshape(-1).tolist()
        file_kind = data["kind"]
    except Exception as err:  # noqa: BLE001 - any unreadable file is the same user error
        raise ConfigError(f"scorer file {p} is not a trained scorer ({type(err).__name__})") from None
    if file_kind != kind:
        raise ConfigError(f"scorer file {p} holds a {file_kind} scorer, not the {kind} scorer this agent needs")
    expected = list(offline.FEATURES if kind == "infer" else offline.JUDGE_FEATURES)
    if names != expected:
        raise ConfigError(f"scorer file {p} was trained on other features than this offline backend's; retrain it")
    weights = {n: float(w) for n, w in zip(names, weight)}
    return {"weights": weights, "module": offline.LinearScorer(weights, names).to_torch(),
            "metrics": data.get("metrics", {})}


__all__ = ["KINDS", "load"]
