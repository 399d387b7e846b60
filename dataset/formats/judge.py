"""JudgeAgent process-model data (paper, appendix A.4): is the trajectory so far on track?

* **positives** ("valid"): every executed step of a success trajectory — the screen after
  the step, the history up to and including it (each node once, however many success
  paths share it);
* **negatives** ("invalid"): the wrong branches beside those steps that were executed — a
  sibling judged ``failure`` or that the device could not carry out (the screen is then
  unchanged), or one whose process reward was below :data:`dataset.from_log.REJECT_BELOW`;
* the **action-type distribution of the negatives is matched to the positives'**: each
  action type keeps at most as many negatives as it has positives (a deterministic choice
  by a hash of the seed and the sample id), and negatives of a type no positive has are
  dropped, so a judge cannot learn "a swipe is invalid" from the mix;
* split 9:1 into ``train.jsonl`` / ``test.jsonl`` by tree unless ``--split`` says otherwise.

Record: ``id``, ``tree_id``, ``node_id``, ``source``, ``success`` (a positive), ``label``,
``action_type``, ``kind`` (``positive`` | ``failed`` | ``low_reward``), ``reward`` (the miner's), ``messages`` (system,
user with ``<image>`` + the process prompt of ``m2core/prompts/process.txt``, assistant =
the label) and ``images`` — ms-swift's layout, the same prompt the JudgeAgent is asked.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace
from typing import Any, Sequence

from dataset.formats import prompting
from dataset.formats.prompting import IMAGE_TAG
from dataset.model import Trajectory, TrajectoryStep
from dataset.options import ExportOptions
from dataset.writer import DatasetWriter, by_split

LABELS = ("valid", "invalid")


def _sample(t: Trajectory, sid: str, node_id: int | None, steps: Sequence[TrajectoryStep], screen: Any, label: str,
            kind: str, reward: float | None, writer: DatasetWriter, opts: ExportOptions) -> dict[str, Any]:
    system, user = prompting.process_prompt(t.intent, steps, opts)
    return {"id": sid, "tree_id": t.tree_id, "node_id": node_id, "source": t.source, "success": label == "valid",
            "label": label,
            "action_type": steps[-1].action.action, "kind": kind, "reward": reward,
            "messages": [{"role": "system", "content": system},
                         {"role": "user", "content": IMAGE_TAG + user},
                         {"role": "assistant", "content": label}],
            "images": [writer.screenshot(screen)], "_split": t.split}


def samples(trajs: Sequence[Trajectory], writer: DatasetWriter, opts: ExportOptions) -> tuple[list[dict], list[dict]]:
    """(positives, negatives before matching), each node once, in trajectory order."""
    pos: dict[tuple[str, int], dict] = {}
    neg: dict[tuple[str, int], dict] = {}
    for t in trajs:
        executed = t.actions
        for i, step in enumerate(executed):
            after = executed[i + 1].screen if i + 1 < len(executed) else t.final
            key = (t.tree_id, step.node_id)
            if step.node_id is not None and key not in pos:
                pos[key] = _sample(t, f"{t.tree_id}:{step.node_id}", step.node_id, executed[: i + 1], after,
                                   "valid", "positive", None, writer, opts)
            for b in step.wrong:
                if b.action is None or b.node_id is None or (t.tree_id, b.node_id) in neg:
                    continue
                as_step = replace(step, node_id=b.node_id, action=b.action, description=b.description,
                                  thought=b.thought, wrong=())
                neg[(t.tree_id, b.node_id)] = _sample(
                    t, f"{t.tree_id}:{b.node_id}", b.node_id, [*executed[:i], as_step], b.result or step.screen,
                    "invalid", b.kind, b.reward, writer, opts)
    return list(pos.values()), [n for k, n in neg.items() if k not in pos]


def match_action_types(pos: Sequence[dict], neg: Sequence[dict], seed: int) -> list[dict]:
    """Negatives thinned so that no action type has more negatives than positives."""
    want: dict[str, int] = {}
    for p in pos:
        want[p["action_type"]] = want.get(p["action_type"], 0) + 1
    rank = lambda s: hashlib.sha256(f"{seed}\x00{s['id']}".encode()).hexdigest()  # noqa: E731
    keep: set[str] = set()
    by_type: dict[str, list[dict]] = {}
    for n in neg:
        by_type.setdefault(n["action_type"], []).append(n)
    for kind, ns in by_type.items():
        for n in sorted(ns, key=rank)[: want.get(kind, 0)]:
            keep.add(n["id"])
    return [n for n in neg if n["id"] in keep]


def write(trajs: Sequence[Trajectory], writer: DatasetWriter, opts: ExportOptions) -> dict[str, int]:
    """Write the judge samples per split: every positive, the negatives thinned to match action types."""
    pos, neg = samples(trajs, writer, opts)
    chosen = pos + match_action_types(pos, neg, opts.seed)
    chosen.sort(key=lambda s: (s["tree_id"], s["node_id"]))
    records: dict[str, int] = {}
    for split in by_split([], opts):
        name = f"{split}.jsonl"
        records[name] = writer.jsonl(name, ({k: v for k, v in s.items() if k != "_split"}
                                            for s in chosen if s["_split"] == split))
    return records


__all__ = ["LABELS", "match_action_types", "samples", "write"]
