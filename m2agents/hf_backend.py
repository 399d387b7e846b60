"""The transformers backend: a local Qwen2.5-VL model directory, optionally with a LoRA adapter.

The same code path serves a 7B checkpoint on a GPU and the tiny random model of
:mod:`m2agents.tiny_qwen` on a CPU: ``Qwen2_5_VLForConditionalGeneration`` and the
tokenizer and image processor of the directory, the chat template with a generation
prompt, and the requests of :mod:`m2agents.qwen` (so the prompts, the image size and
the coordinate mapping are exactly the OpenAI backend's).

* Actions, merges, rankings and outcomes are **generated** (greedy unless ``temperature``
  is above 0) and parsed; malformed answers never raise.
* The process reward comes from the **last-position logits** of the prompt: the logits of
  the first token of "valid" and of "invalid" (ids looked up in the tokenizer; they must
  differ), softmaxed by :func:`m2core.agents.process_reward`.
  :meth:`HFJudgeAgent.process_batch` scores several nodes in one left-padded forward pass.
* fp32 on CPU, bf16 on CUDA (``dtype = "auto"``).  Agents that name the same model
  directory, adapter, device and dtype share one loaded model.

Loading needs no torchvision: the image processor is the Pillow one where torchvision is
missing, and the processor is a subclass of ``Qwen2_5_VLProcessor`` that tolerates a
missing video processor.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping, Sequence

from m2agents import qwen
from m2core.agents import Candidate, Choice, MergeResult, Outcome, ProcessJudgment, Step, Usage
from m2core.environment import Observation
from m2core.errors import ConfigError

ROLES = ("infer", "orchestra", "judge")
DTYPES = ("auto", "float32", "bfloat16", "float16")


@dataclass(frozen=True)
class ModelConfig:
    """One ``[agents.*]`` table with ``backend = "transformers"``."""

    model_dir: str
    adapter: str | None = None  # a peft LoRA adapter directory
    device: str = "cpu"  # cpu | cuda | cuda:N | auto (cuda when available)
    dtype: str = "auto"  # auto (fp32 on CPU, bf16 on CUDA) | float32 | bfloat16 | float16
    max_new_tokens: int = 256
    temperature: float = 0.0  # 0 = greedy
    batch_size: int = 8  # nodes per forward pass in process_batch
    min_pixels: int | None = None  # default: the image processor's own limits
    max_pixels: int | None = None
    attn_implementation: str | None = None  # e.g. "sdpa", "flash_attention_2"
    name: str = ""  # the agent's name in events; default "transformers:<dir name>"

    def __post_init__(self) -> None:
        if not self.model_dir or not isinstance(self.model_dir, str):
            raise ConfigError("backend transformers: model_dir is required (a local Qwen2.5-VL directory)")
        if not (Path(self.model_dir) / "config.json").is_file():
            raise ConfigError(f"backend transformers: {self.model_dir} is not a model directory (no config.json)")
        if self.adapter is not None and not (Path(self.adapter) / "adapter_config.json").is_file():
            raise ConfigError(f"backend transformers: {self.adapter} is not a LoRA adapter (no adapter_config.json)")
        if self.dtype not in DTYPES:
            raise ConfigError(f"backend transformers: dtype must be one of {', '.join(DTYPES)}, not {self.dtype!r}")
        if not isinstance(self.device, str) \
                or not (self.device in ("cpu", "cuda", "auto") or self.device.startswith("cuda:")):
            raise ConfigError(f"backend transformers: device must be cpu, cuda, cuda:N or auto, not {self.device!r}")
        for key in ("max_new_tokens", "batch_size"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"backend transformers: {key} must be a positive integer")
        if not isinstance(self.temperature, (int, float)) or self.temperature < 0:
            raise ConfigError("backend transformers: temperature must be a non-negative number")

    @property
    def agent_name(self) -> str:
        """The agent's name: ``name``, else ``transformers:`` and the model's (and adapter's) directory."""
        return self.name or f"transformers:{Path(self.model_dir).name}" + (
            f"+{Path(self.adapter).name}" if self.adapter else "")


KEYS = tuple(f.name for f in fields(ModelConfig))


def processor_class():
    """The Qwen2.5-VL processor class that loads without torchvision (training builds the same)."""
    from transformers import Qwen2_5_VLProcessor

    class TolerantQwen2_5_VLProcessor(Qwen2_5_VLProcessor):
        """``Qwen2_5_VLProcessor`` without a video processor (which needs torchvision)."""

        def check_argument_for_proper_class(self, argument_name, argument):
            if argument_name == "video_processor" and argument is None:
                return None
            return super().check_argument_for_proper_class(argument_name, argument)

    return TolerantQwen2_5_VLProcessor


def chat_template(model_dir: Path, tokenizer: Any) -> str:
    """The model directory's chat template (the tokenizer's, else the directory's file)."""
    if getattr(tokenizer, "chat_template", None):
        return tokenizer.chat_template
    if (model_dir / "chat_template.jinja").is_file():
        return (model_dir / "chat_template.jinja").read_text(encoding="utf-8")
    if (model_dir / "chat_template.json").is_file():
        return json.loads((model_dir / "chat_template.json").read_text(encoding="utf-8"))["chat_template"]
    raise ValueError(f"{model_dir} has no chat template")


class QwenModel:
    """A loaded Qwen2.5-VL model with its processor."""

    _cache: dict[tuple, "QwenModel"] = {}
    _lock = threading.Lock()

    def __init__(self, model_dir: str, adapter: str | None = None, device: str = "cpu", dtype: str = "auto",
                 attn_implementation: str | None = None):
        import torch
        from transformers import AutoImageProcessor, AutoTokenizer, Qwen2_5_VLForConditionalGeneration

        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        if dtype == "auto":
            dtype = "bfloat16" if device.startswith("cuda") else "float32"
        self.device, self.dtype = device, dtype
        path = Path(model_dir)
        self.tokenizer = AutoTokenizer.from_pretrained(path)
        self.tokenizer.padding_side = "left"  # the last position is the next token for every row
        if self.tokenizer.pad_token is None:
            self.tokenizer.pad_token = "<|endoftext|>"
        image_processor = AutoImageProcessor.from_pretrained(path)
        self.processor = processor_class()(image_processor=image_processor, tokenizer=self.tokenizer,
                                            video_processor=None, chat_template=chat_template(path, self.tokenizer))
        kwargs: dict[str, Any] = {"dtype": getattr(torch, dtype)}
        if attn_implementation:
            kwargs["attn_implementation"] = attn_implementation
        model = Qwen2_5_VLForConditionalGeneration.from_pretrained(path, **kwargs)
        if adapter:
            from peft import PeftModel

            model = PeftModel.from_pretrained(model, adapter)
        self.model = model.to(device).eval()
        self.patch = int(getattr(image_processor, "patch_size", 14))
        self.merge = int(getattr(image_processor, "merge_size", 2))
        size = getattr(image_processor, "size", None) or {}
        self.min_pixels = int(getattr(image_processor, "min_pixels", None) or size.get("shortest_edge")
                              or qwen.MIN_PIXELS)
        self.max_pixels = int(getattr(image_processor, "max_pixels", None) or size.get("longest_edge")
                              or qwen.MAX_PIXELS)
        ids = [self.tokenizer.encode(w, add_special_tokens=False) for w in qwen.PROCESS_WORDS]
        if not all(ids) or ids[0][0] == ids[1][0]:
            raise ValueError(f"the tokenizer of {model_dir} gives 'valid' and 'invalid' the same first token; "
                             "the process reward needs two distinct tokens")
        self.valid_id, self.invalid_id = ids[0][0], ids[1][0]
        self.eos_ids = self._eos_ids()
        self.lock = threading.Lock()  # one forward pass at a time per model

    def _eos_ids(self) -> list[int]:
        gc = getattr(self.model, "generation_config", None)
        eos = getattr(gc, "eos_token_id", None)
        out = list(eos) if isinstance(eos, (list, tuple)) else ([eos] if eos is not None else [])
        for t in ("<|im_end|>", "<|endoftext|>"):
            i = self.tokenizer.convert_tokens_to_ids(t)
            if isinstance(i, int) and i >= 0 and i not in out:
                out.append(i)
        return out

    @classmethod
    def get(cls, cfg: ModelConfig) -> "QwenModel":
        """The loaded model of ``cfg``, shared by the agents with its model, adapter, device, dtype and attention."""
        key = (str(Path(cfg.model_dir).resolve()), str(Path(cfg.adapter).resolve()) if cfg.adapter else None,
               cfg.device, cfg.dtype, cfg.attn_implementation)
        with cls._lock:
            m = cls._cache.get(key)
            if m is None:
                m = cls._cache[key] = cls(cfg.model_dir, cfg.adapter, cfg.device, cfg.dtype, cfg.attn_implementation)
            return m

    # -- encoding ---------------------------------------------------------------------
    def encode(self, requests: Sequence[qwen.Request]):
        """The requests as one padded batch on the model's device; RuntimeError if an image was resized."""
        texts = [self.processor.apply_chat_template(r.hf_messages(), add_generation_prompt=True, tokenize=False)
                 for r in requests]
        images = [r.image.image for r in requests if r.image is not None]
        batch = self.processor(text=texts, images=images or None, return_tensors="pt", padding=True)
        if images:  # the model must see exactly the size the coordinates are mapped from
            grids = batch["image_grid_thw"].tolist()
            for (_t, gh, gw), img in zip(grids, [r.image for r in requests if r.image is not None]):
                if (gw * self.patch, gh * self.patch) != img.model_size:
                    raise RuntimeError(f"the image processor resized {img.model_size} to "
                                       f"{(gw * self.patch, gh * self.patch)}; set min_pixels/max_pixels "
                                       "within the processor's limits")
        return batch.to(self.device)

    def last_logits(self, requests: Sequence[qwen.Request]):
        """Float32 logits of the next token after each prompt, [len(requests), vocab]."""
        import torch

        batch = self.encode(requests)
        with self.lock, torch.inference_mode():
            out = self.model(**batch, use_cache=False, logits_to_keep=1)
        return out.logits[:, -1, :].float().cpu(), batch["attention_mask"].sum(dim=1).tolist()

    def generate(self, requests: Sequence[qwen.Request], max_new_tokens: int, temperature: float = 0.0,
                 seed: int = 0) -> list[tuple[str, int, int]]:
        """(text, prompt tokens, completion tokens) per request."""
        import torch

        batch = self.encode(requests)
        kwargs: dict[str, Any] = {"max_new_tokens": max_new_tokens, "eos_token_id": self.eos_ids,
                                  "pad_token_id": self.tokenizer.pad_token_id}
        if temperature > 0:
            kwargs.update(do_sample=True, temperature=float(temperature), top_p=1.0, top_k=0)
        else:
            kwargs.update(do_sample=False, temperature=None, top_p=None, top_k=None)
        with self.lock, torch.inference_mode():
            if temperature > 0:
                torch.manual_seed(seed)
            out = self.model.generate(**batch, **kwargs)
        n_in = batch["input_ids"].shape[1]
        results = []
        for row, prompt_len in zip(out[:, n_in:].tolist(), batch["attention_mask"].sum(dim=1).tolist()):
            ids = []
            for t in row:
                if t in self.eos_ids:
                    ids.append(t)
                    break
                ids.append(t)
            text = self.tokenizer.decode([t for t in ids if t not in self.eos_ids], skip_special_tokens=False)
            results.append((text, int(prompt_len), len(ids)))
        return results


class _Agent:
    def __init__(self, config: ModelConfig, model: QwenModel | None = None, seed: int = 0):
        self.config = config
        self.model = model or QwenModel.get(config)
        self.seed = seed
        self.name = config.agent_name
        self.prompts: dict[str, str] = {}  # prompt name -> sha256 of the prompts this agent used
        self.pixels = qwen.Pixels(config.min_pixels or self.model.min_pixels,
                                  config.max_pixels or self.model.max_pixels)

    def _generate(self, req: qwen.Request, max_new_tokens: int | None = None) -> tuple[str, Usage]:
        self.prompts.update(req.prompts)
        start = time.perf_counter()
        (text, p, c), = self.model.generate([req], max_new_tokens or self.config.max_new_tokens,
                                            self.config.temperature, self.seed)
        return text, Usage(calls=1, prompt_tokens=p, completion_tokens=c, latency_s=time.perf_counter() - start)

    def ask(self, text: str, observation: Observation | None = None, *,
            max_tokens: int | None = None) -> tuple[str, Usage]:
        """A free-form question (recycling filter, intent generation) with an optional screenshot."""
        img = qwen.prepare_image(observation, self.pixels.min_pixels, self.pixels.max_pixels) \
            if observation is not None else None
        return self._generate(qwen.Request(system=qwen.DEFAULT_SYSTEM, text=text, image=img), max_tokens)


class HFInferAgent(_Agent):
    def propose(self, intent: str, observation: Observation, history: Sequence[Step],
                previous: Sequence[Candidate]) -> Candidate:
        """Generate one candidate action with the local model (the infer prompt with the screenshot)."""
        req = qwen.infer_request(intent, observation, history, previous, self.pixels)
        raw, usage = self._generate(req)
        return qwen.parse_candidate(raw, req.image, self.name, usage=usage)


class HFOrchestraAgent(_Agent):
    def merge(self, intent: str, observation: Observation, candidates: Sequence[Candidate]) -> MergeResult:
        """Ask the local model which candidates are equivalent (no call for one candidate or none)."""
        n = len(candidates)
        if n <= 1:
            return MergeResult(groups=tuple((i,) for i in range(n)), usage=Usage(calls=0))
        raw, usage = self._generate(qwen.merge_request(intent, observation, candidates, self.pixels))
        groups, _problem = qwen.parse_groups(raw, n)
        return MergeResult(groups=groups, raw=raw, usage=usage)

    def choose(self, intent: str, observation: Observation, history: Sequence[Step],
               options: Sequence[Candidate]) -> Choice:
        """Ask the local model for the letter of the best option (no call for a single option)."""
        n = len(options)
        if n <= 1:
            return Choice(index=0, usage=Usage(calls=0))
        raw, usage = self._generate(qwen.rank_request(intent, observation, history, options, self.pixels),
                                    min(self.config.max_new_tokens, 16))
        index, _problem = qwen.parse_letter(raw, n)
        return Choice(index=index, raw=raw, usage=usage)


class HFJudgeAgent(_Agent):
    def outcome(self, intent: str, observation: Observation, history: Sequence[Step]) -> Outcome:
        """Ask the local model for the path's status and its reason."""
        raw, usage = self._generate(qwen.judge_request("outcome", intent, observation, history, self.pixels))
        status, rationale, _problem = qwen.parse_status(raw)
        return Outcome(status=status, rationale=rationale, raw=raw, usage=usage)

    def process(self, intent: str, observation: Observation, history: Sequence[Step]) -> ProcessJudgment:
        """The process judgment of one path (a batch of one)."""
        return self.process_batch(intent, [observation], [history])[0]

    def process_batch(self, intent: str, observations: Sequence[Observation],
                      histories: Sequence[Sequence[Step]]) -> list[ProcessJudgment]:
        """Process rewards of several nodes of one intent, ``batch_size`` per forward pass."""
        reqs = [qwen.judge_request("process", intent, o, h, self.pixels)
                for o, h in zip(observations, histories, strict=True)]
        for r in reqs[:1]:
            self.prompts.update(r.prompts)
        out: list[ProcessJudgment] = []
        bs = self.config.batch_size
        for i in range(0, len(reqs), bs):
            chunk = reqs[i : i + bs]
            start = time.perf_counter()
            logits, lengths = self.model.last_logits(chunk)
            latency = (time.perf_counter() - start) / len(chunk)
            for row, n in zip(logits, lengths):
                lv, li = float(row[self.model.valid_id]), float(row[self.model.invalid_id])
                word = "valid" if lv >= li else "invalid"
                out.append(ProcessJudgment(logit_valid=lv, logit_invalid=li, raw=word,
                                           usage=Usage(calls=1, prompt_tokens=int(n), latency_s=latency)))
        return out


_CLASSES = {"infer": HFInferAgent, "orchestra": HFOrchestraAgent, "judge": HFJudgeAgent}


def config_from_spec(spec: Mapping[str, Any], where: str = "backend transformers") -> ModelConfig:
    """The ModelConfig of a ``transformers`` backend spec; ConfigError on an unknown key or no model_dir."""
    opts = {k: v for k, v in spec.items() if k not in ("backend", "count")}
    bad = sorted(set(opts) - set(KEYS))
    if bad:
        raise ConfigError(f"{where}: unknown key {bad[0]!r}; expected one of {', '.join(KEYS)}")
    if "model_dir" not in opts:
        raise ConfigError(f"{where}: model_dir is required")
    return ModelConfig(**opts)


def make_agent(role: str, spec: Mapping[str, Any], seed: int = 0):
    """The agent for ``role`` ("infer", "orchestra" or "judge") from an ``[agents.*]`` table
    (a judge's ``process`` sub-table: :mod:`m2agents.backends`)."""
    if role not in _CLASSES:
        raise ConfigError(f"unknown agent role {role!r}; expected one of {', '.join(ROLES)}")
    if spec.get("backend", "transformers") != "transformers":
        raise ConfigError(f"agents.{role}: backend {spec.get('backend')!r} is not the transformers backend")
    cfg = config_from_spec(spec, f"agents.{role} (backend transformers)")
    try:
        model = QwenModel.get(cfg)
    except (OSError, ValueError) as err:
        raise ConfigError(f"agents.{role}: cannot load {cfg.model_dir}: {' '.join(str(err).split())[:300]}") from None
    return _CLASSES[role](cfg, model=model, seed=seed)


__all__ = [
    "HFInferAgent",
    "HFJudgeAgent",
    "HFOrchestraAgent",
    "KEYS",
    "ModelConfig",
    "QwenModel",
    "chat_template",
    "make_agent",
    "processor_class",
]
