"""Qwen2.5-VL conventions shared by the OpenAI-compatible and the transformers backends.

Requests
    Every question to a model is one :class:`Request`: a system prompt, one user turn with
    **one image** (the current screenshot, smart-resized) and text.  History travels as
    text ("Task progress ... Step 1: {...}; "), never as earlier images.  The same
    :class:`Request` becomes OpenAI chat messages (image as a base64 data URL) or a
    transformers chat (image as a PIL image), so both backends ask exactly the same thing.

Coordinate spaces
    A Qwen2.5-VL model sees the screenshot resized to :func:`m2core.actions.smart_resize`
    of the **device** size (sides multiples of 28 within ``min_pixels``..``max_pixels``)
    and answers in pixels of that image.  Actions shown to the model (history, earlier
    proposals) are mapped there with :func:`to_model`; answers come back with
    :func:`to_device` (clamped onto the screen).

Answers
    Parsers never raise.  A malformed action becomes ``Candidate(action=None, error=...)``;
    the other answers fall back to a documented default and say so in their second
    return value:

    ==============  =================================================  =====================
    parser          accepts                                            fallback
    ==============  =================================================  =====================
    parse_candidate ``<tool_call>`` JSON, bare JSON, OpenAI tool_calls  invalid Candidate
    parse_groups    ``{"groups": [[0, 2], [1]]}`` or ``[[0, 2], [1]]``   every candidate alone
    parse_letter    "B", "(B)", "Answer: B", "B. swipe up"              option A (index 0)
    parse_status    "Status: failure", a bare status word, paper names  ``intermediate``
    parse_score     "Score: 7", a bare number 0-10                      None
    ==============  =================================================  =====================

    ``intermediate`` is the outcome fallback because it neither ends a branch nor rewards
    it: the process model then scores the node.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import math
import re
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from m2core import prompts
from m2core.actions import (
    MAX_PIXELS,
    MIN_PIXELS,
    Action,
    ActionError,
    parse_action,
    smart_resize,
    to_device,
    to_model,
)
from m2core.agents import Candidate, Status, Step, Usage
from m2core.environment import Observation

DEFAULT_SYSTEM = "You are a helpful assistant."
LETTERS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
# A "valid"/"invalid" entry missing from the served top_logprobs counts as this log-probability:
# far below anything a server reports, so the listed word takes (almost) all the mass; with both
# missing the reward is 0.5 (no information).
LOGPROB_FLOOR = -1e4
PROCESS_WORDS = ("valid", "invalid")


# =============================================================================
# Images
# =============================================================================
def model_size(width: int, height: int, min_pixels: int = MIN_PIXELS, max_pixels: int = MAX_PIXELS) -> tuple[int, int]:
    """(width, height) of the image a Qwen2.5-VL model sees for a ``width`` x ``height`` screen."""
    h, w = smart_resize(height, width, min_pixels=min_pixels, max_pixels=max_pixels)
    return w, h


@dataclass(frozen=True)
class ModelImage:
    """The current screenshot as the model sees it, with both coordinate spaces."""

    image: Any = field(repr=False)  # PIL.Image.Image, RGB, model size
    device_size: tuple[int, int]
    _encoded: dict[str, bytes] = field(default_factory=dict, repr=False, compare=False)

    @property
    def model_size(self) -> tuple[int, int]:
        """The size (width, height) of the image the model sees."""
        return self.image.size

    def encode(self, fmt: str = "png") -> bytes:
        """The image encoded as PNG or JPEG (quality 90), once per format."""
        if fmt not in self._encoded:  # one encoding per image and format, however many questions
            buf = io.BytesIO()
            if fmt == "jpeg":
                self.image.save(buf, format="JPEG", quality=90)
            else:
                self.image.save(buf, format="PNG")
            self._encoded[fmt] = buf.getvalue()
        return self._encoded[fmt]

    def data_url(self, fmt: str = "png") -> str:
        """The encoded image as a base64 ``data:`` URL."""
        return f"data:image/{fmt};base64," + base64.b64encode(self.encode(fmt)).decode("ascii")

    def to_device(self, action: Action) -> Action:
        """An action in model pixels mapped to device pixels, clamped onto the screen."""
        a = to_device(action, self.model_size, self.device_size)
        dw, dh = self.device_size

        def clamp(p: tuple[int, int] | None) -> tuple[int, int] | None:
            return None if p is None else (min(p[0], dw - 1), min(p[1], dh - 1))

        if a.coordinate is None:
            return a
        return Action(**{**a.__dict__, "coordinate": clamp(a.coordinate), "coordinate2": clamp(a.coordinate2)})


def prepare_image(obs: Observation, min_pixels: int = MIN_PIXELS, max_pixels: int = MAX_PIXELS) -> ModelImage:
    """Decode the observation's screenshot and resize it to the model's size (Pillow, bicubic
    as Qwen's image processor).  Raises ValueError for a missing or undecodable screenshot:
    sending a blank image instead would silently mine garbage.  The last few results are
    cached: one expansion asks several questions about the same screen."""
    if not obs.screenshot:
        raise ValueError("the observation has no screenshot; a vision model cannot judge a screen it cannot see")
    key = (hashlib.sha256(obs.screenshot).hexdigest(), obs.width, obs.height, min_pixels, max_pixels)
    with _IMAGE_LOCK:
        hit = _IMAGES.get(key)
        if hit is not None:
            _IMAGES.move_to_end(key)
            return hit
    img = _prepare(obs, min_pixels, max_pixels)
    with _IMAGE_LOCK:
        _IMAGES[key] = img
        while len(_IMAGES) > 16:
            _IMAGES.popitem(last=False)
    return img


_IMAGES: "OrderedDict[tuple, ModelImage]" = OrderedDict()
_IMAGE_LOCK = threading.Lock()


def _prepare(obs: Observation, min_pixels: int, max_pixels: int) -> ModelImage:
    from PIL import Image

    try:
        img = Image.open(io.BytesIO(obs.screenshot))
        img.load()
    except Exception as err:  # Pillow raises many types for bad data
        raise ValueError(f"the observation's screenshot cannot be decoded: {err}") from None
    img = img.convert("RGB")
    size = model_size(obs.width, obs.height, min_pixels, max_pixels)
    if img.size != size:
        img = img.resize(size, Image.BICUBIC)
    return ModelImage(image=img, device_size=(obs.width, obs.height))


# =============================================================================
# Requests
# =============================================================================
@dataclass(frozen=True)
class Request:
    """One question to a Qwen2.5-VL model: system prompt + one user turn (image + text)."""

    system: str
    text: str
    image: ModelImage | None
    prompts: tuple[tuple[str, str], ...] = ()  # (name, sha256) of each prompt file used

    def openai_messages(self, image_format: str = "png") -> list[dict[str, Any]]:
        """The request as OpenAI chat messages: the system prompt, then the image (a data URL) and text."""
        content: list[dict[str, Any]] = []
        if self.image is not None:
            content.append({"type": "image_url", "image_url": {"url": self.image.data_url(image_format)}})
        content.append({"type": "text", "text": self.text})
        return [{"role": "system", "content": self.system}, {"role": "user", "content": content}]

    def hf_messages(self) -> list[dict[str, Any]]:
        """The request as chat-template messages for a local processor (an image placeholder, the text)."""
        content: list[dict[str, Any]] = []
        if self.image is not None:
            content.append({"type": "image"})
        content.append({"type": "text", "text": self.text})
        return [{"role": "system", "content": [{"type": "text", "text": self.system}]},
                {"role": "user", "content": content}]


def mobile_use_tool(width: int, height: int) -> dict[str, Any]:
    """The ``mobile_use`` function schema, with the model-space screen resolution."""
    return json.loads(prompts.load("mobile_use_tool").render(width=width, height=height))


def system_prompt(width: int, height: int) -> str:
    """The InferAgent system prompt: Qwen's function-call format with the ``mobile_use`` tool."""
    tool = {"type": "function", "function": mobile_use_tool(width, height)}
    return prompts.load("infer_system").render(tools=json.dumps(tool, ensure_ascii=False))


def _args(action: Action, device: tuple[int, int], model: tuple[int, int]) -> str:
    return json.dumps(to_model(action, device, model).to_args(), ensure_ascii=False)


def _label(action: Action, description: str) -> str:
    """A description worth showing next to the JSON (the default one repeats device pixels)."""
    d = (description or "").strip()
    return f" ({d})" if d and d != action.describe() else ""


def history_text(history: Sequence[Step], current: Observation, min_pixels: int = MIN_PIXELS,
                 max_pixels: int = MAX_PIXELS) -> str:
    """"Step 1: {...}; Step 2: {...}; " with each action in its own screen's model pixels."""
    parts = []
    for i, step in enumerate(history, 1):
        obs = step.observation or current
        dev = (obs.width, obs.height)
        parts.append(f"Step {i}: {_args(step.action, dev, model_size(*dev, min_pixels, max_pixels))}"
                     f"{_label(step.action, step.description)}; ")
    return "".join(parts)


def _candidate_lines(cands: Sequence[Candidate], img: ModelImage, labels: Sequence[str], sep: str) -> str:
    lines = []
    for label, c in zip(labels, cands):
        if c.action is None:
            continue
        lines.append(f"{label}{sep} {_args(c.action, img.device_size, img.model_size)}"
                     f"{_label(c.action, c.description)}")
    return "\n".join(lines)


@dataclass(frozen=True)
class Pixels:
    """The image size limits of the model being asked (Qwen2.5-VL's defaults)."""

    min_pixels: int = MIN_PIXELS
    max_pixels: int = MAX_PIXELS


def infer_request(intent: str, obs: Observation, history: Sequence[Step], previous: Sequence[Candidate],
                  px: Pixels = Pixels()) -> Request:
    """The InferAgent's request: the screenshot, the intent, the history and the earlier candidates."""
    img = prepare_image(obs, px.min_pixels, px.max_pixels)
    used = [prompts.load(n) for n in ("mobile_use_tool", "infer_system", "infer_user")]
    prev = ""
    if any(c.action is not None for c in previous):
        p = prompts.load("infer_previous")
        used.append(p)
        n = len([c for c in previous if c.action is not None])
        prev = p.render(actions=_candidate_lines([c for c in previous if c.action is not None], img,
                                                 [str(i) for i in range(1, n + 1)], ".")) + "\n"
    text = prompts.load("infer_user").render(intent=intent,
                                             history=history_text(history, obs, px.min_pixels, px.max_pixels),
                                             previous=prev)
    return Request(system=system_prompt(*img.model_size), text=text, image=img,
                   prompts=tuple((p.name, p.sha256) for p in used))


def merge_request(intent: str, obs: Observation, candidates: Sequence[Candidate], px: Pixels = Pixels()) -> Request:
    """The OrchestraAgent's merge request: the screenshot, the intent and the numbered candidates."""
    img = prepare_image(obs, px.min_pixels, px.max_pixels)
    p = prompts.load("merge")
    w, h = img.model_size
    lines = []
    for i, c in enumerate(candidates):
        body = _args(c.action, img.device_size, img.model_size) + _label(c.action, c.description) \
            if c.action is not None else "(not a valid action)"
        lines.append(f"{i}: {body}")
    text = p.render(width=w, height=h, intent=intent, candidates="\n".join(lines))
    return Request(system=DEFAULT_SYSTEM, text=text, image=img, prompts=((p.name, p.sha256),))


def rank_request(intent: str, obs: Observation, history: Sequence[Step], options: Sequence[Candidate],
                 px: Pixels = Pixels()) -> Request:
    """The OrchestraAgent's ranking request: the options lettered (as many as there are letters)."""
    img = prepare_image(obs, px.min_pixels, px.max_pixels)
    p = prompts.load("rank")
    w, h = img.model_size
    opts = options[: len(LETTERS)]
    lines = []
    for i, c in enumerate(opts):
        body = _args(c.action, img.device_size, img.model_size) + _label(c.action, c.description) \
            if c.action is not None else "(not a valid action)"
        lines.append(f"{LETTERS[i]}. {body}")
    letters = ", ".join(LETTERS[: len(opts)])
    text = p.render(width=w, height=h, intent=intent, history=history_text(history, obs, px.min_pixels, px.max_pixels),
                    options="\n".join(lines), letters=letters)
    return Request(system=DEFAULT_SYSTEM, text=text, image=img, prompts=((p.name, p.sha256),))


def judge_request(kind: str, intent: str, obs: Observation, history: Sequence[Step], px: Pixels = Pixels()) -> Request:
    """``kind`` = "outcome" or "process"."""
    img = prepare_image(obs, px.min_pixels, px.max_pixels)
    p = prompts.load(kind)
    text = p.render(intent=intent, history=history_text(history, obs, px.min_pixels, px.max_pixels))
    return Request(system=DEFAULT_SYSTEM, text=text, image=img, prompts=((p.name, p.sha256),))


# =============================================================================
# Structured output schemas (vLLM ``extra_body={"structured_outputs": ...}``)
# =============================================================================
def merge_schema(n: int) -> dict[str, Any]:
    """The structured-output schema of a merge answer: groups of indices in 0..n-1."""
    return {"json": {
        "type": "object",
        "properties": {"groups": {"type": "array", "items": {
            "type": "array", "items": {"type": "integer", "minimum": 0, "maximum": max(n - 1, 0)}}}},
        "required": ["groups"],
    }}


def rank_schema(n: int) -> dict[str, Any]:
    """The structured-output choice of a ranking answer: one of the first ``n`` letters."""
    return {"choice": list(LETTERS[: min(n, len(LETTERS))])}


# =============================================================================
# Parsers: never raise
# =============================================================================
_THOUGHT = re.compile(r"Thought\s*[:：]\s*(.*?)(?=\n\s*Action\s*[:：]|<tool_call>|\Z)", re.S | re.I)
_ACTION_LINE = re.compile(r"^\s*Action\s*[:：]\s*(.+?)\s*$", re.M)


def parse_candidate(raw: str, img: ModelImage, backend: str, *, usage: Usage = Usage(),
                    tool_call: Mapping[str, Any] | None = None) -> Candidate:
    """A model answer (text, or an OpenAI ``tool_calls`` entry) → :class:`Candidate` in device pixels."""
    raw = raw if isinstance(raw, str) else str(raw)
    thought = ""
    description = ""
    try:
        m = _THOUGHT.search(raw)
        thought = m.group(1).strip()[:2000] if m else ""
        m = _ACTION_LINE.search(raw.split("<tool_call>")[0])
        description = m.group(1).strip()[:500] if m else ""
        action = parse_action(tool_call if tool_call is not None else raw, screen=img.model_size)
        action = img.to_device(action)
    except (ActionError, ValueError, TypeError, RecursionError) as err:
        return Candidate(raw=raw, action=None, backend=backend, thought=thought, error=str(err) or type(err).__name__,
                         usage=usage)
    return Candidate(raw=raw, action=action, backend=backend, description=description or action.describe(),
                     thought=thought, usage=usage)


def _json_in(text: str, open_: str, close: str) -> Any:
    start, end = text.find(open_), text.rfind(close)
    if start < 0 or end <= start:
        raise ValueError("no JSON found")
    return json.loads(text[start : end + 1])


def parse_groups(text: str, n: int) -> tuple[tuple[tuple[int, ...], ...], str | None]:
    """Merge groups over ``n`` candidates: every index in exactly one group, each group sorted
    (its first index, the earliest proposal, is the one kept), groups ordered by first index.
    Indices the answer forgets become groups of their own; repeated ones keep their first group."""
    singletons = tuple((i,) for i in range(n))
    try:
        try:
            obj = _json_in(text, "{", "}")
        except (ValueError, RecursionError):
            obj = _json_in(text, "[", "]")
        groups = obj.get("groups") if isinstance(obj, dict) else obj
        if not isinstance(groups, list):
            return singletons, "merge answer has no list of groups"
    except (ValueError, RecursionError, AttributeError):
        return singletons, "merge answer is not JSON"
    seen: set[int] = set()
    out: list[list[int]] = []
    problems = []
    for g in groups:
        members = g if isinstance(g, list) else [g]
        kept = []
        for i in members:
            if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < n:
                problems.append(f"bad index {i!r}"[:60])
            elif i not in seen:
                seen.add(i)
                kept.append(i)
        if kept:
            out.append(sorted(kept))
    missing = [i for i in range(n) if i not in seen]
    if missing:
        problems.append(f"indices {missing} missing")
    out.extend([i] for i in missing)
    out.sort(key=lambda g: g[0])
    return tuple(tuple(g) for g in out), ("; ".join(problems) or None)


_LETTER_CUE = re.compile(r"(?:answer|option|choice|choose)\s*(?:is)?\s*[:：]?\s*\**\s*\(?([A-Z])\b", re.I)


def parse_letter(text: str, n: int) -> tuple[int, str | None]:
    """The chosen option's index among ``n`` options (letters A, B, C ...)."""
    n = max(0, min(n, len(LETTERS)))
    letters = LETTERS[:n]
    if n == 0:
        return 0, "no options"
    s = text.strip().strip("*").strip()
    m = re.match(r"^\(?([A-Z])(?![A-Za-z])", s)
    if m and m.group(1) in letters:
        return letters.index(m.group(1)), None
    m = _LETTER_CUE.search(text)
    if m and m.group(1).upper() in letters:
        return letters.index(m.group(1).upper()), None
    found = {x for x in re.findall(r"(?<![A-Za-z])([A-Z])(?![A-Za-z])", text) if x in letters}
    if len(found) == 1:
        return letters.index(found.pop()), None
    return 0, "no single option letter in the answer; took option A"


_STATUS_WORDS: dict[str, Status] = {
    "success": "success",
    "succeeded": "success",
    "successful": "success",
    "failure": "failure",
    "failed": "failure",
    "fail": "failure",
    "impossible_to_succeed": "failure",
    "impossible": "failure",
    "intermediate": "intermediate",
    "not_yet_succeeded": "intermediate",
    "in_progress": "intermediate",
}
_STATUS_LINE = re.compile(r"Status\s*[:：]\s*\**\s*([A-Za-z_ ]+)", re.I)
_RATIONALE = re.compile(r"Rationale\s*[:：]\s*(.*?)(?=\n\s*Status\s*[:：]|\Z)", re.S | re.I)


def _status_of(word: str) -> Status | None:
    w = "_".join(word.strip().lower().replace("-", "_").split())
    if w in _STATUS_WORDS:
        return _STATUS_WORDS[w]
    for phrase in ("impossible_to_succeed", "not_yet_succeeded", "in_progress"):
        if w.startswith(phrase):
            return _STATUS_WORDS[phrase]
    return _STATUS_WORDS.get(w.split("_")[0]) if w else None


def parse_status(text: str) -> tuple[Status, str, str | None]:
    """(status, rationale, problem).  Falls back to ``intermediate``."""
    m = _RATIONALE.search(text)
    rationale = m.group(1).strip()[:2000] if m else ""
    for m in _STATUS_LINE.finditer(text):
        st = _status_of(m.group(1))
        if st is not None:
            return st, rationale, None
    bare = re.sub(r"[^a-z_ -]", "", text.strip().lower())
    st = _status_of(bare)
    if st is not None:
        return st, rationale or "", None
    low = text.lower()
    for phrase, st in (("impossible_to_succeed", "failure"), ("not_yet_succeeded", "intermediate")):
        if phrase in low:
            return st, rationale or text.strip()[:2000], None
    return "intermediate", rationale or text.strip()[:2000], "no status word in the answer; took intermediate"


def parse_score(text: str) -> float | None:
    """A 0-10 quality score (recycling filter); None when the answer has none."""
    m = re.search(r"Score\s*[:：]\s*\**\s*(\d+(?:\.\d+)?)", text, re.I)
    if not m:
        m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*(?:/\s*10)?\s*\.?\s*", text)
    if not m:
        return None
    try:
        v = float(m.group(1))
    except ValueError:
        return None
    return v if 0.0 <= v <= 10.0 else None


def parse_intent(text: str) -> str:
    """The one-line intent of a recycled trajectory ("" when the answer has none)."""
    m = re.search(r"Intent\s*[:：]\s*(.+)", text, re.I)
    line = m.group(1) if m else next((ln for ln in text.splitlines() if ln.strip()), "")
    return line.strip().strip('"“”').strip()[:500]


def parse_intents(text: str) -> list[str]:
    """A JSON list of intents, or one intent a line (bullets and numbers removed)."""
    try:
        obj = _json_in(text, "[", "]")
        if isinstance(obj, list):
            return [s.strip() for s in obj if isinstance(s, str) and s.strip()]
    except (ValueError, RecursionError):
        pass
    out = []
    for ln in text.splitlines():
        s = re.sub(r"^\s*(?:[-*•]|\d+[.)])\s*", "", ln).strip().strip('"“”,').strip()
        if s:
            out.append(s)
    return out


def _logsumexp(xs: Sequence[float]) -> float:
    m = max(xs)
    return m + math.log(sum(math.exp(x - m) for x in xs))


def process_logprobs(top: Sequence[tuple[str, float]]) -> tuple[float, float, str | None]:
    """(logprob "valid", logprob "invalid", problem) from a first token's top log-probabilities.

    Entries whose token, stripped and lower-cased, is the word are pooled (``valid``,
    `` valid``, ``Valid`` are the same answer); a word that is not listed gets
    :data:`LOGPROB_FLOOR`.  The softmax of the two equals the softmax of the logits."""
    pooled: dict[str, list[float]] = {w: [] for w in PROCESS_WORDS}
    for token, lp in top:
        w = str(token).strip().lower()
        if w in pooled and isinstance(lp, (int, float)) and math.isfinite(lp):
            pooled[w].append(float(lp))
    lv = _logsumexp(pooled["valid"]) if pooled["valid"] else LOGPROB_FLOOR
    li = _logsumexp(pooled["invalid"]) if pooled["invalid"] else LOGPROB_FLOOR
    missing = [w for w in PROCESS_WORDS if not pooled[w]]
    return lv, li, (f"{' and '.join(repr(w) for w in missing)} not among the top log-probabilities"
                    if missing else None)


__all__ = [
    "DEFAULT_SYSTEM",
    "LETTERS",
    "LOGPROB_FLOOR",
    "ModelImage",
    "Pixels",
    "Request",
    "history_text",
    "infer_request",
    "judge_request",
    "merge_request",
    "merge_schema",
    "mobile_use_tool",
    "model_size",
    "parse_candidate",
    "parse_groups",
    "parse_intent",
    "parse_intents",
    "parse_letter",
    "parse_score",
    "parse_status",
    "prepare_image",
    "process_logprobs",
    "rank_request",
    "rank_schema",
    "system_prompt",
]
