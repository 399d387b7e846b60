"""Intent diversity: the original and the recycled intents embedded with the packaged
sentence model (all-MiniLM-L6-v2, :func:`m2agents.embedding.get_embedder`), their
dispersion (mean pairwise cosine distance), and a t-SNE picture like the paper's figure 1
(right)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from m2agents.embedding import get_embedder
from m2store import Store


@dataclass(frozen=True)
class IntentSets:
    original: list[str]  # one per tree (the mined intent)
    recycled: list[str]  # one per recycled trajectory


def intent_sets(store: Store, tree_ids: Sequence[str] | None = None) -> IntentSets:
    """The trees' own intents and their recycled intents (from the views)."""
    where, args = "", []
    if tree_ids is not None:
        if not tree_ids:
            return IntentSets([], [])
        where = f" WHERE tree_id IN ({', '.join('?' * len(tree_ids))})"
        args = list(tree_ids)
    original = [r[0] for r in store.con.execute(f"SELECT intent FROM trees{where} ORDER BY started_at, tree_id",
                                                 args).fetchall()]
    recycled = [r[0] for r in store.con.execute(f"SELECT intent FROM recycled{where} ORDER BY seq", args).fetchall()]
    return IntentSets(original, recycled)


def embed(texts: Sequence[str]) -> np.ndarray:
    """The unit embedding (384-d) of each text; an empty (0, 384) array for none."""
    if not texts:
        return np.zeros((0, 384), dtype=np.float32)
    return get_embedder().encode(list(texts))


def dispersion(vectors: np.ndarray) -> float:
    """Mean pairwise cosine distance (1 - cos) over distinct pairs; 0 for fewer than 2."""
    n = len(vectors)
    if n < 2:
        return 0.0
    v = vectors / np.maximum(np.linalg.norm(vectors, axis=1, keepdims=True), 1e-12)
    sims = v @ v.T
    iu = np.triu_indices(n, k=1)
    return float(np.mean(1.0 - sims[iu]))


@dataclass(frozen=True)
class Diversity:
    original: int
    recycled: int
    distinct_original: int
    distinct_all: int
    dispersion_original: float
    dispersion_all: float

    def to_dict(self) -> dict[str, float]:
        """The counts and dispersions as a dict."""
        return dict(self.__dict__)


def measure(sets: IntentSets) -> tuple[Diversity, np.ndarray, np.ndarray]:
    """The diversity of the original and the original-plus-recycled intents, and their embeddings."""
    vo, vr = embed(sets.original), embed(sets.recycled)
    both = np.concatenate([vo, vr]) if len(vr) else vo
    d = Diversity(len(sets.original), len(sets.recycled), len({s.casefold() for s in sets.original}),
                  len({s.casefold() for s in sets.original + sets.recycled}), dispersion(vo), dispersion(both))
    return d, vo, vr


def tsne_plot(sets: IntentSets, path: str | Path, *, seed: int = 0, title: str | None = None) -> Diversity:
    """Write a t-SNE scatter of the original (blue) and recycled (red) intents to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.manifold import TSNE

    d, vo, vr = measure(sets)
    vecs = np.concatenate([vo, vr]) if len(vr) else vo
    if len(vecs) < 3:
        raise ValueError(f"a t-SNE picture needs at least 3 intents, there are {len(vecs)}")
    perplexity = float(max(2.0, min(30.0, (len(vecs) - 1) / 3.0)))
    xy = TSNE(n_components=2, perplexity=perplexity, metric="cosine", init="random", random_state=seed,
              max_iter=1000).fit_transform(vecs.astype(np.float64))
    fig, ax = plt.subplots(figsize=(7, 6), dpi=120)
    n = len(vo)
    ax.scatter(xy[:n, 0], xy[:n, 1], s=36, c="#1f77b4", label=f"original intents ({len(vo)})", alpha=0.85)
    if len(vr):
        ax.scatter(xy[n:, 0], xy[n:, 1], s=36, c="#d62728", marker="^", label=f"recycled intents ({len(vr)})",
                   alpha=0.85)
    ax.set_title(title or f"Intent diversity (t-SNE): dispersion {d.dispersion_original:.3f} original, "
                          f"{d.dispersion_all:.3f} with recycled", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return d


__all__ = ["Diversity", "IntentSets", "dispersion", "embed", "intent_sets", "measure", "tsne_plot"]
