"""Cost accounting: what mining (and recycling) cost, from the usage the events record.

Every model answer in the log carries a :class:`m2store.events.Usage` (calls, prompt and
completion tokens, latency) and every executed action an
:class:`~m2store.events.EnvironmentCost` (steps, device seconds).  This module adds them
up per run, tree, mined trajectory and image, and prices them with a table from the
config::

    [prices]
    currency = "USD"
    device_per_hour = 0.40              # an emulator or phone slot

    [prices.openai]                     # every model of a backend kind ...
    prompt_per_mtok = 0.50
    completion_per_mtok = 1.50

    [prices.openai."qwen2.5-vl-72b"]    # ... or one model ("openai:qwen2.5-vl-72b" in the log)
    prompt_per_mtok = 0.80
    completion_per_mtok = 0.80
    per_call = 0.0
    per_hour = 0.0                      # self-hosted: model latency x the GPU's hourly price

    [prices."offline-judge"]            # a backend recorded under a name without a colon
    per_call = 0.0

A backend is recorded by name (``kind:model`` for the served backends); its price is
``[prices.kind."model"]``, else ``[prices.kind]``, else ``[prices."name"]``; calls of a
backend without a price count as unpriced (money 0) and are listed.

Where a call belongs: candidates to the InferAgent's backend named in the candidate;
merging and ranking to the tree's OrchestraAgent; judgments to the backend in the
judgment; a vanilla rollout (InferAgent steps and outcome checks) to the first InferAgent.

A **mined trajectory** is the path to a node judged success, or a recycled path (the judge
verified it against a recycled intent); it has one **image** per step (the screen each
action was taken on), as in the paper's count (20k images in 2,565 trajectories, $466 in
all: $0.02 per image).  A trajectory's *share* is its tree's money divided by the tree's
trajectories; its *path* cost is what was spent at the nodes on its path.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

from m2core import configfile
from m2core.errors import UsageError
from m2store import Store, readers
from m2store.catalog import catalog_of, shallow
from m2store.reducer import TreeState
from recycler.events import RecyclingState, fold

_PRICE_KEYS = ("prompt_per_mtok", "completion_per_mtok", "per_call", "per_hour")


class PriceError(UsageError):
    """A price table the user must fix; the message says what and where."""


@dataclass(frozen=True)
class Price:
    prompt_per_mtok: float = 0.0
    completion_per_mtok: float = 0.0
    per_call: float = 0.0
    per_hour: float = 0.0  # of model latency (a self-hosted GPU's price)

    def of(self, usage: Mapping[str, Any]) -> float:
        """The money for a usage: tokens per million, calls, and model latency per hour."""
        return (usage.get("prompt_tokens", 0) * self.prompt_per_mtok / 1e6
                + usage.get("completion_tokens", 0) * self.completion_per_mtok / 1e6
                + usage.get("calls", 0) * self.per_call
                + usage.get("latency_s", 0.0) * self.per_hour / 3600.0)


def _price(table: Mapping[str, Any], where: str) -> Price:
    values = {}
    for k, v in table.items():
        if isinstance(v, dict):
            continue  # a model's own table, read by the caller
        if k not in _PRICE_KEYS:
            raise PriceError(f"{where}: unknown key {k!r}; expected {', '.join(_PRICE_KEYS)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
            raise PriceError(f"{where}.{k}: a price must be a number >= 0, not {v!r}")
        values[k] = float(v)
    return Price(**values)


@dataclass(frozen=True)
class PriceTable:
    currency: str = "USD"
    device_per_hour: float = 0.0
    prices: Mapping[str, Price] = field(default_factory=dict)  # "kind", "kind:model" or a name

    @classmethod
    def from_config(cls, section: Mapping[str, Any] | None, where: str = "prices") -> "PriceTable":
        """The table of a ``[prices]`` section (per backend kind and ``kind:model``); PriceError names a bad entry."""
        section = dict(section or {})
        currency = section.pop("currency", "USD")
        if not isinstance(currency, str) or not currency:
            raise PriceError(f"{where}.currency must be a name such as \"USD\"")
        device = section.pop("device_per_hour", 0.0)
        if isinstance(device, bool) or not isinstance(device, (int, float)) or device < 0:
            raise PriceError(f"{where}.device_per_hour must be a number >= 0, not {device!r}")
        prices: dict[str, Price] = {}
        for kind, table in section.items():
            if not isinstance(table, dict):
                raise PriceError(f"{where}.{kind} must be a table of prices, e.g. [{where}.{kind}] per_call = 0.001")
            if any(not isinstance(v, dict) for v in table.values()):
                prices[kind] = _price(table, f"{where}.{kind}")
            for model, sub in table.items():
                if isinstance(sub, dict):
                    prices[f"{kind}:{model}"] = _price(sub, f"{where}.{kind}.{model}")
        return cls(currency, float(device), prices)

    @classmethod
    def load(cls, path: str | Path | None) -> "PriceTable":
        """The ``[prices]`` section of a TOML config (a mining config may hold it); none: no prices."""
        if path is None:
            return cls()
        p = Path(path)
        data = configfile.read_toml(p, PriceError)
        if "prices" not in data:
            raise PriceError(f"{p} has no [prices] section; add one (see 'm2 cost --help')")
        try:
            return cls.from_config(data["prices"])
        except PriceError as err:  # the file first, then the table's own path ([prices.openai] ...)
            raise PriceError(f"{p}: {err}") from None

    def price(self, backend: str) -> Price | None:
        """The backend's price (``kind:model``, else its kind's); None: unpriced."""
        kind = backend.partition(":")[0]
        return self.prices.get(backend) or (self.prices.get(kind) if ":" in backend else None)


# -- tallies ------------------------------------------------------------------------------
@dataclass
class Tally:
    calls: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0
    device_s: float = 0.0
    env_steps: int = 0
    money: float = 0.0
    unpriced_calls: int = 0

    def add(self, other: "Tally") -> "Tally":
        """Add another tally's counts into this one, in place; returns this one."""
        for f in dataclasses.fields(self):
            setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))
        return self

    def to_dict(self) -> dict[str, Any]:
        """The tally's fields as a dict."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Charge:
    """One priced record of the log: a model answer or an executed action."""

    node_id: int
    role: str  # infer | orchestra | judge | rollout | device | another package's event type
    backend: str
    tally: Tally


def _charge(sp: readers.Spent, agents: Mapping[str, Any], prices: PriceTable) -> Charge:
    """A :class:`m2store.readers.Spent` priced: a model answer at its backend's price, an
    environment cost at the device's."""
    if sp.role == "device":
        return Charge(sp.node_id, "device", "device", Tally(device_s=sp.device_s, env_steps=sp.env_steps,
                                                             money=sp.device_s * prices.device_per_hour / 3600.0))
    name = readers.backend(sp, agents)
    price = prices.price(name)
    t = Tally(calls=sp.calls, prompt_tokens=sp.prompt_tokens, completion_tokens=sp.completion_tokens,
              latency_s=sp.latency_s, money=price.of(sp._asdict()) if price else 0.0,
              unpriced_calls=0 if price else sp.calls)
    return Charge(sp.node_id, sp.role, name, t)


def charges(events: Iterable[Any], prices: PriceTable, agents: Mapping[str, Any]) -> Iterator[Charge]:
    """Every cost the tree's events record (:func:`m2store.readers.spent`), attributed to a
    node, a role and a backend (``agents``: the tree's, ``TreeState.agents``, for the answers
    whose event names no backend)."""
    for ev in events:
        if catalog_of(ev.type) is not None:
            for sp in readers.spent(shallow(ev)):
                yield _charge(sp, agents, prices)


def node_tally(events: Iterable[Any], node_id: int, prices: PriceTable, agents: Mapping[str, Any]) -> Tally:
    """What was spent at one node (the tree's own charges, filtered)."""
    t = Tally()
    for ch in charges(events, prices, agents):
        if ch.node_id == node_id:
            t.add(ch.tally)
    return t


# -- per tree, trajectory, run ---------------------------------------------------------------
@dataclass
class TrajectoryCost:
    tree_id: str
    node_id: int
    source: str  # mined | recycled
    length: int  # steps = images
    path: Tally  # spent at the nodes on the path
    share: float  # the tree's money / the tree's trajectories

    def to_dict(self) -> dict[str, Any]:
        """The trajectory's cost as a JSON-ready dict."""
        return {"tree_id": self.tree_id, "node_id": self.node_id, "source": self.source, "length": self.length,
                "path": self.path.to_dict(), "share": self.share}


@dataclass
class TreeCost:
    tree_id: str
    run_id: str | None
    task_id: str | None
    variant: str | None
    task_length: int | None
    success: bool
    total: Tally
    by_backend: dict[str, Tally]
    by_role: dict[str, Tally]
    by_node: dict[int, Tally]
    trajectories: list[TrajectoryCost]

    @property
    def images(self) -> int:
        """Screenshots in the tree's trajectories: the sum of their steps."""
        return sum(t.length for t in self.trajectories)

    def summary(self) -> dict[str, Any]:
        """What the tree page shows: the total, trajectories and images, and the split by role."""
        return {"total": self.total.to_dict(), "trajectories": len(self.trajectories), "images": self.images,
                "by_role": {k: v.to_dict() for k, v in sorted(self.by_role.items())}}

    def to_dict(self) -> dict[str, Any]:
        """The tree's cost as a JSON-ready dict: total, counts, and splits by backend and role."""
        return {"tree_id": self.tree_id, "run_id": self.run_id, "task_id": self.task_id, "variant": self.variant,
                "task_length": self.task_length, "success": self.success, "total": self.total.to_dict(),
                "trajectories": len(self.trajectories), "images": self.images,
                "by_backend": {k: v.to_dict() for k, v in sorted(self.by_backend.items())},
                "by_role": {k: v.to_dict() for k, v in sorted(self.by_role.items())}}


def tree_cost(tree_id: str, events: Sequence[Any], prices: PriceTable,
              state: RecyclingState | TreeState | None = None) -> TreeCost:
    """The tree's costs (``state``: its fold, if the caller has it; a bare ``TreeState``
    counts no recycled trajectories)."""
    state = state if state is not None else fold(events, tree_id)
    recycled, state = (state.recycled, state.tree) if isinstance(state, RecyclingState) else ({}, state)
    total, by_backend, by_role, by_node = Tally(), {}, {}, {}
    for ch in charges(events, prices, state.agents):
        total.add(ch.tally)
        by_backend.setdefault(ch.backend, Tally()).add(ch.tally)
        by_role.setdefault(ch.role, Tally()).add(ch.tally)
        by_node.setdefault(ch.node_id, Tally()).add(ch.tally)
    ends = [(n, "mined") for n in state.successes] + [(n, "recycled") for n in sorted(recycled)]
    share = total.money / len(ends) if ends else 0.0
    trajectories = []
    for nid, source in ends:
        path = state.path_to(nid)
        spent = Tally()
        for i in path:
            if i in by_node:
                spent.add(by_node[i])
        trajectories.append(TrajectoryCost(tree_id, nid, source, len(path) - 1, spent, share))
    task = state.task or {}
    length = task.get("length")
    return TreeCost(tree_id, state.run_id, task.get("task_id"), state.config.get("variant"),
                    int(length) if isinstance(length, (int, float)) else None, bool(state.successes),
                    total, by_backend, by_role, by_node, trajectories)


@dataclass
class CostReport:
    currency: str
    trees: list[TreeCost]

    @property
    def total(self) -> Tally:
        """The sum over every tree (a new tally)."""
        t = Tally()
        for tree in self.trees:
            t.add(tree.total)
        return t

    def runs(self) -> dict[str, dict[str, Any]]:
        """Per run id (``-``: none): trees, successes, trajectories, images and the total tally."""
        out: dict[str, dict[str, Any]] = {}
        for tree in self.trees:
            r = out.setdefault(tree.run_id or "-", {"trees": 0, "successes": 0, "trajectories": 0, "images": 0,
                                                   "total": Tally()})
            r["trees"] += 1
            r["successes"] += tree.success
            r["trajectories"] += len(tree.trajectories)
            r["images"] += tree.images
            r["total"].add(tree.total)
        return out

    def by_backend(self) -> dict[str, Tally]:
        """Per backend, sorted by name: its tally over every tree."""
        out: dict[str, Tally] = {}
        for tree in self.trees:
            for k, v in tree.by_backend.items():
                out.setdefault(k, Tally()).add(v)
        return dict(sorted(out.items()))

    def unpriced(self) -> list[str]:
        """The backends with calls the price table has no price for."""
        return [k for k, v in self.by_backend().items() if v.unpriced_calls]

    def summary(self) -> dict[str, Any]:
        """The totals, money and calls per trajectory, money per image (None when there are none)."""
        total = self.total
        trajectories = sum(len(t.trajectories) for t in self.trees)
        images = sum(t.images for t in self.trees)
        return {"currency": self.currency, "trees": len(self.trees), "trajectories": trajectories,
                "images": images, **total.to_dict(),
                "money_per_trajectory": total.money / trajectories if trajectories else None,
                "money_per_image": total.money / images if images else None,
                "calls_per_trajectory": total.calls / trajectories if trajectories else None,
                "unpriced_backends": self.unpriced()}

    def to_dict(self) -> dict[str, Any]:
        """What ``m2 cost --json`` prints: the summary, runs, backends, trees and trajectories."""
        return {"summary": self.summary(),
                "runs": {k: {**{kk: vv for kk, vv in v.items() if kk != "total"}, **v["total"].to_dict()}
                         for k, v in self.runs().items()},
                "backends": {k: v.to_dict() for k, v in self.by_backend().items()},
                "trees": [t.to_dict() for t in self.trees],
                "trajectories": [tr.to_dict() for t in self.trees for tr in t.trajectories]}


def store_cost(store: Store, prices: PriceTable, tree_ids: Sequence[str] | None = None) -> CostReport:
    """The cost of the given trees (ids or unique prefixes; None: every tree) at these prices."""
    ids = store.tree_ids() if tree_ids is None else [store.resolve_tree(t) for t in tree_ids]
    return CostReport(prices.currency, [tree_cost(tid, store.events(tid), prices) for tid in ids])


__all__ = ["Charge", "CostReport", "Price", "PriceError", "PriceTable", "Tally", "TrajectoryCost", "TreeCost",
           "charges", "node_tally", "store_cost", "tree_cost"]
