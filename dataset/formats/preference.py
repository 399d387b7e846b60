"""Preference pairs (TRL vision DPO): the action on a success path as *chosen*, and a wrong
branch beside it as *rejected* — a sibling the JudgeAgent judged ``failure`` (or that the
device could not carry out), a sibling whose process reward was below
:data:`dataset.from_log.REJECT_BELOW`, or a candidate the InferAgent gave that did not parse
(its raw text).  One record per (step, wrong branch); steps without a wrong branch give none.

Record: ``prompt`` (system + user turn with the image), ``chosen`` and ``rejected``
(one assistant turn each), ``images`` (the screenshot the step was taken on), plus ``id``
and ``rejected_kind`` for filtering.
"""

from __future__ import annotations

from typing import Any, Iterator, Sequence

from dataset.formats import prompting
from dataset.formats.sft import step_id, step_key, trl_answer, trl_prompt
from dataset.model import Trajectory
from dataset.options import ExportOptions
from dataset.writer import DatasetWriter, by_split


def pairs(trajs: Sequence[Trajectory], writer: DatasetWriter, opts: ExportOptions) -> Iterator[dict[str, Any]]:
    """One preference pair per wrong branch of each step: the same prompt, the step chosen, the branch rejected."""
    seen: set[tuple] = set()
    for t in trajs:
        for i, step in enumerate(t.steps):
            key = step_key(t, i)
            if not step.wrong or key in seen:
                continue
            seen.add(key)
            system, user, chosen = prompting.step_prompt(t, i, opts)
            image = writer.screenshot(step.screen)
            for j, b in enumerate(step.wrong):
                rejected = prompting.branch_answer(b, step.screen, opts, t.intent)
                if not rejected.strip() or rejected == chosen:
                    continue
                yield {"id": f"{step_id(t, i)}:{j}", "source": t.source, "system": system, "user": user,
                       "chosen": chosen,
                       "rejected": rejected, "image": image, "kind": b.kind}


def write_trl_dpo(trajs: Sequence[Trajectory], writer: DatasetWriter, opts: ExportOptions) -> dict[str, int]:
    """Write the preference pairs in TRL's DPO layout, one JSON-lines file per split."""
    records: dict[str, int] = {}
    for split, ts in by_split(trajs, opts).items():
        name = f"{split}.jsonl"
        records[name] = writer.jsonl(name, (
            {"id": p["id"], "source": p["source"], "success": True,  # the chosen answer is a success path's step
             "prompt": trl_prompt(p["system"], p["user"]), "chosen": trl_answer(p["chosen"]),
             "rejected": trl_answer(p["rejected"]), "images": [p["image"]], "rejected_kind": p["kind"]}
            for p in pairs(ts, writer, opts)))
    return records


__all__ = ["pairs", "write_trl_dpo"]
