"""Load an ``m2 export llamafactory`` directory the way LLaMA-Factory's trainer does, and say what it got.

    python lf_load.py EXPORT_DIR MODEL_DIR SPLIT     (in a virtual environment with LLaMA-Factory 0.9.5)

``get_dataset`` with the ``qwen2_vl`` template tokenises every row of ``m2_<SPLIT>``; its SFT
collator then builds a batch with ``pixel_values``.  Prints one JSON line: rows, the batch's
tensor shapes, and whether every row has labels to learn.  MODEL_DIR is a Qwen2.5-VL
checkpoint (the tests use a tiny random one built offline).
"""

from __future__ import annotations

import json
import os
import sys
import tempfile

os.environ.setdefault("DISABLE_VERSION_CHECK", "1")  # its pins are on transformers' minor versions


def processor(model_dir: str, tokenizer):
    """Qwen2.5-VL's processor with a plain video processor: AutoProcessor wants torchvision for
    the video processor, and no torchvision wheel loads with the CPU torch here (m2 exports hold
    no video)."""
    from transformers import Qwen2_5_VLProcessor, Qwen2VLImageProcessorPil
    from transformers.video_processing_utils import BaseVideoProcessor

    class WithoutTorchvision(Qwen2_5_VLProcessor):
        def check_argument_for_proper_class(self, argument_name, argument):
            if argument_name == "video_processor":
                return None
            return super().check_argument_for_proper_class(argument_name, argument)

    proc = WithoutTorchvision(image_processor=Qwen2VLImageProcessorPil.from_pretrained(model_dir),
                              tokenizer=tokenizer, video_processor=BaseVideoProcessor())
    # what LLaMA-Factory's load_tokenizer sets on the processor it loads
    for k, v in dict(image_max_pixels=262144, image_min_pixels=1024, image_do_pan_and_scan=False,
                     crop_to_patches=False, video_max_pixels=262144, video_min_pixels=1024, video_fps=2.0,
                     video_maxlen=8, use_audio_in_video=False, audio_sampling_rate=16000).items():
        setattr(proc, k, v)
    return proc


def main(out: str, model_dir: str, split: str) -> None:
    from llamafactory.data import SFTDataCollatorWith4DAttentionMask, get_dataset, get_template_and_fix_tokenizer
    from llamafactory.hparams import get_train_args
    from llamafactory.model import load_tokenizer

    args = dict(model_name_or_path=model_dir, stage="sft", do_train=True, finetuning_type="lora",
                dataset=f"m2_{split}", dataset_dir=out, template="qwen2_vl", cutoff_len=8192,
                output_dir=tempfile.mkdtemp(prefix="lf-out-"), overwrite_cache=True, image_max_pixels=262144,
                report_to="none", use_cpu=True)
    model_args, data_args, training_args, _, _ = get_train_args(args)
    loaded = load_tokenizer(model_args)
    if loaded.get("processor") is None:
        loaded["processor"] = processor(model_dir, loaded["tokenizer"])
    template = get_template_and_fix_tokenizer(loaded["tokenizer"], data_args)
    train = get_dataset(template, model_args, data_args, training_args, stage="sft", **loaded)["train_dataset"]
    collate = SFTDataCollatorWith4DAttentionMask(template=template, processor=loaded["processor"],
                                                 tokenizer=loaded["tokenizer"], model=None, pad_to_multiple_of=8,
                                                 label_pad_token_id=-100)
    batch = collate([train[i] for i in range(min(2, len(train)))])
    learns = all(any(label != -100 for label in row["labels"]) for row in train)
    print(json.dumps({"rows": len(train), "labels_in_every_row": learns,
                      "batch": {k: list(v.shape) for k, v in batch.items() if hasattr(v, "shape")}}))


if __name__ == "__main__":
    main(*sys.argv[1:4])
