"""The file of a trained offline scorer: ``torch.save`` of ``{"kind": "infer" | "judge",
"features": [...], "state_dict": {"weight": ...}, "metrics": {...}}`` (a residual action scorer's
state_dict holds ``linear.weight`` and its hidden layer instead).  The trainer writes it
(``trainer.scorers`` trains, then calls :func:`save`); the offline backend's ``scorer = FILE``
reads it (:func:`load`).

Both halves of the format live here, beside the offline agents whose features it names:
mining, below the trainer in the layers, must read it, so the trainer cannot own it alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from m2agents import offline
from m2core.errors import ConfigError, UsageError

KINDS = ("infer", "judge")  # infer: the action scorer (also the OrchestraAgent's); judge: the process scorer


def save(module, kind: str, path: str | Path, metrics: dict[str, Any] | None = None) -> Path:
    """Write the scorer ``module`` (a torch ``nn.Linear`` over the kind's features, or an action
    scorer's :func:`~m2agents.offline.features.residual_module`) atomically to ``path``."""
    import torch

    if kind not in KINDS:
        raise UsageError(f"scorer kind must be infer or judge, not {kind!r}")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    torch.save({"kind": kind, "features": list(offline.FEATURES if kind == "infer" else offline.JUDGE_FEATURES),
                "state_dict": {k: v.detach().cpu() for k, v in module.state_dict().items()},
                **({"bound": float(module.bound)} if hasattr(module, "bound") else {}),
                "metrics": metrics or {}}, tmp)
    tmp.replace(p)
    return p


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
        state = data["state_dict"]
        hidden = None
        if "linear.weight" in state:  # a residual scorer: its linear part and hidden layer
            weight = state["linear.weight"].reshape(-1).tolist()
            hidden = {"w1": state["hidden.weight"].tolist(), "b1": state["hidden.bias"].tolist(),
                      "w2": state["out.weight"].reshape(-1).tolist(), "b2": float(state["out.bias"].reshape(-1)[0]),
                      "bound": float(data.get("bound", offline.features.RESIDUAL_BOUND))}
        else:
            weight = state["weight"].reshape(-1).tolist()
        file_kind = data["kind"]
    except Exception as err:  # noqa: BLE001 - any unreadable file is the same user error
        raise ConfigError(f"scorer file {p} is not a trained scorer ({type(err).__name__})") from None
    if file_kind != kind:
        raise ConfigError(f"scorer file {p} holds a {file_kind} scorer, not the {kind} scorer this agent needs")
    expected = list(offline.FEATURES if kind == "infer" else offline.JUDGE_FEATURES)
    if names != expected:
        raise ConfigError(f"scorer file {p} was trained on other features than this offline backend's; retrain it")
    weights = {n: float(w) for n, w in zip(names, weight)}
    scorer = offline.ResidualScorer(weights, hidden, names) if hidden else offline.LinearScorer(weights, names)
    return {"weights": weights, "hidden": hidden, "module": scorer.to_torch(), "metrics": data.get("metrics", {})}


__all__ = ["KINDS", "load", "save"]
