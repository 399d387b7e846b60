"""The CPU path of training: the offline agents' small torch scorers, trained on mined data.

The offline InferAgent (and the OrchestraAgent, which ranks with the same scorer) scores every
option a screen affords with a linear model over :data:`m2agents.offline.FEATURES`; the
offline JudgeAgent's process logit is a linear model over ``JUDGE_FEATURES``.  Both start
from the hand-tuned weights and are trained here from the log, the same data the LoRA path
exports:

* **action scorer** — one *decision* per node on a success path that has children: the
  positive is the child on a success path, the negatives are its siblings that were never
  on one (judged failure, could not be executed, judged lower, or not tried).  Each
  child's action is matched to the option the agent enumerates on the parent's screen
  (``OfflineInferAgent.rank`` → options with their feature vectors,
  :func:`m2core.actions.equivalent`).  Loss: softmax cross-entropy of the positive among
  the decision's options, plus an L2 pull towards the starting weights.
* **process scorer** — *valid* = every executed step of a success path, *invalid* = the
  executed wrong branches beside them.  Logistic regression on the judge's features.

The judge's feature vector is read through its public API only: ``OfflineJudgeAgent`` takes
``weights=``, and with a one-hot weight vector its ``process(...).logit_valid`` is exactly
that feature.

A scorer file is ``torch.save`` of ``{"kind": "infer" | "judge", "features": [...],
"state_dict": ..., "metrics": ...}``; ``[agents.infer] backend = "offline"
scorer = "infer.pt"`` (and ``[agents.judge] ... scorer = "judge.pt"``) loads it
(:func:`m2agents.scorer_file.load`).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from environments.phone import TASKS, VirtualPhone, instantiate, reference_solution
from m2agents import offline
from m2agents.offline import JUDGE_WEIGHTS, WEIGHTS, OfflineOrchestraAgent
from m2agents.offline.features import (
    FEATURES,
    HAND_JUDGE_WEIGHTS,
    HAND_WEIGHTS,
    JUDGE_FEATURES,
    LEARNED,
    ResidualScorer,
    hidden_of,
    residual_module,
)
from m2agents.offline.intent import norm, parse_intent
from m2agents.offline.screen import inside
from m2agents.scorer_file import load as load_scorer_file
from m2agents.scorer_file import save  # noqa: F401  (trainer.scorers.save: the trainer writes scorer files)
from m2core.actions import Action, equivalent
from m2core.agents import Step
from m2core.environment import element_at
from m2core.errors import UsageError
from miner import scratch
from miner.search import Agents, SearchConfig, history
from miner.session import UIXmlCodec


class ScorerError(UsageError):
    """A training request the user must change (no data, bad file); one line."""


# -- datasets ----------------------------------------------------------------------------
@dataclass
class Decision:
    """One choice point: the positive option's features and its negatives'."""

    key: str  # tree id (or warm-up task id) and node: the split is by this key's tree
    group: str  # what keeps related decisions in one split (a tree)
    positive: np.ndarray
    negatives: np.ndarray  # (m, n_features)


@dataclass
class JudgeSample:
    key: str
    group: str
    features: np.ndarray
    label: int  # 1 valid, 0 invalid


@dataclass
class Dataset:
    decisions: list[Decision] = field(default_factory=list)
    judge: list[JudgeSample] = field(default_factory=list)

    def extend(self, other: "Dataset") -> "Dataset":
        """Append ``other``'s decisions and judge samples to this dataset; return it."""
        self.decisions += other.decisions
        self.judge += other.judge
        return self

    def fingerprint(self) -> str:
        """A sha256 over every sample's key and feature bytes (equal data, equal fingerprint)."""
        h = hashlib.sha256()
        for d in self.decisions:
            h.update(d.key.encode())
            h.update(d.positive.tobytes())
            h.update(d.negatives.tobytes())
        for s in self.judge:
            h.update(s.key.encode())
            h.update(s.features.tobytes())
            h.update(bytes([s.label]))
        return h.hexdigest()

    def sizes(self) -> dict[str, int]:
        """How many decisions, negatives, and valid and invalid judge samples the dataset holds."""
        return {"decisions": len(self.decisions), "negatives": int(sum(len(d.negatives) for d in self.decisions)),
                "judge_valid": sum(s.label == 1 for s in self.judge),
                "judge_invalid": sum(s.label == 0 for s in self.judge)}


def split_of(group: str, seed: int = 0, test: float = 0.2) -> str:
    """"test" for a ``test`` share of groups (by a seeded hash of ``group``), else "train"."""
    u = int(hashlib.sha256(f"{seed}\x00{group}".encode()).hexdigest()[:12], 16) / float(1 << 48)
    return "test" if u < test else "train"


class FeatureReader:
    """Feature vectors through the offline agents' public API (one embedder)."""

    def __init__(self, infer=None, judge_weights: dict[str, float] | None = None):
        self.offline = offline
        self.infer = infer or offline.OfflineInferAgent(0)
        self.judge = offline.OfflineJudgeAgent(embedder=self.infer.embedder)

    def options(self, intent: str, obs, history: Sequence[Step]):
        """The offline InferAgent's options for this screen with their scores, best first."""
        return self.infer.rank(intent, obs, history)

    def judge_features(self, intent: str, obs, history: Sequence[Step]) -> np.ndarray:
        """The offline JudgeAgent's process features of the path's last step."""
        return self.judge.features(intent, obs, history)


def _same(a: Action, b: Action, elements) -> bool:
    """Equivalent actions; the Enter key and the Enter button are one thing."""
    enter = {("key", "enter"), ("system_button", "enter")}
    ka = (a.action, (a.text or a.button or "").casefold())
    kb = (b.action, (b.text or b.button or "").casefold())
    if ka in enter and kb in enter:
        return True
    return a.action == b.action and equivalent(a, b, elements)


def _match(action: Action, options, elements) -> int | None:
    for i, (o, _s) in enumerate(options):
        if _same(o.action, action, elements):
            return i
    return None


def _success_set(state) -> set[int]:
    on = set()
    for nid in state.successes:
        on.update(state.path_to(nid))
    return on


def loop_erased(screens: Sequence[Any]) -> list[int]:
    """The indices of ``screens`` (a path's screens in order; None: unknown, never equal to
    another) whose steps the loop erasure keeps: wherever the path comes back to a screen, the
    steps in between went round a loop and are cut, and of each screen the last visit stays
    (its step is the one that went on).  The kept screens are all different, the first is the
    path's first screen and the step from each kept index reaches the next one's screen."""
    last = {u: i for i, u in enumerate(screens) if u is not None}
    kept, i = [], 0
    while i < len(screens):
        u = screens[i]
        i = last[u] if u is not None else i
        kept.append(i)
        i += 1
    return kept


def detours(state, path: Sequence[int]) -> set[int]:
    """The nodes of ``path`` whose step goes round a loop (:func:`loop_erased` over their UI
    trees): those steps demonstrate nothing."""
    ui = [(state.nodes[n].observation or {}).get("ui") for n in path]
    return set(path) - {path[i] for i in loop_erased(ui)}


def _observer(store, state, codec: UIXmlCodec):
    """The decoded observation of a node of ``state`` (decoded once)."""
    cache: dict[int, Any] = {}

    def obs(nid: int):
        if nid not in cache:
            ref = state.nodes[nid].observation
            cache[nid] = codec.decode(ref, store.get_blob(ref["screenshot"]), store.get_blob(ref["ui"]))
        return cache[nid]

    return obs


def from_store(store, tree_ids: Iterable[str] | None = None, *, judge: bool = True,
               reader: FeatureReader | None = None, max_negatives: int = 8) -> Dataset:
    """Decisions and judge samples from the finished trees of ``store`` (all, or ``tree_ids``);
    no decision at a success path's steps that go round a loop (:func:`detours`)."""
    if tree_ids is None:
        _, rows = store.sql("SELECT stream_id FROM events WHERE type = 'tree_finished' ORDER BY seq")
        tree_ids = [r[0] for r in rows]
    reader = reader or FeatureReader()
    codec = UIXmlCodec()
    out = Dataset()
    for tid in tree_ids:
        state = store.fold(tid)
        on = _success_set(state)
        if not on:
            continue
        loops = set().union(*(detours(state, state.path_to(n)) for n in state.successes))
        obs = _observer(store, state, codec)

        def hist(nid: int) -> list[Step]:
            path = state.path_to(nid)
            return [Step(action=state.nodes[c].action, description=state.nodes[c].description,
                         observation=obs(p)) for p, c in zip(path, path[1:])]

        for pid in sorted(on, key=lambda n: state.nodes[n].depth):  # root first: the agent's memory fills in order
            parent = state.nodes[pid]
            kids = [state.nodes[c] for c in parent.children if state.nodes[c].action is not None]
            pos = [k for k in kids if k.node_id in on]
            if not pos or parent.observation is None:
                continue
            o = obs(pid)
            h = hist(pid)
            options = reader.options(state.intent, o, h)
            els = o.elements
            pi = None if pid in loops else _match(pos[0].action, options, els)
            negs = []
            for k in kids:
                if k.node_id in on:
                    continue
                ni = _match(k.action, options, els)
                if ni is not None and ni != pi and ni not in negs:
                    negs.append(ni)
            if pi is not None and negs:
                out.decisions.append(Decision(f"{tid}/{pid}", tid, options[pi][0].vector(),
                                              np.stack([options[i][0].vector() for i in negs[:max_negatives]])))
            if judge:
                for k in kids:
                    if not k.expanded or k.observation is None:
                        continue
                    label = 1 if k.node_id in on else 0  # an executed sibling off every success path: invalid
                    out.judge.append(JudgeSample(f"{tid}/{k.node_id}", tid,
                                                 reader.judge_features(state.intent, obs(k.node_id), hist(k.node_id)),
                                                 label))
    return out


def from_recycled(store, records: Iterable[dict[str, Any]], *, reader: FeatureReader | None = None,
                  max_negatives: int = 8) -> Dataset:
    """Decisions from recycled trajectories (``recycler.recycle.recycled_intents`` records): the
    path to a recycled node is a verified demonstration of its recycled intent, so at each of
    its steps the positive is the path's action and the negatives are the other options the
    agent enumerates on that screen for that intent, best first (as for a reference solution);
    not at the steps that go round a loop (:func:`detours`)."""
    reader = reader or FeatureReader()
    codec = UIXmlCodec()
    out = Dataset()
    trees: dict[str, tuple[Any, Any]] = {}  # tree id -> (its state, its observations)
    for rec in records:
        tid, intent = rec["tree_id"], rec["intent"]
        if tid not in trees:
            state = store.fold(tid)
            trees[tid] = state, _observer(store, state, codec)
        state, obs = trees[tid]

        path = state.path_to(rec["node_id"])
        loops = detours(state, path)
        steps: list[Step] = []
        for p, c in zip(path, path[1:]):
            if state.nodes[p].observation is None:
                break
            o = obs(p)
            action = state.nodes[c].action
            options = reader.options(intent, o, steps)
            pi = None if p in loops else _match(action, options, o.elements)
            if pi is not None:
                negs = [j for j in range(len(options)) if j != pi][:max_negatives]
                if negs:
                    out.decisions.append(Decision(f"{tid}/{rec['node_id']}/recycled/{p}", tid, options[pi][0].vector(),
                                                  np.stack([options[j][0].vector() for j in negs])))
            steps = steps + [Step(action=action, description=state.nodes[c].description, observation=o)]
    return out


def from_reference(tasks: Sequence[Any], *, reader: FeatureReader | None = None, judge: bool = True,
                   max_negatives: int = 8, judge_negatives: int = 1, width: int = 1080,
                   height: int = 2400) -> Dataset:
    """Decisions from the reference solutions of virtual-phone template tasks (the warm-up data):
    positive = the reference action, negatives = the options the agent scores above it (else
    its best others); judge: valid = the screen after each reference step, invalid = the
    screens after the agent's ``judge_negatives`` best wrong options there (the siblings a
    search with K = ``judge_negatives`` + 1 would put beside the right step)."""
    reader = reader or FeatureReader()
    out = Dataset()
    phone = VirtualPhone(width=width, height=height)
    for task in tasks:
        obs = phone.reset(task)
        history: list[Step] = []
        for i, action in enumerate(reference_solution(task, phone)):
            options = reader.options(task.intent, obs, history)
            pi = _match(action, options, obs.elements)
            desc = options[pi][0].description if pi is not None else action.action
            if pi is not None:
                negs = [j for j in range(len(options)) if j != pi][:max_negatives]  # options come best first
                if negs:
                    out.decisions.append(Decision(f"{task.task_id}/{i}", task.task_id, options[pi][0].vector(),
                                                  np.stack([options[j][0].vector() for j in negs])))
                for j in negs[:judge_negatives] if judge else ():
                    wrong = options[j][0]
                    if wrong.action.action in ("terminate", "wait"):
                        continue
                    snap = phone.snapshot()
                    phone.execute(wrong.action)
                    wobs = phone.observe()
                    whist = history + [Step(wrong.action, wrong.description, obs)]
                    # a wrong step that changed nothing, or that the outcome model ends, is no process sample
                    if wobs.elements != obs.elements \
                            and reader.judge.outcome(task.intent, wobs, whist).status == "intermediate":
                        out.judge.append(JudgeSample(f"{task.task_id}/{i}/wrong{j}", task.task_id,
                                                     reader.judge_features(task.intent, wobs, whist), 0))
                    phone.restore(snap)
            if not history:
                out.decisions += _opening_decisions(task, obs, action, reader, max_negatives)
            phone.execute(action)
            new = phone.observe()
            history = history + [Step(action, desc, obs)]
            obs = new
            if judge and reader.judge.outcome(task.intent, obs, history).status == "intermediate":
                out.judge.append(JudgeSample(f"{task.task_id}/{i}", task.task_id,
                                             reader.judge_features(task.intent, obs, history), 1))
    return out


def _opening_decisions(task, obs, action: Action, reader: FeatureReader, max_negatives: int) -> list[Decision]:
    """The first step taps the icon of an app the intent names: the same decision on a home
    screen without that icon, where the right step is to open the app by name.  Every template's
    app has an icon, so without these no reference step would ever open one (and nothing would
    learn that an app missing from the screen is opened, not looked for among the others)."""
    if action.action != "click" or action.coordinate is None:
        return []
    icon = element_at(obs.elements, *action.coordinate, want="clickable")
    label = (icon.text or icon.content_desc).strip() if icon is not None else ""
    if not label or not any(norm(a) == norm(label) for a in parse_intent(task.intent).app_names):
        return []
    bare = dataclasses.replace(obs, elements=tuple(e for e in obs.elements if e is not icon and not inside(e, icon)))
    options = reader.options(task.intent, bare, [])
    pi = next((i for i, (o, _) in enumerate(options)
               if o.action.action == "open" and norm(o.action.text or "") == norm(label)), None)
    negs = [j for j in range(len(options)) if j != pi][:max_negatives]
    if pi is None or not negs:
        return []
    return [Decision(f"{task.task_id}/open", task.task_id, options[pi][0].vector(),
                     np.stack([options[j][0].vector() for j in negs]))]


def from_search(tasks: Sequence[Any], *, reader: FeatureReader | None = None, config: Any = None,
                width: int = 1080, height: int = 2400) -> Dataset:
    """Judge samples from search trees on virtual-phone template tasks: every executed node, valid
    when its path is a prefix of the task's reference solution, invalid otherwise — the branches
    the search really explores, which the reference alone does not show."""
    reader = reader or FeatureReader()
    config = config or SearchConfig(c=0.3)
    agents = Agents(infer=[(reader.infer, config.k)], judge=reader.judge,
                    orchestra=OfflineOrchestraAgent(embedder=reader.infer.embedder, scorer=reader.infer.scorer))
    out = Dataset()
    for task in tasks:
        phone = VirtualPhone(width=width, height=height, seed=task.seed)
        phone.renderer.encode = lambda ops: b""  # the offline agents read the UI tree, never pixels
        ref = reference_solution(task, phone)
        got = scratch.mine(task, phone, agents, config, seed=task.seed)
        tree, ctx = got.tree, got.context
        for nid, node in tree.nodes.items():
            if not nid or not node.expanded or node.ok is False or node.status in ("success", "failure"):
                continue
            steps = history(ctx, tree, nid)
            on_ref = len(steps) <= len(ref) and all(
                _same(st.action, r, st.observation.elements) for st, r in zip(steps, ref))
            out.judge.append(JudgeSample(f"{task.task_id}/search/{nid}", task.task_id,
                                         reader.judge_features(task.intent, ctx.observations[nid], steps),
                                         int(on_ref)))
    return out


# -- training ----------------------------------------------------------------------------
def _pad(decisions: Sequence[Decision], n_features: int):
    import torch

    m = max(len(d.negatives) for d in decisions)
    x = np.zeros((len(decisions), m + 1, n_features), dtype=np.float32)
    mask = np.zeros((len(decisions), m + 1), dtype=bool)
    for i, d in enumerate(decisions):
        x[i, 0] = d.positive
        x[i, 1:1 + len(d.negatives)] = d.negatives
        mask[i, :1 + len(d.negatives)] = True
    return torch.from_numpy(x), torch.from_numpy(mask)


def decision_accuracy(module, decisions: Sequence[Decision]) -> float | None:
    """Share of decisions whose positive scores strictly above every negative."""
    import torch

    if not decisions:
        return None
    x, mask = _pad(decisions, decisions[0].positive.shape[0])
    with torch.no_grad():
        s = module(x).squeeze(-1).masked_fill(~mask, -math.inf)
    return float((s[:, 0] > s[:, 1:].max(dim=1).values).float().mean())


def pair_accuracy(module, decisions: Sequence[Decision]) -> float | None:
    """Share of (positive, negative) pairs the scorer orders correctly (strictly)."""
    import torch

    good = total = 0
    with torch.no_grad():
        for d in decisions:
            p = float(module(torch.from_numpy(d.positive[None])).reshape(-1)[0])
            n = module(torch.from_numpy(d.negatives)).reshape(-1)
            good += int((n < p).sum())
            total += len(n)
    return good / total if total else None


def judge_accuracy(module, samples: Sequence[JudgeSample]) -> dict[str, float | None]:
    """Accuracy on valid (positive) and invalid (negative) samples: logit >= 0 means valid."""
    import torch

    def acc(ss):
        if not ss:
            return None
        x = torch.from_numpy(np.stack([s.features for s in ss]))
        with torch.no_grad():
            pred = module(x).reshape(-1) >= 0
        y = torch.tensor([s.label == 1 for s in ss])
        return float((pred == y).float().mean())

    pos = [s for s in samples if s.label == 1]
    neg = [s for s in samples if s.label == 0]
    return {"positive": acc(pos), "negative": acc(neg), "all": acc(list(samples)), "n_positive": len(pos),
            "n_negative": len(neg)}


@dataclass
class ScorerHyper:
    epochs: int = 300
    lr: float = 0.05
    l2_to_init: float = 0.01
    seed: int = 0
    test_fraction: float = 0.2
    hidden: int = 0  # the hidden layer (0: linear; the warm start gives the action scorer 64 units)
    hidden_lr: float = 0.01
    hidden_decay: float = 1e-4
    residual_penalty: float = 0.05  # L2 on the hidden layer's output (it stays a correction)

    def to_dict(self) -> dict[str, Any]:
        """The hyperparameters as a dict."""
        return dict(self.__dict__)


def _linear(weights: dict[str, float], names: Sequence[str]):
    import torch

    layer = torch.nn.Linear(len(names), 1, bias=False)
    with torch.no_grad():
        layer.weight.copy_(torch.tensor([[float(weights.get(n, 0.0)) for n in names]]))
    return layer


def _model(linear, n_features: int, hyper: ScorerHyper, unseen: np.ndarray | None = None):
    """The module to train from ``linear`` (the residual one when ``hyper.hidden``: the linear
    scorer plus a hidden layer starting at zero), its linear weight and Adam's parameter groups.
    The hidden layer never reads the ``unseen`` features (no positive example shows them: there
    is nothing to learn of them but their hand-set weight)."""
    import torch

    if hyper.hidden <= 0:
        return linear, linear.weight, [{"params": [linear.weight], "lr": hyper.lr}]
    model = residual_module(n_features, hyper.hidden)
    with torch.no_grad():
        model.linear.weight.copy_(linear.weight)
        if unseen is not None and unseen.any():
            keep = torch.from_numpy(~unseen).float()[None, :]
            model.hidden.weight.mul_(keep)
            model.hidden.weight.register_hook(lambda g: g * keep)
    groups = [{"params": [model.linear.weight], "lr": hyper.lr},
              {"params": [p for n, p in model.named_parameters() if not n.startswith("linear.")],
               "lr": hyper.hidden_lr, "weight_decay": hyper.hidden_decay}]
    return model, model.linear.weight, groups


def train_infer(decisions: Sequence[Decision], init: dict[str, float] | None = None,
                hyper: ScorerHyper = ScorerHyper()) -> tuple[Any, dict[str, Any]]:
    """Train the action scorer; returns the module (``nn.Linear``, or the residual module when
    ``hyper.hidden``) and its metrics (held-out accuracy before/after)."""
    import torch


    if not decisions:
        raise ScorerError("no training decisions: the data has no success path with a failed sibling")
    train = [d for d in decisions if split_of(d.group, hyper.seed, hyper.test_fraction) == "train"] or list(decisions)
    test = [d for d in decisions if split_of(d.group, hyper.seed, hyper.test_fraction) == "test"]
    torch.manual_seed(hyper.seed)
    seen = np.zeros(len(FEATURES), dtype=bool)
    for d in train:
        seen |= d.positive != 0
    model, lin_w, groups = _model(_linear(WEIGHTS if init is None else init, FEATURES), len(FEATURES), hyper,
                                  unseen=~seen)
    w0 = lin_w.detach().clone()
    before = {"train": decision_accuracy(model, train), "test": decision_accuracy(model, test)}
    x, mask = _pad(train, len(FEATURES))
    opt = torch.optim.Adam(groups)
    loss = torch.tensor(0.0)
    for _ in range(hyper.epochs):
        opt.zero_grad()
        s = model(x).squeeze(-1).masked_fill(~mask, -1e9)
        loss = torch.nn.functional.cross_entropy(s, torch.zeros(len(train), dtype=torch.long))
        loss = loss + hyper.l2_to_init * ((lin_w - w0) ** 2).sum()
        if hyper.hidden > 0 and hyper.residual_penalty > 0:
            # the hidden layer corrects the linear scorer; it does not replace it: its output stays
            # small, so an option it cannot read (an app to open that no reference step opened)
            # still competes on its linear score
            h = model.residual(x).squeeze(-1)[mask]
            loss = loss + hyper.residual_penalty * (h ** 2).mean()
        loss.backward()
        opt.step()
    after = {"train": decision_accuracy(model, train), "test": decision_accuracy(model, test)}
    return model, {"accuracy_before": before, "accuracy_after": after, "final_loss": round(float(loss.detach()), 5),
                   "n_train": len(train), "n_test": len(test)}


def train_judge(samples: Sequence[JudgeSample], init: dict[str, float] | None = None,
                hyper: ScorerHyper = ScorerHyper()) -> tuple[Any, dict[str, Any]]:
    """Train the process scorer (logistic regression, classes re-weighted to balance)."""
    import torch


    labels = {s.label for s in samples}
    if labels != {0, 1}:
        raise ScorerError("the judge needs both valid and invalid samples; "
                          "mine with stop_on_success off or more iterations")
    train = [s for s in samples if split_of(s.group, hyper.seed, hyper.test_fraction) == "train"] or list(samples)
    test = [s for s in samples if split_of(s.group, hyper.seed, hyper.test_fraction) == "test"]
    torch.manual_seed(hyper.seed)
    model, lin_w, groups = _model(_linear(JUDGE_WEIGHTS if init is None else init, JUDGE_FEATURES),
                                  len(JUDGE_FEATURES), hyper)
    w0 = lin_w.detach().clone()
    before = {"train": judge_accuracy(model, train), "test": judge_accuracy(model, test)}
    x = torch.from_numpy(np.stack([s.features for s in train]))
    y = torch.tensor([float(s.label) for s in train])
    npos = float(y.sum())
    pos_weight = torch.tensor((len(y) - npos) / max(npos, 1.0))
    opt = torch.optim.Adam(groups)
    loss = torch.tensor(0.0)
    for _ in range(hyper.epochs):
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(model(x).reshape(-1), y, pos_weight=pos_weight)
        loss = loss + hyper.l2_to_init * ((lin_w - w0) ** 2).sum()
        loss.backward()
        opt.step()
    after = {"train": judge_accuracy(model, train), "test": judge_accuracy(model, test)}
    return model, {"accuracy_before": before, "accuracy_after": after, "final_loss": round(float(loss.detach()), 5),
                   "n_train": len(train), "n_test": len(test)}


# -- warm start on the reference solutions ------------------------------------------------
def reference_tasks(seeds: Sequence[int], *, apps: Sequence[str] | None = None,
                    exclude_apps: Sequence[str] = ()) -> list[Any]:
    """Virtual-phone template tasks for ``seeds``: every template, or those touching ``apps``,
    minus those touching ``exclude_apps`` (a leave-apps-out split)."""
    out = []
    for tid, t in TASKS.items():
        if apps is not None and not t.touched & set(apps):
            continue
        if t.touched & set(exclude_apps):
            continue
        out += [instantiate(tid, s) for s in seeds]
    return out


def warm_start(tasks: Sequence[Any], *, hyper: ScorerHyper | None = None,
               reader: FeatureReader | None = None, judge: bool = True) -> dict[str, Any]:
    """Learn both scorers from the reference solutions of ``tasks`` (the paper warm-starts its
    agents on open data; the offline agents warm-start on the virtual phone's templates), from
    the hand-set weights.  Returns ``{"infer": ..., "judge": ...}`` as :func:`save_weights` writes it."""
    hyper = hyper or ScorerHyper(epochs=400, lr=0.05, l2_to_init=0.001, test_fraction=0.2, hidden=64)
    reader = reader or FeatureReader()
    data = from_reference(tasks, reader=reader, judge=judge, max_negatives=40, judge_negatives=3)
    infer, im = train_infer(data.decisions, init=HAND_WEIGHTS, hyper=hyper)
    # a feature that no reference step shows (e.g. "open" an app missing from the home screen:
    # every template's app has an icon) has only negatives to learn from; it keeps its hand weight
    seen = np.zeros(len(FEATURES), dtype=bool)
    for d in data.decisions:
        seen |= d.positive != 0
    learned_w = weights_of(infer, "infer")
    kept = [n for n, s in zip(FEATURES, seen) if not s]
    weights = [round(HAND_WEIGHTS.get(n, 0.0) if n in kept else w, 5) for n, w in learned_w.items()]
    im["kept_hand_weights"] = kept
    hidden = hidden_of(infer)
    learned = {"infer": {"features": list(FEATURES), "weights": weights, "hidden": hidden, "metrics": im},
               "trained_on": {"tasks": len(tasks), "templates": len({t.template for t in tasks}), **data.sizes()}}
    if not judge:
        return learned
    # the process model learns from the branches a search with the learned action scorer explores
    reader.infer.scorer = ResidualScorer(dict(zip(FEATURES, weights)), hidden)
    reader.judge.scorer = reader.infer.scorer
    # (the trees of the first seed's tasks only: a search per task is the costly part)
    first = min(t.seed for t in tasks)
    data.judge += from_search([t for t in tasks if t.seed == first], reader=reader).judge
    # the process model stays linear: a hidden layer classifies the samples better (88% against
    # 79% held out) but its overconfident rewards send the search down wrong paths on long tasks
    # (bench_mining: 4/37 mined at >= 10 steps against 14/37)
    model, jm = train_judge(data.judge, init=HAND_JUDGE_WEIGHTS, hyper=dataclasses.replace(hyper, hidden=0))
    learned["judge"] = {"features": list(JUDGE_FEATURES),
                        "weights": [round(w, 5) for w in weights_of(model, "judge").values()],
                        "hidden": hidden_of(model), "metrics": jm}
    learned["trained_on"].update(data.sizes())
    return learned


def save_weights(learned: dict[str, Any], path: str | Path) -> Path:
    """Write learned weights as JSON (atomically): the offline agents' defaults when it is
    ``m2agents/offline/weights.json``."""
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(learned, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    tmp.replace(p)
    return p


# -- files ---------------------------------------------------------------------------------
def weights_of(module, kind: str) -> dict[str, float]:
    """The linear weights of a trained scorer (of a residual one: its linear part)."""
    names = FEATURES if kind == "infer" else JUDGE_FEATURES
    w = getattr(module, "linear", module).weight.detach().reshape(-1).tolist()
    return {n: float(v) for n, v in zip(names, w)}


def load_weights(path: str | Path | None, kind: str) -> dict[str, float] | None:
    """The weights of a saved scorer (None: the hand-tuned ones)."""
    if path is None:
        return None

    return load_scorer_file(path, kind)["weights"]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m trainer.scorers warm-start``: learn the offline agents' default weights."""
    ap = argparse.ArgumentParser(prog="python -m trainer.scorers", description=main.__doc__)
    ap.add_argument("command", choices=["warm-start"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 4, 5],
                    help="template seeds to learn from (the benchmarks measure seeds 0 1 2)")
    ap.add_argument("--exclude-apps", nargs="*", default=[], help="leave these apps out")
    ap.add_argument("--out", default=str(LEARNED))
    ap.add_argument("--no-judge", dest="judge", action="store_false",
                    help="learn the action scorer only (the process model keeps the hand-set weights)")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    learned = warm_start(reference_tasks(args.seeds, exclude_apps=args.exclude_apps), judge=args.judge)
    learned["trained_on"].update(seeds=list(args.seeds), exclude_apps=list(args.exclude_apps))
    print(f"wrote {save_weights(learned, args.out)}: infer decision accuracy "
          f"{learned['infer']['metrics']['accuracy_before']} -> {learned['infer']['metrics']['accuracy_after']}")
    return 0


__all__ = ["Dataset", "Decision", "FeatureReader", "JudgeSample", "ScorerError", "ScorerHyper", "decision_accuracy",
           "pair_accuracy",
           "from_reference", "from_store", "judge_accuracy", "load_weights", "save", "split_of", "train_infer",
           "train_judge", "weights_of", "warm_start", "save_weights", "reference_tasks"]


if __name__ == "__main__":
    raise SystemExit(main())
