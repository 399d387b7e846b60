"""Our exports loaded by the trainers' own loaders (issue 25): LLaMA-Factory 0.9.5 tokenises every
row of an ``llamafactory`` export and its collator builds ``pixel_values``; ms-swift 4.6 loads a
``swift`` export strictly and its ``qwen2_5_vl`` template encodes every row.  TRL's SFT and DPO
trainers train on ours in ``test_trl.py``; ``datasets.load_dataset`` reads every format in
``test_export.py``.

Each trainer pins other versions of transformers, trl, datasets and peft than m2's own
environment, so each runs in a virtual environment of its own, built once from
``consumers/<name>.txt`` (torch is the same CPU build, installed there, never replaced here) and
kept under ``$M2_CONSUMERS_DIR`` (default ``~/.cache/m2/consumers``) for later runs.  What
cannot run here, and why: LLaMA-Factory imports torchaudio at start and no torchaudio wheel
loads with torch 2.13 (a stand-in module takes its place: m2 exports hold no audio); Qwen2.5-VL's
video processor needs torchvision, whose wheels do not load with the CPU torch here (the
processor is built with a plain video processor; no video in our data), and ms-swift's
qwen_vl_utils imports torchvision for video at its top (a module that fails on any use stands
in, after transformers and datasets have decided they read images without it); neither
trainer's training loop runs (a 7B model on a CPU), only its data pipeline, on a tiny
Qwen2.5-VL.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent / "consumers"
WHEELS = {"llamafactory": ["llamafactory==0.9.5"], "swift": ["ms-swift==4.6.0", "qwen-vl-utils==0.0.14"]}
TORCHAUDIO_STANDIN = '"""A stand-in: LLaMA-Factory imports torchaudio; no wheel loads with this torch."""\n' \
                     '__version__ = "0.0.0"\n'


def consumer_env(name: str) -> Path:
    """The virtual environment of one trainer (built on first use; its python)."""
    reqs = (HERE / f"{name}.txt").read_text()
    key = hashlib.sha256((reqs + " ".join(WHEELS[name]) + sys.version).encode()).hexdigest()[:12]
    root = Path(os.environ.get("M2_CONSUMERS_DIR", Path.home() / ".cache" / "m2" / "consumers")) / f"{name}-{key}"
    python = root / "bin" / "python"
    if (root / ".complete").is_file():
        return python
    venv.create(root, with_pip=True, clear=True)
    pip = [str(python), "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    for cmd in (pip + ["-r", str(HERE / f"{name}.txt")], pip + ["--no-deps", *WHEELS[name]]):
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
        if done.returncode != 0:
            pytest.skip(f"cannot install {name}'s environment here: {done.stderr.strip().splitlines()[-1:]}")
    if name == "llamafactory":
        site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                   capture_output=True, text=True, check=True).stdout.strip())
        (site / "torchaudio").mkdir(exist_ok=True)
        (site / "torchaudio" / "__init__.py").write_text(TORCHAUDIO_STANDIN)
    (root / ".complete").write_text(" ".join(WHEELS[name]) + "\n")
    return python


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    pytest.importorskip("transformers")
    from m2agents.tiny_qwen import build_tiny_qwen25vl

    return build_tiny_qwen25vl(tmp_path_factory.mktemp("tiny-qwen"))


def _export(mined, out: Path, fmt: str) -> dict:
    from click.testing import CliRunner

    from m2.cli import cli

    r = CliRunner().invoke(cli, ["export", fmt, str(out), "--store", str(mined), "--include-recycled",
                                 "--split", "train=0.5,test=0.5", "--no-quality"])
    assert r.exit_code == 0, r.output
    return json.loads((out / "manifest.json").read_text())


def _run(python: Path, script: str, *args: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(HF_HUB_OFFLINE="1", TRANSFORMERS_OFFLINE="1", OMP_NUM_THREADS="1", MODELSCOPE_OFFLINE="1")
    done = subprocess.run([str(python), str(HERE / script), *args], capture_output=True, text=True, timeout=900,
                          env=env, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-6000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_llamafactory_tokenises_every_row_and_collates_pixels(mined, tiny_model, tmp_path):
    python = consumer_env("llamafactory")
    manifest = _export(mined, tmp_path / "lf", "llamafactory")
    for split in ("train", "test"):
        rows = manifest["records"].get(f"{split}.json")
        if not rows:
            continue
        got = _run(python, "lf_load.py", str(tmp_path / "lf"), str(tiny_model), split)
        assert got["rows"] == rows and got["labels_in_every_row"], got
        assert "pixel_values" in got["batch"] and "image_grid_thw" in got["batch"], got


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_ms_swift_loads_and_encodes_every_row(mined, tiny_model, tmp_path):
    python = consumer_env("swift")
    manifest = _export(mined, tmp_path / "swift", "swift")
    for name, rows in manifest["records"].items():
        got = _run(python, "swift_load.py", str(tmp_path / "swift"), str(tiny_model), name)
        assert got["rows"] == got["encoded"] == rows and got["labels_in_every_row"], got
