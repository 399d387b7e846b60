"""Supervised fine-tuning formats: one sample per step (the InferAgent's question and answer).

* ``llamafactory`` — multimodal sharegpt (``conversations`` with ``from``/``value``, a
  ``system`` column, ``images``) in ``<split>.json`` plus ``dataset_info.json`` with one
  entry per split (``m2_<split>``); point LLaMA-Factory's ``dataset_dir`` at the export.
* ``swift`` — ms-swift ``messages`` (system, user with ``<image>``, assistant) + ``images``
  in ``<split>.jsonl``.
* ``trl-sft`` — TRL's conversational vision format: ``messages`` whose contents are lists
  of ``{"type": "image"}`` / ``{"type": "text", "text": ...}`` parts, + ``images`` (paths
  relative to the export; :func:`dataset.formats.load_images` or ``cast_column`` with
  ``datasets.Image`` after joining the directory).

One ``<image>`` tag per image in every record (the current screenshot; history is text).
"""

from __future__ import annotations

from typing import Any, Iterator, Sequence

from dataset.formats import prompting
from dataset.formats.prompting import IMAGE_TAG
from dataset.model import Trajectory
from dataset.options import ExportOptions
from dataset.writer import DatasetWriter, by_split


def samples(trajs: Sequence[Trajectory], writer: DatasetWriter, opts: ExportOptions) -> Iterator[dict[str, Any]]:
    """(id, image path, system, user text, answer) of every step, in order; a step that
    several trajectories share (the same tree, intent and path so far) comes once."""
    seen: set[tuple] = set()
    for t in trajs:
        for i, step in enumerate(t.steps):
            key = step_key(t, i)
            if key in seen:
                continue
            seen.add(key)
            system, user, answer = prompting.step_prompt(t, i, opts)
            yield {"id": step_id(t, i), "trajectory": t.id, "source": t.source, "success": t.success, "step": i,
                   "image": writer.screenshot(step.screen),
                   "system": system, "user": user, "answer": answer, "action_type": step.action.action}


def step_key(t: Trajectory, i: int) -> tuple:
    """What makes a step sample: tree, intent, the node whose screen it is taken on (a node's
    path is unique) and where it leads."""
    return (t.tree_id, t.intent, t.path[i], "end" if t.steps[i].closing else t.path[i + 1])


def step_id(t: Trajectory, i: int) -> str:
    """``<tree>:<node>><next node | end>`` (plus the recycled intent's tag for recycled data)."""
    _, _, at, to = step_key(t, i)
    tag = t.id.split(":", 2)[2] if t.source != "mined" else ""
    return f"{t.tree_id}:{at}>{to}" + (f":{tag}" if tag else "")


def write_llamafactory(trajs: Sequence[Trajectory], writer: DatasetWriter, opts: ExportOptions) -> dict[str, int]:
    """Write the SFT samples in LLaMA-Factory's ShareGPT layout, one JSON file per split, and its dataset_info."""
    records: dict[str, int] = {}
    info: dict[str, Any] = {}
    for split, ts in by_split(trajs, opts).items():
        rows = [{"id": s["id"], "source": s["source"], "success": s["success"], "system": s["system"],
                 "conversations": [{"from": "human", "value": IMAGE_TAG + s["user"]},
                                   {"from": "gpt", "value": s["answer"]}],
                 "images": [s["image"]]} for s in samples(ts, writer, opts)]
        name = f"{split}.json"
        if not rows:
            writer.empty.append(name)
            continue
        writer.json(name, rows)
        records[name] = len(rows)
        info[f"m2_{split}"] = {
            "file_name": name,
            "formatting": "sharegpt",
            "columns": {"messages": "conversations", "system": "system", "images": "images"},
            "tags": {"role_tag": "from", "content_tag": "value", "user_tag": "human", "assistant_tag": "gpt"},
        }
    writer.json("dataset_info.json", info)
    return records


def write_swift(trajs: Sequence[Trajectory], writer: DatasetWriter, opts: ExportOptions) -> dict[str, int]:
    """Write the SFT samples in ms-swift's messages layout, one JSON-lines file per split."""
    records: dict[str, int] = {}
    for split, ts in by_split(trajs, opts).items():
        name = f"{split}.jsonl"
        records[name] = writer.jsonl(name, (
            {"id": s["id"], "source": s["source"], "success": s["success"],
             "messages": [{"role": "system", "content": s["system"]},
                          {"role": "user", "content": IMAGE_TAG + s["user"]},
                          {"role": "assistant", "content": s["answer"]}],
             "images": [s["image"]]} for s in samples(ts, writer, opts)))
    return records


def trl_prompt(system: str, user: str) -> list[dict[str, Any]]:
    """The system and user turns (an image, then the text) as TRL conversational messages."""
    return [{"role": "system", "content": [{"type": "text", "text": system}]},
            {"role": "user", "content": [{"type": "image"}, {"type": "text", "text": user}]}]


def trl_answer(text: str) -> list[dict[str, Any]]:
    """The assistant turn ``text`` as TRL conversational messages."""
    return [{"role": "assistant", "content": [{"type": "text", "text": text}]}]


def write_trl(trajs: Sequence[Trajectory], writer: DatasetWriter, opts: ExportOptions) -> dict[str, int]:
    """Write the SFT samples in TRL's conversational layout, one JSON-lines file per split."""
    records: dict[str, int] = {}
    for split, ts in by_split(trajs, opts).items():
        name = f"{split}.jsonl"
        records[name] = writer.jsonl(name, (
            {"id": s["id"], "source": s["source"], "success": s["success"],
             "messages": trl_prompt(s["system"], s["user"]) + trl_answer(s["answer"]),
             "images": [s["image"]]} for s in samples(ts, writer, opts)))
    return records


__all__ = ["samples", "step_id", "step_key", "trl_answer", "trl_prompt", "write_llamafactory", "write_swift",
           "write_trl"]
