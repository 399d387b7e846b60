"""The OpenAI-compatible backend: vLLM, SGLang or a hosted API, through the ``openai`` client.

One :class:`ClientConfig` (base URL, model, API key from an environment variable, timeout,
retries) is shared by the three agents.  Every call sends one system prompt and one user
turn with the current screenshot as a base64 data URL (:mod:`m2agents.qwen`), and
records its tokens and wall time in a :class:`~m2core.agents.Usage`.

Errors
    Timeouts, connection errors, HTTP 5xx, 408, 409 and 429 are retried ``retries`` times with
    exponential backoff (``backoff_s``, doubling, at most 30 s); then :class:`BackendError`.
    Any other HTTP error (a wrong model name, ``top_logprobs`` above the server's
    ``--max-logprobs``, a bad key) raises :class:`BackendError` at once: retrying would
    not help.  Malformed *answers* never raise (see :mod:`m2agents.qwen`).

Process reward
    ``logprobs=True, top_logprobs=k, max_tokens=1, temperature=0``; the reward is the softmax
    of the first token's "valid" / "invalid" log-probabilities, a missing one counting as
    :data:`~m2agents.qwen.LOGPROB_FLOOR`.

Concurrency
    ``max_concurrency`` (default 8) bounds the requests in flight to one server (one base URL),
    over every agent and every device of a pool; below it, requests from the threads of a
    pool go out at once (the client is thread-safe).  In one process the bound is a
    semaphore; inside a Ray actor it is the server's slots actor, so that it holds over the
    whole cluster (:mod:`m2agents.cluster_slots`: leases that a killed actor cannot keep).

Structured output (``structured_output = true``)
    merge and rank send ``extra_body={"structured_outputs": {"json": schema}}`` /
    ``{"choice": ["A", "B", ...]}`` (current vLLM).  Off by default: hosted APIs reject it.
"""

from __future__ import annotations

import json
import os
import threading
import time
import typing
from dataclasses import dataclass, fields
from typing import Any, Mapping, Sequence

from m2agents import cluster_slots, qwen
from m2core.agents import Candidate, Choice, MergeResult, Outcome, ProcessJudgment, Step, Usage
from m2core.environment import Observation
from m2core.errors import BackendError, ConfigError

_SLOTS: dict[tuple[str, int], threading.BoundedSemaphore] = {}
_SLOTS_LOCK = threading.Lock()


_MODELS_LOCK = threading.Lock()
_models_built = False


def _build_response_models() -> None:
    """Build the pydantic schemas of openai's chat-completion response models once, up front.

    The library builds them lazily on first use, and two threads doing that at once race
    (``AttributeError: ... __pydantic_core_schema__``): a pool's first concurrent answers
    would fail at random."""
    global _models_built
    with _MODELS_LOCK:
        if _models_built:
            return
        import pydantic
        from openai.types.chat import ChatCompletion

        seen: set[type] = set()
        todo: list[Any] = [ChatCompletion]
        while todo:
            t = todo.pop()
            if isinstance(t, type) and issubclass(t, pydantic.BaseModel):
                if t in seen:
                    continue
                seen.add(t)
                t.model_rebuild()
                _ = t.__pydantic_core_schema__  # forces the lazy build, here, under the lock
                todo.extend(f.annotation for f in t.model_fields.values())
            else:
                todo.extend(typing.get_args(t))
        _models_built = True


def server_slots(base_url: str, limit: int) -> threading.BoundedSemaphore:
    """The semaphore of a server in this process: every agent (of every device of a pool)
    that talks to ``base_url`` with the same ``max_concurrency`` shares it, so the server
    never has more than ``limit`` of their requests at once."""
    key = (base_url.rstrip("/"), limit)
    with _SLOTS_LOCK:
        slots = _SLOTS.get(key)
        if slots is None:
            slots = _SLOTS[key] = threading.BoundedSemaphore(limit)
        return slots


ROLES = ("infer", "orchestra", "judge")


@dataclass(frozen=True)
class ClientConfig:
    """One ``[agents.*]`` table with ``backend = "openai"``."""

    base_url: str
    model: str
    api_key_env: str = "OPENAI_API_KEY"  # the *name* of the variable; unset → "EMPTY" (vLLM)
    temperature: float = 0.0
    max_tokens: int = 512
    timeout: float = 60.0  # seconds per attempt
    retries: int = 3  # extra attempts after the first
    backoff_s: float = 1.0  # first retry delay; doubles each time
    top_logprobs: int = 20  # process model: k (vLLM caps it with --max-logprobs, default 20)
    structured_output: bool = False
    min_pixels: int = qwen.MIN_PIXELS
    max_pixels: int = qwen.MAX_PIXELS
    image_format: str = "png"  # how the resized screenshot is sent: png | jpeg
    name: str = ""  # the agent's name in events; default "openai:<model>"
    max_concurrency: int = 8  # requests in flight to this server at once, over every agent and device

    def __post_init__(self) -> None:
        if not self.base_url or not isinstance(self.base_url, str):
            raise ConfigError("backend openai: base_url is required, e.g. \"http://localhost:8000/v1\"")
        if not self.model or not isinstance(self.model, str):
            raise ConfigError("backend openai: model is required (the served model name)")
        if self.image_format not in ("png", "jpeg"):
            raise ConfigError(f"backend openai: image_format must be png or jpeg, not {self.image_format!r}")
        for key in ("timeout", "backoff_s"):
            if not isinstance(getattr(self, key), (int, float)) or getattr(self, key) < 0:
                raise ConfigError(f"backend openai: {key} must be a non-negative number")
        for key in ("max_tokens", "retries", "top_logprobs", "min_pixels", "max_pixels", "max_concurrency"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ConfigError(f"backend openai: {key} must be a non-negative integer")
        if self.top_logprobs < 1 or self.max_tokens < 1 or self.max_concurrency < 1:
            raise ConfigError("backend openai: top_logprobs, max_tokens and max_concurrency must be at least 1")
        if isinstance(self.temperature, bool) or not isinstance(self.temperature, (int, float)) or self.temperature < 0:
            raise ConfigError("backend openai: temperature must be a non-negative number")
        if not isinstance(self.structured_output, bool):
            raise ConfigError("backend openai: structured_output must be true or false")

    @property
    def pixels(self) -> qwen.Pixels:
        """The screenshot's pixel bounds for the model (min_pixels, max_pixels)."""
        return qwen.Pixels(self.min_pixels, self.max_pixels)

    @property
    def agent_name(self) -> str:
        """The agent's name: ``name``, else ``openai:`` and the model."""
        return self.name or f"openai:{self.model}"


KEYS = tuple(f.name for f in fields(ClientConfig))


class Client:
    """The ``openai`` client with m2's retry policy (the library's own retries are off)."""

    def __init__(self, config: ClientConfig, seed: int = 0):
        import openai

        self.config = config
        self.seed = seed
        self._openai = openai
        _build_response_models()
        self._client = openai.OpenAI(base_url=config.base_url, api_key=os.environ.get(config.api_key_env) or "EMPTY",
                                     timeout=config.timeout, max_retries=0)
        # the bound holds per server: over this process's threads, or over a Ray cluster's actors
        self._slots = (cluster_slots.cluster_slots(config.base_url, config.max_concurrency)
                       if cluster_slots.in_ray_actor() else server_slots(config.base_url, config.max_concurrency))

    def _retryable(self, err: Exception) -> bool:
        o = self._openai
        if isinstance(err, (o.APITimeoutError, o.APIConnectionError)):
            return True
        if isinstance(err, o.APIStatusError):
            return err.status_code >= 500 or err.status_code in (408, 409, 429)
        return False

    def chat(self, request: qwen.Request, **params: Any) -> tuple[Any, Usage]:
        """One chat completion with retries; returns (response, usage)."""
        cfg = self.config
        body = {"model": cfg.model, "messages": request.openai_messages(cfg.image_format),
                "temperature": cfg.temperature, "max_tokens": cfg.max_tokens, "seed": self.seed, **params}
        start = time.perf_counter()
        delay = cfg.backoff_s
        attempt = 0
        while True:
            attempt += 1
            try:
                with self._slots:  # at most max_concurrency requests in flight to this server
                    resp = self._client.chat.completions.create(**body)
                break
            except self._openai.OpenAIError as err:
                if not self._retryable(err):
                    raise BackendError(f"model server {cfg.base_url} refused the request for {cfg.model!r}: "
                                       f"{_describe(err)}") from None
                if attempt > cfg.retries:
                    raise BackendError(f"model server {cfg.base_url} did not answer after {attempt} attempts "
                                       f"({_describe(err)}); check that it is running and serves {cfg.model!r}, "
                                       "or raise timeout/retries") from None
                time.sleep(min(delay, 30.0))
                delay *= 2
        latency = time.perf_counter() - start
        u = getattr(resp, "usage", None)
        usage = Usage(calls=1, prompt_tokens=int(getattr(u, "prompt_tokens", 0) or 0),
                      completion_tokens=int(getattr(u, "completion_tokens", 0) or 0), latency_s=latency)
        return resp, usage


def _describe(err: Exception) -> str:
    status = getattr(err, "status_code", None)
    msg = " ".join(str(getattr(err, "message", err) or type(err).__name__).split())[:300]
    return f"HTTP {status}: {msg}" if status else msg


def _message(resp: Any) -> Any:
    try:
        return resp.choices[0].message
    except (AttributeError, IndexError, TypeError):
        return None


def _text(resp: Any) -> str:
    m = _message(resp)
    return (getattr(m, "content", None) or "") if m is not None else ""


def _tool_call(resp: Any) -> tuple[str, Mapping[str, Any] | None]:
    """A server with a tool parser returns ``message.tool_calls``: (its text form, the call)."""
    m = _message(resp)
    calls = getattr(m, "tool_calls", None) if m is not None else None
    if not calls:
        return "", None
    fn = getattr(calls[0], "function", None)
    name, args = getattr(fn, "name", None), getattr(fn, "arguments", None)
    call = {"name": name, "arguments": args}
    body = args if isinstance(args, str) else json.dumps(args, ensure_ascii=False, default=str)
    shown = f'<tool_call>\n{{"name": {json.dumps(name)}, "arguments": {body}}}\n</tool_call>'
    return shown, call


class _Agent:
    def __init__(self, config: ClientConfig, client: Client | None = None, seed: int = 0):
        self.config = config
        self.client = client or Client(config, seed)
        self.name = config.agent_name
        self.prompts: dict[str, str] = {}  # prompt name -> sha256 of the prompts this agent used

    def _remember(self, request: qwen.Request) -> None:
        self.prompts.update(request.prompts)

    def _structured(self, spec: dict[str, Any]) -> dict[str, Any]:
        return {"extra_body": {"structured_outputs": spec}} if self.config.structured_output else {}

    def ask(self, text: str, observation: Observation | None = None, *,
            max_tokens: int | None = None) -> tuple[str, Usage]:
        """A free-form question (recycling filter, intent generation) with an optional screenshot."""
        cfg = self.config
        img = qwen.prepare_image(observation, cfg.min_pixels, cfg.max_pixels) if observation is not None else None
        resp, usage = self.client.chat(qwen.Request(system=qwen.DEFAULT_SYSTEM, text=text, image=img),
                                       max_tokens=max_tokens or cfg.max_tokens)
        return _text(resp), usage


class OpenAIInferAgent(_Agent):
    def propose(self, intent: str, observation: Observation, history: Sequence[Step],
                previous: Sequence[Candidate]) -> Candidate:
        """Ask the server for one candidate action (its text and tool call) with the screenshot."""
        req = qwen.infer_request(intent, observation, history, previous, self.config.pixels)
        self._remember(req)
        resp, usage = self.client.chat(req)
        text = _text(resp)
        shown, call = _tool_call(resp)
        raw = (text + ("\n" if text and shown else "") + shown) if call else text
        return qwen.parse_candidate(raw, req.image, self.name, usage=usage, tool_call=call)


class OpenAIOrchestraAgent(_Agent):
    def merge(self, intent: str, observation: Observation, candidates: Sequence[Candidate]) -> MergeResult:
        """Ask the server which candidates are equivalent, as JSON groups (no call for one or none)."""
        n = len(candidates)
        if n <= 1:  # nothing to merge: no call
            return MergeResult(groups=tuple((i,) for i in range(n)), usage=Usage(calls=0))
        req = qwen.merge_request(intent, observation, candidates, self.config.pixels)
        self._remember(req)
        resp, usage = self.client.chat(req, **self._structured(qwen.merge_schema(n)))
        raw = _text(resp)
        groups, _problem = qwen.parse_groups(raw, n)
        return MergeResult(groups=groups, raw=raw, usage=usage)

    def choose(self, intent: str, observation: Observation, history: Sequence[Step],
               options: Sequence[Candidate]) -> Choice:
        """Ask the server for the best option's letter, constrained to the letters (no call for one)."""
        n = len(options)
        if n <= 1:
            return Choice(index=0, usage=Usage(calls=0))
        req = qwen.rank_request(intent, observation, history, options, self.config.pixels)
        self._remember(req)
        resp, usage = self.client.chat(req, max_tokens=min(self.config.max_tokens, 16),
                                       **self._structured(qwen.rank_schema(n)))
        raw = _text(resp)
        index, _problem = qwen.parse_letter(raw, n)
        return Choice(index=index, raw=raw, usage=usage)


class OpenAIJudgeAgent(_Agent):
    def outcome(self, intent: str, observation: Observation, history: Sequence[Step]) -> Outcome:
        """Ask the server for the path's status and its reason."""
        req = qwen.judge_request("outcome", intent, observation, history, self.config.pixels)
        self._remember(req)
        resp, usage = self.client.chat(req)
        raw = _text(resp)
        status, rationale, _problem = qwen.parse_status(raw)
        return Outcome(status=status, rationale=rationale, raw=raw, usage=usage)

    def process(self, intent: str, observation: Observation, history: Sequence[Step]) -> ProcessJudgment:
        """The logits of "valid" and "invalid" from the server's top logprobs of a one-token answer."""
        req = qwen.judge_request("process", intent, observation, history, self.config.pixels)
        self._remember(req)
        resp, usage = self.client.chat(req, logprobs=True, top_logprobs=self.config.top_logprobs, max_tokens=1,
                                       temperature=0.0)
        raw = _text(resp)
        top = _first_top_logprobs(resp)
        lv, li, problem = qwen.process_logprobs(top)
        return ProcessJudgment(logit_valid=lv, logit_invalid=li, rationale=problem or "", raw=raw, usage=usage)

    def process_batch(self, intent: str, observations: Sequence[Observation],
                      histories: Sequence[Sequence[Step]]) -> list[ProcessJudgment]:
        """One request per node (the server batches concurrent requests itself)."""
        return [self.process(intent, o, h) for o, h in zip(observations, histories, strict=True)]


def _first_top_logprobs(resp: Any) -> list[tuple[str, float]]:
    try:
        content = resp.choices[0].logprobs.content
        first = content[0]
    except (AttributeError, IndexError, TypeError):
        return []
    entries = list(getattr(first, "top_logprobs", None) or [])
    out = [(getattr(e, "token", ""), getattr(e, "logprob", float("nan"))) for e in entries]
    # the sampled token itself, in case the server lists fewer alternatives than asked
    out.append((getattr(first, "token", ""), getattr(first, "logprob", float("nan"))))
    seen: dict[str, float] = {}
    for tok, lp in out:
        seen.setdefault(tok, lp)
    return list(seen.items())


_CLASSES = {"infer": OpenAIInferAgent, "orchestra": OpenAIOrchestraAgent, "judge": OpenAIJudgeAgent}


def config_from_spec(spec: Mapping[str, Any], where: str = "backend openai") -> ClientConfig:
    """The ClientConfig of an ``openai`` backend spec; ConfigError on an unknown or missing key."""
    opts = {k: v for k, v in spec.items() if k not in ("backend", "count")}
    bad = sorted(set(opts) - set(KEYS))
    if bad:
        raise ConfigError(f"{where}: unknown key {bad[0]!r}; expected one of {', '.join(KEYS)}")
    for key in ("base_url", "model"):
        if key not in opts:
            raise ConfigError(f"{where}: {key} is required")
    try:
        return ClientConfig(**opts)
    except TypeError as err:  # pragma: no cover - keys checked above
        raise ConfigError(f"{where}: {err}") from None


def make_agent(role: str, spec: Mapping[str, Any], seed: int = 0):
    """The agent for ``role`` ("infer", "orchestra" or "judge") from an ``[agents.*]`` table.

    A judge's ``process`` sub-table (the paper's process model is the trained 7B, its outcome
    model the 72B) is :mod:`m2agents.backends`' to build."""
    if role not in _CLASSES:
        raise ConfigError(f"unknown agent role {role!r}; expected one of {', '.join(ROLES)}")
    if spec.get("backend", "openai") != "openai":
        raise ConfigError(f"agents.{role}: backend {spec.get('backend')!r} is not the openai backend")
    return _CLASSES[role](config_from_spec(spec, f"agents.{role} (backend openai)"), seed=seed)


__all__ = [
    "BackendError",
    "Client",
    "ClientConfig",
    "KEYS",
    "OpenAIInferAgent",
    "OpenAIJudgeAgent",
    "OpenAIOrchestraAgent",
    "make_agent",
]
