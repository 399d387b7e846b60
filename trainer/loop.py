"""The progressive model-in-the-loop (paper, section 3.4; appendix A.6 / B.1).

Stages, in order (any prefix or subset of them):

``warmup``
    The paper fine-tunes on public datasets.  Here the warm-up model is the offline agents'
    hand-set weights (not the shipped ones, which saw every template) **trained on the
    reference solutions of a disjoint set of virtual-phone templates** (none of the held-out
    templates, none touching a held-out app): positives are the reference
    actions, negatives the other options the agent scores on the same screens; the judge's
    valid samples are the screens after reference steps, its invalid ones the screens after
    the agent's best wrong option.  No mining happens in this stage.
``basic``
    Basic intents per app (:mod:`trainer.intents`), mined.
``complex``
    Complex intents (conditions and combinations) plus the failed intents of earlier stages.
``recycled``
    Intents the recycler verified on the trees mined so far
    (:func:`recycler.recycle.recycled_intents`; it recycles them first), longest paths first,
    plus the failed intents of earlier stages when there are too few.

Each mining stage generates intents (on every app, the held-out ones included: mining an
app it has never seen is what the loop is for), mines them (a mining run ``<loop>-<stage>``),
then **retrains on all data so far** (warm-up data + every tree the loop mined: its success
paths, and the trajectories the recycler verified in it, each a demonstration of its
recycled intent) — the CPU scorers
of :mod:`trainer.scorers` by default, LoRA adapters (:mod:`trainer.train`) with
``train_models`` — and evaluates on a held-out set of template tasks (mining run
``<loop>-<stage>-eval``): mining success ratio (the judge's verdict), the share the phone's
ground truth confirms, data quality (confirmed / mined successes), the judge's accuracy on
valid and invalid held-out samples (paper figure 6) and the scorer's step accuracy on the
held-out reference steps.  The held-out tasks are two groups, reported apart: held-out
*templates* (on apps the warm-up saw) and the templates of the held-out *apps*.

Everything is an event in ``loop:<id>`` (:mod:`trainer.events`).  A rerun of the same loop
skips finished stages and continues an unfinished one: its mining runs resume from the log
and its training runs, deterministic functions of the data, are reused when recorded.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from environments.phone import TASKS, instantiate, list_apps, list_templates
from environments.phone.apps import APPS
from evaluation.ground_truth import confirmed
from m2agents.offline.features import HAND_JUDGE_WEIGHTS, HAND_WEIGHTS
from m2agents.scorer_file import load as load_scorer_file
from m2core.environment import Task
from m2core.errors import UsageError
from m2store import Store
from miner import config as mconfig
from miner.search import SearchConfig
from miner.session import MiningSession, trees_of_run
from recycler.recycle import recycled_intents
from trainer import events as loop_events
from trainer import intents as gen
from trainer import scorers as S
from trainer import train as T
from trainer.scorers import FeatureReader, from_reference, from_store

STAGES = ("warmup", "basic", "complex", "recycled")


class LoopError(UsageError):
    """A loop request the user must change; one line."""


@dataclass
class LoopConfig:
    stages: tuple[str, ...] = STAGES
    tasks_per_stage: int = 8
    iterations: int = 20
    k: int = 4
    max_depth: int = 15
    heldout: int = 6
    heldout_min_length: int = 9
    heldout_seeds: int = 1  # instances of each held-out template (seeds 1000 + seed, +1, ...)
    warmup_templates: int = 16
    heldout_apps: tuple[str, ...] = ("maps",)  # their templates are held out of the warm-up and evaluated apart
    seed: int = 0
    train_models: str | None = None  # a base model directory: train LoRA adapters too
    lora_max_steps: int | None = None

    def __post_init__(self) -> None:
        self.stages = tuple(self.stages)
        ids = {k.casefold(): v for k, v in _app_ids().items()}
        unknown = [a for a in self.heldout_apps if a.casefold() not in ids]
        if unknown:
            raise LoopError(f"unknown held-out app {unknown[0]!r}; apps are {', '.join(list_apps())}")
        self.heldout_apps = tuple(ids[a.casefold()] for a in self.heldout_apps)
        bad = [s for s in self.stages if s not in STAGES]
        if bad:
            raise LoopError(f"unknown stage {bad[0]!r}; stages are {', '.join(STAGES)}")
        if len(set(self.stages)) != len(self.stages):
            raise LoopError("a stage is named twice")
        if [s for s in STAGES if s in self.stages] != list(self.stages):
            raise LoopError(f"stages must keep the order {', '.join(STAGES)}")
        for name in ("tasks_per_stage", "iterations", "k", "max_depth", "heldout", "heldout_seeds"):
            if getattr(self, name) < 1:
                raise LoopError(f"{name.replace('_', '-')} must be at least 1")

    def to_dict(self) -> dict[str, Any]:
        """The configuration as a JSON-ready dict (stages and held-out apps as lists)."""
        d = dataclasses.asdict(self)
        d["stages"] = list(self.stages)
        d["heldout_apps"] = list(self.heldout_apps)
        return d


def _app_ids() -> dict[str, str]:
    """The virtual phone's apps by id and by name, both to its id (the templates name ids)."""
    out = {}
    for a in APPS.values():
        if a.id != "launcher":
            out[a.id], out[a.name] = a.id, a.id
    return out


# -- tasks ---------------------------------------------------------------------------------
def group_of(task: Task, cfg: LoopConfig) -> str:
    """``"app"`` for a task of a held-out app's template, else ``"templates"``."""
    return "app" if task.template and TASKS[task.template].touched & set(cfg.heldout_apps) else "templates"


def heldout_tasks(cfg: LoopConfig) -> list[Task]:
    """Held-out template tasks with >= heldout_min_length steps: ``heldout`` of the templates on
    the warm-up's apps (chosen by hash, so that no app is favoured), then up to ``heldout`` of
    the held-out apps' templates; each at ``heldout_seeds`` seeds."""
    found = []
    for t in sorted(list_templates(), key=lambda t: t.id):
        task = instantiate(t.id, seed=1000 + cfg.seed)
        if (task.length or 0) >= cfg.heldout_min_length:
            found.append(task)
    found.sort(key=lambda t: hashlib.sha256(f"{cfg.seed}:{t.template}".encode()).hexdigest())
    if not found:
        raise LoopError(f"no template has a reference solution of >= {cfg.heldout_min_length} steps")
    chosen = ([t for t in found if group_of(t, cfg) == "templates"][:cfg.heldout]
              + [t for t in found if group_of(t, cfg) == "app"][:cfg.heldout])
    return [t if j == 0 else instantiate(t.template, seed=1000 + cfg.seed + j)
            for t in chosen for j in range(cfg.heldout_seeds)]


def warmup_tasks(cfg: LoopConfig, heldout: Sequence[Task]) -> list[Task]:
    """Template tasks for warm-up training: none of the held-out templates, none touching a held-out app."""
    held = {t.template for t in heldout}
    pool = [instantiate(t.id, seed=cfg.seed) for t in sorted(list_templates(), key=lambda t: t.id)
            if t.id not in held and not t.touched & set(cfg.heldout_apps)]
    pool.sort(key=lambda t: (hashlib.sha256(f"w{cfg.seed}:{t.template}".encode()).hexdigest()))
    if not pool:
        raise LoopError("no template is left for the warm-up once the held-out templates and apps are taken out; "
                        "hold out fewer (--heldout, --heldout-apps)")
    return pool[:cfg.warmup_templates]


# -- the loop --------------------------------------------------------------------------------
@dataclass
class StageResult:
    stage: str
    index: int
    mined: dict[str, Any]
    evaluation: dict[str, Any]
    models: dict[str, str]
    skipped: bool = False
    notes: list[str] = field(default_factory=list)


class Loop:
    def __init__(self, store: Store, out: str | Path, cfg: LoopConfig, *, loop_id: str = "default",
                 log: Callable[[str], None] = print) -> None:
        self.store = store
        self.out = Path(out)
        self.cfg = cfg
        self.loop_id = loop_id
        self.stream = loop_events.stream_of(loop_id)
        self.log = log
        self._reader = None
        self._judge_test = None
        self._ref_test = None

    # -- log helpers ------------------------------------------------------------------------
    def _state(self) -> loop_events.LoopState:
        return loop_events.fold(self.store.events(self.stream))

    def _append(self, event) -> None:
        self.store.append(self.stream, self.store.stream_version(self.stream), [event])

    @property
    def reader(self):
        """The FeatureReader the scorers' data is read with, made on first use."""
        if self._reader is None:
            self._reader = FeatureReader()
        return self._reader

    # -- datasets (cached on disk by key: finished trees never change) -------------------------
    def _cached(self, key: str, build: Callable[[], Any]):
        p = self.out / "features" / (hashlib.sha256(key.encode()).hexdigest()[:20] + ".pkl")
        if p.exists():
            return pickle.loads(p.read_bytes())
        value = build()
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_suffix(".tmp")
        tmp.write_bytes(pickle.dumps(value))
        tmp.replace(p)
        return value

    def _warmup_data(self, heldout):
        tasks = warmup_tasks(self.cfg, heldout)
        return self._cached("warmup:" + ",".join(t.task_id for t in tasks),
                            lambda: from_reference(tasks, reader=self.reader))

    def _tree_data(self, tree_id: str):
        """A finished tree's success paths and the trajectories the recycler verified in it
        (recycled first, idempotently: the recycled stage recycles the same trees)."""
        def build():
            data = from_store(self.store, [tree_id], reader=self.reader)
            return data.extend(S.from_recycled(self.store, recycled_intents(self.store, [tree_id]), reader=self.reader,
                                               max_negatives=8))
        return self._cached("tree+recycled:" + tree_id, build)

    def _mined_trees(self) -> list[str]:
        trees: list[str] = []
        for stage in self.cfg.stages:
            if stage == "warmup":
                continue
            run = f"{self.loop_id}-{stage}"
            trees += [tid for _, tid in sorted(trees_of_run(self.store, run).items())]
        return trees

    # -- agents ------------------------------------------------------------------------------
    def mining_config(self, models: dict[str, str]):
        """The mining configuration of one round: offline agents with the ``models``' scorer files."""
        infer = {"backend": "offline"}
        judge = {"backend": "offline"}
        if models.get("infer"):
            infer["scorer"] = models["infer"]
        if models.get("judge"):
            judge["scorer"] = models["judge"]
        return mconfig.MiningConfig(
            search=SearchConfig(k=self.cfg.k, iterations=self.cfg.iterations, max_depth=self.cfg.max_depth),
            agents={"infer": [dict(infer)], "orchestra": dict(infer), "judge": judge}, seed=self.cfg.seed)

    def _mine(self, run_id: str, tasks: Sequence[Task], models: dict[str, str]):
        cfg = self.mining_config(models)
        env = mconfig.build_environment(cfg)
        agents = mconfig.build_agents(cfg)
        session = MiningSession(self.store, env, agents, cfg.search, seed=cfg.seed,
                                environment_info=mconfig.describe_environment(cfg))
        try:
            return session.run(list(tasks), config_record=cfg.to_dict(), run_id=run_id,
                               progress=lambda i, r: self.log(f"  {run_id} [{i + 1}/{len(tasks)}] "
                                                              f"{'success' if r.success else r.outcome:<9} "
                                                              f"{r.task.intent[:60]}"))
        finally:
            env.close()

    # -- stages ------------------------------------------------------------------------------
    def run(self) -> list[StageResult]:
        """Run the stages not finished yet (resuming a recorded loop) and return every stage's result."""
        heldout = heldout_tasks(self.cfg)
        start = self._state().start
        if start is None:
            self._append(loop_events.LoopStarted(loop_id=self.loop_id, stages=list(self.cfg.stages),
                                                 config=self.cfg.to_dict(),
                                     heldout=[t.to_dict() for t in heldout]))
        else:
            recorded = start.config
            if recorded != self.cfg.to_dict():
                diff = sorted(k for k in recorded if recorded.get(k) != self.cfg.to_dict().get(k))
                raise LoopError(f"loop {self.loop_id!r} was started with other settings ({', '.join(diff)}); "
                                f"rerun it with the same ones or pass another --loop-id")
            heldout = [Task.from_dict(t) for t in start.heldout]
        results: list[StageResult] = []
        models: dict[str, str] = {}
        failed: list[dict[str, Any]] = []
        for index, stage in enumerate(self.cfg.stages):
            state = self._state()
            done = state.finished.get(stage)
            if done is not None:
                self.log(f"stage {stage}: finished earlier, skipped")
                models = dict(done.models)
                failed += done.failed_intents
                results.append(StageResult(stage, index, done.mined, done.evaluation, models, skipped=True,
                                           notes=list(done.notes)))
                continue
            res = self._stage(index, stage, heldout, models, failed, state)
            models = res.models
            results.append(res)
        return results

    def _stage(self, index: int, stage: str, heldout, models, failed, state: loop_events.LoopState) -> StageResult:
        started = state.started.get(stage)
        notes: list[str] = []
        if started is None:
            tasks, notes = self._generate(stage, index, failed)
            run_id = f"{self.loop_id}-{stage}" if tasks else None
            self._append(loop_events.StageStarted(loop_id=self.loop_id, stage=stage, index=index,
                                      intents=[t.to_dict() for t in tasks], run_id=run_id, notes=notes))
            self.log(f"stage {stage} started: {len(tasks)} intents")
        else:
            tasks = [Task.from_dict(t) for t in started.intents]
            run_id, notes = started.run_id, list(started.notes)
            self.log(f"stage {stage}: continuing ({len(tasks)} intents)")
        mined: dict[str, Any] = {"intents": len(tasks)}
        stage_failed: list[dict[str, Any]] = []
        if tasks:
            summary = self._mine(run_id, tasks, models)
            mined.update(summary.totals())
            stage_failed = [t.task.to_dict() for t in summary.trees if not t.success]
        new_models = self._train(stage, index, models)
        evaluation = self.evaluate(stage, new_models, heldout)
        self._append(loop_events.StageFinished(loop_id=self.loop_id, stage=stage, index=index, mined=mined,
                                               models=new_models,
                                   evaluation=evaluation, failed_intents=stage_failed, notes=notes))
        failed += stage_failed
        self.log(f"stage {stage} finished: held-out MSR {evaluation['msr']:.2f}")
        return StageResult(stage, index, mined, evaluation, new_models, notes=notes)

    def _generate(self, stage: str, index: int, failed: list[dict[str, Any]]) -> tuple[list[Task], list[str]]:
        n = self.cfg.tasks_per_stage
        seed = self.cfg.seed * 1000 + index
        notes: list[str] = []
        if stage == "warmup":
            return [], ["warm-up: scorers trained on the reference solutions of disjoint templates (no mining)"]
        views = gen.app_views(seed=self.cfg.seed)
        old = [Task(task_id=f["task_id"], intent=f["intent"], app=f.get("app")) for f in failed]
        if stage == "basic":
            return gen.basic_intents(views, n, seed=seed, stage=stage), notes
        if stage == "complex":
            basics = gen.basic_intents(views, max(2 * n, 8), seed=seed, stage="basic")
            fresh = gen.complex_intents(basics, max(1, n - len(old[: n // 2])), seed=seed, stage=stage, views=views)
            notes.append(f"{len(old[: n // 2])} failed intents of earlier stages added")
            return fresh + old[: n // 2], notes
        # recycled
        recycled = self._recycled(n)
        notes.append(f"{len(recycled)} verified recycled intents from {len(self._mined_trees())} mined trees")
        return recycled[:n] + old[: max(0, n - len(recycled))], notes

    def _recycled(self, n: int) -> list[Task]:
        """The recycler's verified intents on the trees mined so far (recycled now, idempotently);
        longer recycled paths first (a one-step app opening teaches least)."""
        trees = self._mined_trees()
        order = {tid: i for i, tid in enumerate(trees)}  # tree ids are random: the order they were mined in is not
        found = recycled_intents(self.store, trees)
        found.sort(key=lambda r: (-r["steps"], order[r["tree_id"]], r["node_id"]))
        seen: set[str] = set()
        out = []
        for r in found:
            key = " ".join(r["intent"].casefold().split())
            if key not in seen:
                seen.add(key)
                out.append(Task(task_id=f"gen-recycled-{len(out)}", intent=r["intent"], app=None))
        return out[:n]

    # -- training -------------------------------------------------------------------------------
    def _train(self, stage: str, index: int, models: dict[str, str]) -> dict[str, str]:
        state = self._state()
        heldout = [Task.from_dict(t) for t in state.start.heldout]
        data = S.Dataset().extend(self._warmup_data(heldout))
        trees = self._mined_trees()
        for tid in trees:
            data.extend(self._tree_data(tid))
        fp = data.fingerprint()
        out: dict[str, str] = {}
        # from the hand-set weights, as the warm start does: the action scorer with its hidden layer,
        # the process scorer linear (trainer.scorers.warm_start says why)
        for kind, samples, train, init, hyper in (
                ("infer", data.decisions, S.train_infer, HAND_WEIGHTS, self._hyper(64)),
                ("judge", data.judge, S.train_judge, HAND_JUDGE_WEIGHTS, self._hyper(0))):
            path = self.out / f"{index:02d}-{stage}" / f"{kind}.pt"
            prev = state.training.get((f"{kind}-scorer", stage))
            if prev and prev.data["sha256"] == fp and Path(prev.output).exists():
                out[kind] = prev.output
                continue
            module, metrics = train(samples, init, hyper)
            S.save(module, kind, path, metrics)
            out[kind] = str(path)
            if not prev:
                self._append(loop_events.TrainingRun(kind=f"{kind}-scorer", base="hand-set offline weights",
                                         data={"sha256": fp, "trees": len(trees), **data.sizes()},
                                         hyper=hyper.to_dict(), metrics=metrics, output=str(path),
                                         loop_id=self.loop_id, stage=stage))
        if self.cfg.train_models and stage != "warmup":
            out.update(self._train_lora(stage, index, trees))
        return out

    def _hyper(self, hidden: int) -> S.ScorerHyper:
        # all the data trains (test_fraction 0): the held-out tasks measure the models, and a split by
        # tree id (random) would make two runs of one loop train on different data
        return S.ScorerHyper(epochs=400, lr=0.05, l2_to_init=0.001, hidden=hidden, seed=self.cfg.seed,
                             test_fraction=0.0)

    def _train_lora(self, stage: str, index: int, trees: list[str]) -> dict[str, str]:
        out = {}
        for kind in ("sft", "judge"):
            dest = self.out / f"{index:02d}-{stage}" / f"lora-{kind}"
            if (dest / "adapter_config.json").exists():
                out[f"lora_{kind}"] = str(dest)
                continue
            hp = T.Hyper(max_steps=self.cfg.lora_max_steps)
            try:
                T.train(kind, self.cfg.train_models, dest, store=self.store, hyper=hp, trees=tuple(trees),
                        loop_id=self.loop_id, stage=stage)
            except T.TrainError as err:
                self.log(f"  LoRA {kind}: {err}")
                continue
            out[f"lora_{kind}"] = str(dest)
        return out

    # -- evaluation -----------------------------------------------------------------------------
    def evaluate(self, stage: str, models: dict[str, str], heldout: Sequence[Task]) -> dict[str, Any]:
        """Mine the held-out tasks with ``models`` and measure MSR, DQA and the scorers' accuracies."""
        summary = self._mine(f"{self.loop_id}-{stage}-eval", heldout, models)
        good = mined = confirmed_trees = 0
        per_task = []
        for tr in summary.trees:
            state = self.store.fold(tr.tree_id)
            conf = [bool(confirmed(state, nid, tr.task)) for nid in state.successes]
            good += sum(conf)
            mined += len(conf)
            confirmed_trees += any(conf)
            per_task.append({"task": tr.task.task_id, "length": tr.task.length, "success": tr.success,
                             "confirmed": any(conf), "group": group_of(tr.task, self.cfg)})
        n = max(1, len(summary.trees))
        if self._judge_test is None:
            ref = self._cached("heldout-ref:" + ",".join(t.task_id for t in heldout),
                               lambda: S.from_reference(heldout, reader=self.reader))
            self._ref_test, self._judge_test = ref.decisions, ref.judge
        inf = load_scorer_file(models["infer"], "infer")["module"]
        jud = load_scorer_file(models["judge"], "judge")["module"]
        groups = {}
        for g in ("templates", "app"):
            rows = [r for r in per_task if r["group"] == g]
            if rows:
                groups[g] = {"tasks": len(rows), "msr": sum(r["success"] for r in rows) / len(rows),
                             "confirmed_sr": sum(r["confirmed"] for r in rows) / len(rows)}
        return {"tasks": len(summary.trees), "msr": summary.success_ratio, "groups": groups,
                "confirmed_sr": confirmed_trees / n,
                "dqa": good / mined if mined else None,
                "judge_accuracy": S.judge_accuracy(jud, self._judge_test),
                "step_accuracy": S.decision_accuracy(inf, self._ref_test), "per_task": per_task}


# -- reporting ----------------------------------------------------------------------------------
def table(results: Sequence[StageResult]) -> str:
    """The stages' results as a Markdown table (MSR, DQA, judge and step accuracies per stage)."""
    def pct(v):
        return "-" if v is None else f"{100 * v:.1f}"

    head = ("| stage | intents mined | mined MSR % | held-out MSR % | templates MSR % | app MSR % | confirmed % "
            "| DQA % | judge acc + % | judge acc − % | step acc % |\n|---|---|---|---|---|---|---|---|---|---|---|")
    rows = [head]
    for r in results:
        e = r.evaluation
        ja = e.get("judge_accuracy", {})
        g = e.get("groups", {})
        rows.append(f"| {r.stage} | {r.mined.get('intents', 0)} | {pct(r.mined.get('mining_success_ratio'))} | "
                    f"{pct(e.get('msr'))} | {pct(g.get('templates', {}).get('msr'))} | "
                    f"{pct(g.get('app', {}).get('msr'))} | "
                    f"{pct(e.get('confirmed_sr'))} | {pct(e.get('dqa'))} | "
                    f"{pct(ja.get('positive'))} | {pct(ja.get('negative'))} | {pct(e.get('step_accuracy'))} |")
    return "\n".join(rows)


def plot(results: Sequence[StageResult], path: str | Path) -> Path:
    """Plot held-out MSR and DQA per stage to a PNG at ``path``; return the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stages = [r.stage for r in results]
    msr = [100 * r.evaluation.get("msr", 0) for r in results]
    dqa = [100 * (r.evaluation.get("dqa") or 0) for r in results]
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
    ax.plot(stages, msr, marker="o", label="held-out MSR")
    ax.plot(stages, dqa, marker="s", label="DQA")
    ax.set_ylabel("%")
    ax.set_ylim(0, 105)
    ax.set_title("Model-in-the-loop by stage")
    ax.legend()
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p)
    plt.close(fig)
    return p


def results_json(results: Sequence[StageResult]) -> str:
    """The stages' results as indented JSON."""
    return json.dumps([dataclasses.asdict(r) for r in results], indent=2, default=str)


__all__ = ["Loop", "LoopConfig", "LoopError", "STAGES", "StageResult", "group_of", "heldout_tasks", "plot", "table",
           "warmup_tasks"]
