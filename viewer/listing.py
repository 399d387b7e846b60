"""The runs and trees of a store, filtered by task, app, variant, outcome, length and run,
with the count of trees behind every filter value (from the plain views ``trees`` and
``events``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from m2store import Store, queries

# filter name -> column of a tree row
FILTERS = {"task": "template", "app": "app", "variant": "variant", "outcome": "outcome",
           "length": "task_length", "run": "run_id"}
RUNNING = "running"  # the outcome of a tree that has not finished

_TREES = ("SELECT tree_id, task_id, template, app, task_length, variant, run_id, outcome, success, iterations, "
          "nodes, intent, started_at FROM trees ORDER BY started_at, tree_id")


def tree_rows(store: Store) -> list[dict[str, Any]]:
    """Every tree's row of the ``trees`` view, oldest first, gaps filled (outcome ``running``, the rest ``-``)."""
    cols, rows = store.sql(_TREES)
    out = []
    for r in rows:
        d = dict(zip(cols, r))
        d["outcome"] = d["outcome"] or RUNNING
        d["template"] = d["template"] or d["task_id"] or "-"
        for k in ("app", "variant", "run_id"):
            d[k] = d[k] or "-"
        out.append(d)
    return out


def _value(row: Mapping[str, Any], name: str) -> str:
    v = row[FILTERS[name]]
    return "-" if v is None else str(v)


@dataclass(frozen=True)
class Listing:
    trees: list[dict[str, Any]]  # the trees that pass the filters
    total: int  # trees in the store
    facets: dict[str, list[tuple[str, int]]]  # filter -> (value, trees with it under the other filters)
    chosen: dict[str, str]


def listing(store: Store, params: Mapping[str, str]) -> Listing:
    """The trees passing the filters in ``params``, and per filter each value's count under the others."""
    chosen = {k: params[k] for k in FILTERS if params.get(k)}
    rows = tree_rows(store)

    def passes(row: Mapping[str, Any], skip: str | None = None) -> bool:
        return all(_value(row, k) == v for k, v in chosen.items() if k != skip)

    facets = {}
    for name in FILTERS:
        counts: dict[str, int] = {}
        for r in rows:
            if passes(r, skip=name):
                counts[_value(r, name)] = counts.get(_value(r, name), 0) + 1
        facets[name] = sorted(counts.items(), key=lambda kv: (kv[0] == "-", _sort_key(kv[0])))
    return Listing([r for r in rows if passes(r)], len(rows), facets, chosen)


def _sort_key(v: str) -> tuple:
    return (0, int(v), "") if v.isdigit() else (1, 0, v)


def runs(store: Store) -> list[dict[str, Any]]:
    """Each mining run: when it started, its trees, how many finished and succeeded."""
    return queries.runs(store)


__all__ = ["FILTERS", "Listing", "RUNNING", "listing", "runs", "tree_rows"]
