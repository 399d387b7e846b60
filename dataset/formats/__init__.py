"""The dataset formats of ``m2 export``: one module each, registered in :data:`FORMATS`.

=================  ==========================================================================
format             what
=================  ==========================================================================
``jsonl``          native: one trajectory a line, every step with what the log knows of it
``llamafactory``   LLaMA-Factory multimodal sharegpt, one sample a step, + ``dataset_info.json``
``swift``          ms-swift ``messages`` + ``images``, one sample a step
``trl-sft``        TRL vision SFT: conversational ``messages`` with content parts + ``images``
``trl-dpo``        TRL vision DPO: ``prompt`` / ``chosen`` / ``rejected`` + ``images``
``judge``          JudgeAgent process-model data: "valid" / "invalid", 9:1 train/test
``androidcontrol`` AndroidControl-style episodes
=================  ==========================================================================

Every SFT-style prompt comes from :mod:`dataset.formats.prompting`, which builds it with the
InferAgent's own prompt code, so a model trained on an export is a drop-in InferAgent.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from dataset.formats import androidcontrol, judge, native, preference, sft


@dataclass(frozen=True)
class FormatSpec:
    write: Callable[..., dict[str, int]]  # (trajectories, writer, options) -> records per file
    branches: bool = False  # needs the wrong branches beside each step
    default_split: str | None = None
    help: str = ""


FORMATS: dict[str, FormatSpec] = {
    "jsonl": FormatSpec(native.write, help="native: one trajectory per line"),
    "llamafactory": FormatSpec(sft.write_llamafactory, help="LLaMA-Factory sharegpt + dataset_info.json"),
    "swift": FormatSpec(sft.write_swift, help="ms-swift messages + images"),
    "trl-sft": FormatSpec(sft.write_trl, help="TRL vision SFT (messages + images)"),
    "trl-dpo": FormatSpec(preference.write_trl_dpo, branches=True,
                          help="TRL vision DPO (prompt/chosen/rejected + images)"),
    "judge": FormatSpec(judge.write, branches=True, default_split="train=0.9,test=0.1",
                        help="JudgeAgent process-model data (valid/invalid)"),
    "androidcontrol": FormatSpec(androidcontrol.write, help="AndroidControl-style episodes"),
}


__all__ = ["FORMATS", "FormatSpec"]
