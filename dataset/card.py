"""The dataset card: ``README.md`` beside every export, saying what it holds and how it came to be.

* **What it holds** — the paper's table 1 for this export: trajectories, steps, apps, task
  lengths, images, what the mining spent per image (model calls and tokens; dollars where a
  price table was given), data quality;
* **how it was mined** — the trees it draws from: variants, search budgets, agents (backend
  and model per role), environments, runs;
* **data quality** — what ``m2 eval quality`` measures against ground truth, when the caller
  measured it (``dataset`` sits below ``evaluation``: the command passes the figures in);
* **how to rebuild it** — the ``m2 export`` command and the store's last seq it read up to.

Nothing time-dependent is written (two exports of the same store stay byte-identical).
"""

from __future__ import annotations

import json
import shlex
from collections import Counter
from dataclasses import dataclass
from typing import Any, Sequence

from dataset.model import Trajectory
from dataset.options import ExportOptions
from m2store import Store

BANDS = ((1, 3), (4, 6), (7, 9), (10, 12), (13, 15), (16, 10**6))


@dataclass(frozen=True)
class Quality:
    """Ground-truth figures of the exported trees (``evaluation.mining.measure`` and the recycler's check)."""

    trees: int
    success_trees: int
    checked: int  # success trajectories with a ground truth
    confirmed: int  # ... whose replay passes the task's check
    reproduced: int  # ... whose replay reaches the recorded final screen
    recycled_checked: int = 0
    recycled_correct: int = 0


def _pct(a: int, b: int) -> str:
    return f"{a}/{b} ({a / b:.1%})" if b else "—"


def _band(n: int) -> str:
    lo, hi = next((lo, hi) for lo, hi in BANDS if lo <= n <= hi)
    return f"{lo}-{hi}" if hi < 10**6 else f">= {lo}"


def _mining_facts(store: Store, tree_ids: list[str]) -> dict[str, Any]:
    """What the trees the export draws from were mined with: variants, budgets, agents, environments."""
    if not tree_ids:
        return {"trees": 0}
    rows = store.con.execute(
        "SELECT config, agents, environment, run_id, model_calls, tokens FROM proj_trees "
        "WHERE tree_id IN (SELECT unnest(?)) ORDER BY tree_id", [tree_ids]).fetchall()
    variants, budgets, agents, envs, runs = Counter(), Counter(), Counter(), Counter(), set()
    calls = tokens = 0
    for config, agent_spec, env, run_id, n_calls, n_tokens in rows:
        cfg = json.loads(config) if isinstance(config, str) else (config or {})
        variants[cfg.get("variant", "?")] += 1
        budgets[", ".join(f"{k} = {cfg[k]}" for k in ("k", "iterations", "max_calls", "max_depth", "c")
                          if cfg.get(k) is not None)] += 1
        spec = json.loads(agent_spec) if isinstance(agent_spec, str) else (agent_spec or {})
        agents[_agents_line(spec)] += 1
        e = json.loads(env) if isinstance(env, str) else (env or {})
        envs[(e or {}).get("kind", "?")] += 1
        if run_id:
            runs.add(run_id)
        calls += int(n_calls or 0)
        tokens += int(n_tokens or 0)
    return {"trees": len(rows), "variants": variants, "budgets": budgets, "agents": agents, "environments": envs,
            "runs": len(runs), "model_calls": calls, "tokens": tokens}


def _agents_line(spec: dict[str, Any]) -> str:
    """The agents of a tree in one line: each role's backend (and model, where it names one)."""
    parts = []
    for role in ("infer", "orchestra", "judge"):
        got = spec.get(role)
        if got is None:
            continue
        items = got if isinstance(got, list) else [got]
        names = []
        for item in items:
            if isinstance(item, dict):
                name = item.get("backend") or item.get("name") or "?"
                model = item.get("model")
                names.append(f"{name} ({model})" if model else str(name))
            else:
                names.append(str(item))
        parts.append(f"{role}: {' + '.join(names)}")
    return "; ".join(parts) or "unknown"


def rebuild_command(fmt: str, store: Store, opts: ExportOptions) -> str:
    """The ``m2 export`` command line that writes this export again from the log (into ``OUT``)."""
    args = ["m2", "export", fmt, "OUT", "--store", str(store.root)]
    for t in opts.trees:
        args += ["--trees", t]
    for a in opts.apps:
        args += ["--apps", a]
    if opts.since:
        args += ["--since", str(opts.since)]
    if opts.include_recycled:
        args.append("--include-recycled")
    if opts.include_simulated:
        args.append("--include-simulated")
    if opts.split is not None:
        args += ["--split", opts.split.spec()]
    if opts.split_by != "tree":
        args += ["--split-by", opts.split_by]
    if opts.seed:
        args += ["--seed", str(opts.seed)]
    if not opts.terminate:
        args.append("--no-terminate")
    if opts.min_pixels:
        args += ["--min-pixels", str(opts.min_pixels)]
    if opts.max_pixels:
        args += ["--max-pixels", str(opts.max_pixels)]
    return shlex.join(args)


def render(fmt: str, trajs: Sequence[Trajectory], records: dict[str, int], images: int, store: Store,
           opts: ExportOptions, quality: Quality | None = None, cost: tuple[float, str] | None = None,
           notes: dict[str, Any] | None = None) -> str:
    """The card's markdown."""
    lengths = [len(t.actions) for t in trajs]
    steps = sum(lengths)
    apps = Counter(t.app or "?" for t in trajs)
    sources = Counter(t.source for t in trajs)
    tree_ids = sorted({t.tree_id for t in trajs})
    mined = _mining_facts(store, tree_ids)
    calls, tokens = mined.get("model_calls", 0), mined.get("tokens", 0)
    mean = f"{steps / len(trajs):.1f}" if trajs else "—"
    span = f"{min(lengths)}–{max(lengths)}" if lengths else "—"
    per_image = (f"{calls / images:.1f} model calls, {tokens / images:,.0f} tokens" if images else "—")
    dollars = (f"{cost[0] / images:.4f} {cost[1]} ({cost[0]:.2f} {cost[1]} in all)" if cost is not None and images
               else "no price table given (m2 export --config FILE with a [prices] table)")
    dq = _pct(quality.confirmed, quality.checked) if quality is not None else "not measured"
    lines = [
        f"# m2 dataset ({fmt})", "",
        f"Success trajectories mined with m2 (M²-Miner: MCTS guided by an InferAgent, an OrchestraAgent and a "
        f"JudgeAgent) from the event log at `{store.root}`, up to seq {store.last_seq}. Formats and how to train on "
        "them: docs/DATASETS.md of m2.", "",
        "## What it holds", "",
        "| trajectories | steps | apps | task length (mean, range) | images | spent per image | cost per image "
        "| data quality |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
        f"| {len(trajs)} | {steps} | {len(apps)} | {mean} ({span}) | {images} | {per_image} | {dollars} | {dq} |", "",
        "- by source: " + (", ".join(f"{k} {v}" for k, v in sorted(sources.items())) or "none")
        + " (`mined`: a path the JudgeAgent judged success; `recycled`: another intent for a path of a finished "
          "tree, verified by the recycler)",
        "- by app: " + (", ".join(f"{a} {n}" for a, n in sorted(apps.items())) or "none"),
        "- by length (executed steps): " + (", ".join(f"{b}: {n}" for b, n in sorted(
            Counter(_band(n) for n in lengths).items(), key=lambda kv: int(kv[0].split("-")[0].lstrip(">= "))))
            or "none"),
        "- files: " + (", ".join(f"`{f}` {n} records" for f, n in records.items()) or "none"),
        *([f"- left out of this format: {notes['left_out']['trajectories']} trajectories with "
           f"{notes['left_out']['why']} ({', '.join(f'{k} {v}' for k, v in notes['left_out']['by_action'].items())})"]
          if notes and "left_out" in notes else []),
        f"- what the mining spent, over every tree these trajectories come from (failed branches included): "
        f"{calls:,} model calls, {tokens:,} tokens for {images} images", "",
        "## How it was mined", "",
        f"- {mined.get('trees', 0)} trees in {mined.get('runs', 0)} run{'' if mined.get('runs') == 1 else 's'}",
    ]
    for key, title in (("variants", "variant"), ("budgets", "search budget"), ("agents", "agents"),
                       ("environments", "environment")):
        counts = mined.get(key) or {}
        lines.append(f"- {title}: " + ("; ".join(f"{k or '—'} ({n} trees)" for k, n in counts.most_common())
                                       if counts else "—"))
    lines += ["", "## Data quality", ""]
    if quality is None:
        lines.append("Not measured for this export (`m2 eval quality --store STORE` measures it where the tasks "
                     "have a ground truth, as on the virtual phone).")
    else:
        lines += [
            f"Measured by `m2 eval quality` against the tasks' ground truth, over the {quality.trees} trees "
            "these trajectories come from:", "",
            f"- mining success ratio: {_pct(quality.success_trees, quality.trees)}",
            f"- data quality (a success trajectory replayed on a fresh phone passes the task's check): "
            f"{_pct(quality.confirmed, quality.checked)}",
            f"- reproducibility (the replay reaches the recorded final screen): "
            f"{_pct(quality.reproduced, quality.checked)}",
        ]
        if quality.recycled_checked:
            lines.append(f"- recycled trajectories whose intent the replayed path fulfils: "
                         f"{_pct(quality.recycled_correct, quality.recycled_checked)}")
    lines += ["", "## Rebuild it", "", "Into a new directory OUT, from the same store:", "",
              "```sh", rebuild_command(fmt, store, opts), "```", "",
              f"The log only grows: the same command on a newer store writes more; `--since {store.last_seq}` "
              "writes only what was mined after this export.", ""]
    return "\n".join(lines)


__all__ = ["Quality", "rebuild_command", "render"]
