"""Load an ``m2 export swift`` file the way ms-swift's trainer does, and say what it got.

    python swift_load.py EXPORT_DIR MODEL_DIR FILE     (in a virtual environment with ms-swift 4.6)

``swift.load_dataset`` (strict) reads FILE; the ``qwen2_5_vl`` template (named: ms-swift cannot
choose between qwen2_5_vl and mimo_vl by itself) encodes every row in training mode.  Prints
one JSON line: rows, encoded rows, and whether every row has labels to learn.
"""

from __future__ import annotations

import enum
import importlib.machinery
import json
import os
import sys
import types


def without_torchvision() -> None:
    """Let ``qwen_vl_utils`` import: it imports torchvision at its top for video (reading and
    resizing frames), and no torchvision wheel loads with the CPU torch here.  transformers has
    decided by then that torchvision is absent (it reads images with PIL); the module put in its
    place has only what that import names, and fails on any use: m2 exports hold no video."""
    import datasets  # noqa: F401  (each decides, without torchvision, how it reads images)
    import swift  # noqa: F401
    import transformers.image_utils  # noqa: F401

    def unavailable(*args, **kwargs):
        raise RuntimeError("torchvision is not available here: no video")

    tv = types.ModuleType("torchvision")
    tv.__spec__ = importlib.machinery.ModuleSpec("torchvision", None)
    tv.__version__ = "0.0.0"
    tv.io = types.SimpleNamespace(read_video=unavailable)
    tv.transforms = types.SimpleNamespace(functional=types.SimpleNamespace(resize=unavailable),
                                          InterpolationMode=enum.Enum("InterpolationMode", "NEAREST BILINEAR BICUBIC"))
    sys.modules.update({"torchvision": tv, "torchvision.io": tv.io, "torchvision.transforms": tv.transforms})


def qwen25vl_processor(model_dir: str):
    """Qwen2.5-VL's processor with a plain video processor (its own, like AutoProcessor, wants
    torchvision)."""
    from transformers import AutoTokenizer, Qwen2_5_VLProcessor, Qwen2VLImageProcessorPil
    from transformers.video_processing_utils import BaseVideoProcessor

    class WithoutTorchvision(Qwen2_5_VLProcessor):
        def check_argument_for_proper_class(self, argument_name, argument):
            if argument_name == "video_processor":
                return None
            return super().check_argument_for_proper_class(argument_name, argument)

    return WithoutTorchvision(image_processor=Qwen2VLImageProcessorPil.from_pretrained(model_dir),
                              tokenizer=AutoTokenizer.from_pretrained(model_dir), video_processor=BaseVideoProcessor())


def main(out: str, model_dir: str, name: str) -> None:
    os.environ.setdefault("MAX_PIXELS", "262144")
    os.chdir(out)  # relative image paths resolve against the working directory
    without_torchvision()
    import swift

    train, _ = swift.load_dataset([name], strict=True)
    # ms-swift loads the processor with AutoProcessor, which wants torchvision for Qwen2.5-VL's
    # video processor: it gets the one built without it, and sets its own model facts on it
    import transformers

    transformers.AutoProcessor.from_pretrained = classmethod(lambda cls, path, **kw: qwen25vl_processor(path))
    processor = swift.get_processor(model_dir, model_type="qwen2_5_vl", download_model=False)
    template = swift.get_template(processor, template_type="qwen2_5_vl", max_length=8192)
    template.set_mode("train")
    encoded = learns = 0
    keys: list[str] = []
    for row in train:
        enc = template.encode(row)
        encoded += bool(enc["input_ids"])
        learns += any(label != -100 for label in enc["labels"])
        keys = sorted(enc)
    print(json.dumps({"rows": len(train), "encoded": encoded, "labels_in_every_row": learns == len(train),
                      "keys": keys}))


if __name__ == "__main__":
    main(*sys.argv[1:4])
