"""Plots people look at rather than read, as PNG (``m2 plot``, and the viewer's plots page).

* ``success``: mining success ratio by task length, one line per search variant (paper, fig. 4);
* ``calls``: model calls per successfully mined tree, by variant and task length (the
  efficiency the paper reports against vanilla MCTS);
* ``stages``: the model-in-the-loop's stages: held-out mining success, confirmed success,
  data quality, judge and step accuracy (the loop streams' ``stage_finished`` events);
* ``tsne``: the original and recycled intents, embedded and laid out by t-SNE
  (:func:`evaluation.diversity.tsne_plot`; loads the embedding model).

Each figure reads the store through the reducer (a tree's numbers are its fold) or the
plain views, never interprets payloads a second way.  Figures are drawn with matplotlib's
object API (no global pyplot state), so a threaded server can draw them.
"""

from __future__ import annotations

import io
import tempfile
import threading
from collections import defaultdict
from pathlib import Path
from typing import Any, Callable

from evaluation.diversity import intent_sets, tsne_plot
from m2store import Store
from recycler import events as recycling
from viewer.tree import tree_progress

NAMES = ("success", "calls", "stages", "tsne")
_COLORS = {"m2": "#2a9d8f", "orchestra": "#e9c46a", "judge": "#f4a261", "vanilla": "#e76f51"}
_TSNE_LOCK = threading.Lock()  # the t-SNE picture is drawn with pyplot (module state)


class NoData(ValueError):
    """Nothing to plot yet; the message says what to do."""


def tree_rows(store: Store) -> list[dict[str, Any]]:
    """Per tree: variant, task length, finished, success and model calls (from its fold)."""
    _, rows = store.sql("SELECT tree_id, variant, task_length FROM trees ORDER BY started_at, tree_id")
    out = []
    for tree_id, variant, length in rows:
        p = tree_progress(recycling.fold(store.events(tree_id), tree_id))
        out.append({"tree_id": tree_id, "variant": variant or "?", "length": length, "finished": p["finished"],
                    "success": bool(p["successes"]), "model_calls": p["model_calls"]})
    return out


def success_by_length(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (variant, task length) of the finished trees that have one: trees, successes, success ratio."""
    groups: dict[tuple[str, int], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if r["finished"] and r["length"] is not None:
            groups[(r["variant"], r["length"])].append(r)
    return [{"variant": v, "length": n, "trees": len(g), "successes": sum(x["success"] for x in g),
             "ratio": sum(x["success"] for x in g) / len(g)} for (v, n), g in sorted(groups.items())]


def calls_per_success(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (variant, task length or None) of the finished trees: model calls per success (None: no success)."""
    groups: dict[tuple[str, int | None], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if r["finished"]:
            groups[(r["variant"], r["length"])].append(r)
    out = []
    for (v, n), g in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1] if kv[0][1] is not None else -1)):
        wins, calls = sum(x["success"] for x in g), sum(x["model_calls"] for x in g)
        out.append({"variant": v, "length": n, "trees": len(g), "successes": wins, "model_calls": calls,
                    "calls_per_success": calls / wins if wins else None})
    return out


def loop_stages(store: Store) -> list[dict[str, Any]]:
    """The finished stages of every loop, in order, with their held-out figures."""
    _, rows = store.sql("SELECT stream_id FROM events WHERE type = 'stage_finished' GROUP BY stream_id "
                        "ORDER BY min(seq)")
    finished = sorted((ev for (stream,) in rows for ev in store.events(stream) if ev.type == "stage_finished"),
                      key=lambda ev: ev.seq)
    out = []
    for ev in finished:
        p, e = ev.payload, ev.payload.get("evaluation") or {}
        ja = e.get("judge_accuracy") or {}
        out.append({"loop_id": p["loop_id"], "stage": p["stage"], "index": p["index"],
                    "intents": (p.get("mined") or {}).get("intents"), "msr": e.get("msr"),
                    "confirmed_sr": e.get("confirmed_sr"), "dqa": e.get("dqa"),
                    "judge_positive": ja.get("positive"), "judge_negative": ja.get("negative"),
                    "step_accuracy": e.get("step_accuracy")})
    return out


# -- drawing -------------------------------------------------------------------------------
def _figure(w: float = 6.4, h: float = 4.0):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=120)
    ax = fig.add_subplot()
    ax.spines[["top", "right"]].set_visible(False)
    ax.grid(axis="y", alpha=0.3)
    return fig, ax


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _color(variant: str) -> str | None:
    return _COLORS.get(variant)


def plot_success(data: list[dict[str, Any]]) -> bytes:
    """PNG: success ratio (%) by task length, a line per variant; NoData for no rows."""
    if not data:
        raise NoData("no finished trees with a task length yet; mine some with 'm2 mine'")
    fig, ax = _figure()
    by: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for d in data:
        by[d["variant"]].append(d)
    for variant, ds in sorted(by.items()):
        xs, ys = [d["length"] for d in ds], [100 * d["ratio"] for d in ds]
        ax.plot(xs, ys, marker="o", label=variant, color=_color(variant))
        for d, y in zip(ds, ys):
            ax.annotate(f"{d['successes']}/{d['trees']}", (d["length"], y), textcoords="offset points",
                        xytext=(0, 6), ha="center", fontsize=7, color="#555")
    ax.set_xlabel("task length (reference steps)")
    ax.set_ylabel("mining success ratio (%)")
    ax.set_ylim(-5, 110)
    ax.set_xticks(sorted({d["length"] for d in data}))
    ax.set_title("Mining success by task length")
    ax.legend(title="variant", fontsize=8)
    return _png(fig)


def plot_calls(data: list[dict[str, Any]]) -> bytes:
    """PNG: model calls per success, bars by task length and variant; NoData when nothing succeeded."""
    data = [d for d in data if d["calls_per_success"] is not None]
    if not data:
        raise NoData("no successfully mined tree yet; mine some with 'm2 mine'")
    fig, ax = _figure()
    variants = sorted({d["variant"] for d in data})
    lengths = sorted({d["length"] for d in data}, key=lambda n: -1 if n is None else n)
    width = 0.8 / len(variants)
    for i, v in enumerate(variants):
        xs, ys, labels = [], [], []
        for j, n in enumerate(lengths):
            d = next((d for d in data if d["variant"] == v and d["length"] == n), None)
            if d:
                xs.append(j + (i - (len(variants) - 1) / 2) * width)
                ys.append(d["calls_per_success"])
                labels.append(f"{d['calls_per_success']:.0f}")
        bars = ax.bar(xs, ys, width * 0.95, label=v, color=_color(v))
        ax.bar_label(bars, labels=labels, fontsize=7, padding=2)
    ax.set_xticks(range(len(lengths)), ["?" if n is None else str(n) for n in lengths])
    ax.set_xlabel("task length (reference steps)")
    ax.set_ylabel("model calls per successful tree")
    ax.set_title("Model calls per success by variant")
    ax.legend(title="variant", fontsize=8)
    return _png(fig)


def plot_stages(data: list[dict[str, Any]]) -> bytes:
    """PNG: the latest loop's measures (%) by stage; NoData when no stage has finished."""
    if not data:
        raise NoData("no finished stage of the model-in-the-loop yet; run 'm2 loop'")
    fig, ax = _figure(7.0, 4.0)
    loops = list(dict.fromkeys(d["loop_id"] for d in data))
    ds = [d for d in data if d["loop_id"] == loops[-1]]  # the latest loop
    xs = [d["stage"] for d in ds]
    for key, label, marker in (("msr", "held-out MSR", "o"), ("confirmed_sr", "confirmed success", "s"),
                               ("dqa", "data quality (DQA)", "^"), ("judge_positive", "judge acc. (success)", "v"),
                               ("judge_negative", "judge acc. (failure)", "<"),
                               ("step_accuracy", "step accuracy", "D")):
        ys = [None if d[key] is None else 100 * d[key] for d in ds]
        if any(y is not None for y in ys):
            ax.plot(xs, [float("nan") if y is None else y for y in ys], marker=marker, label=label)
    ax.set_ylim(-5, 105)
    ax.set_ylabel("%")
    ax.set_xlabel("stage")
    ax.set_title(f"Model-in-the-loop by stage ({loops[-1]})")
    ax.legend(fontsize=7, ncols=2)
    return _png(fig)


def plot_tsne(sets) -> bytes:
    """PNG: the intent sets' t-SNE layout (one drawing at a time); NoData for fewer than 3 intents."""
    with _TSNE_LOCK, tempfile.TemporaryDirectory(prefix="m2-tsne-") as tmp:
        path = Path(tmp) / "tsne.png"
        try:
            tsne_plot(sets, path)
        except ValueError as err:
            raise NoData(f"{err}; mine and recycle more ('m2 mine', 'm2 recycle --all')") from None
        return path.read_bytes()


# name -> (what it reads from the store, how it is drawn)
PLOTS: dict[str, tuple[Callable[[Store], Any], Callable[[Any], bytes]]] = {
    "success": (lambda store: success_by_length(tree_rows(store)), plot_success),
    "calls": (lambda store: calls_per_success(tree_rows(store)), plot_calls),
    "stages": (loop_stages, plot_stages),
    "tsne": (intent_sets, plot_tsne),
}


def gather(name: str, store: Store) -> Any:
    """What plot ``name`` needs from the store (quick; the store is not needed to draw)."""
    return PLOTS[name][0](store)


def draw(name: str, data: Any) -> bytes:
    """The PNG bytes of plot ``name`` from :func:`gather`'s data; raises NoData when empty."""
    return PLOTS[name][1](data)


def render(name: str, store: Store) -> bytes:
    """The PNG bytes of plot ``name`` (one of :data:`NAMES`); raises NoData when there is none."""
    return draw(name, gather(name, store))


__all__ = ["NAMES", "NoData", "PLOTS", "calls_per_success", "draw", "gather", "loop_stages", "render",
           "success_by_length", "tree_rows"]
