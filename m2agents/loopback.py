"""A loopback OpenAI-compatible model server for benchmarks and tests of concurrency.

It speaks the real ``/v1/chat/completions`` protocol the OpenAI backend uses and answers
every role of the miner after a set latency, as a served model would.  It counts requests
and the most it had in flight at once (what ``max_concurrency`` bounds).  Listens on
127.0.0.1 only; it stops by itself after ``lifetime_s``.  :class:`LoopbackModelServer` runs
in the caller's process (threads); :class:`LoopbackProcess` in a process of its own, as a
model server would, so that a benchmark's figures hold none of its work.

What it answers
    Given the tasks being mined (``tasks``), the **simulated agents'** answers
    (:mod:`m2agents.simulated`): the server reads the request as a model would — the
    intent, the history text ("Step 1: {...}; ") and the candidates or options, all in the
    pixels of the screenshot it is sent — maps the actions back to device pixels, finds the
    node they lead to on a virtual phone of its own reset to the task of that intent (the
    oracle, replayed), and answers with what the simulated agent of that role says there:
    a ``mobile_use`` tool call, merge groups, a letter, a status, the first token's
    log-probabilities.  The merge question carries no history; the server knows its screen
    by the screenshot's sha256, seen with a history in the same expansion's proposals.  A
    request it cannot place (an unknown intent, a screen no history led to, a path the phone
    refuses) gets the fallback answer below and is counted (``fallbacks``).

    Without tasks, every answer is the fallback: a tap somewhere on the screen (a pure
    function of the request, so a run is reproducible), a merge into singletons, the first
    option, "intermediate", and "valid" with a hash-derived log-probability.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import math
import multiprocessing
import random
import re
import sys
import threading
import time
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Callable, Iterable

from environments.phone import VirtualPhone
from m2agents import qwen, simulated
from m2core import actions as acts
from m2core.agents import Candidate, Step
from m2core.environment import Observation, Task

_MERGE = "Candidate actions proposed for this screen"
_RANK = "which one of the following actions"
_OUTCOME = "Decide the status of the task"
_PREVIOUS = "Other agents have already proposed these actions for the current screen"
_N_CANDIDATES = re.compile(r"^\s*(\d+)[.:)]", re.M)
_PROGRESS = re.compile(r"^Task progress \([^)]*\): (.*)$", re.M)
_STEP = re.compile(r"Step (\d+): ")
_JSON = json.JSONDecoder()


def fallback(body: dict[str, Any]) -> str:
    """The answer (message content) of a request the server cannot place."""
    text = _user_text(body)
    digest = hashlib.sha256(text.encode()).digest()
    if body.get("logprobs"):
        return "valid"
    if _MERGE in text:
        n = max([int(m) for m in _N_CANDIDATES.findall(text.split(_MERGE, 1)[1])] or [1])
        return json.dumps({"groups": [[i] for i in range(n)]})
    if _RANK in text:
        return "A"
    if _OUTCOME in text:
        return "Rationale: the task is still in progress.\nStatus: intermediate"
    x, y = 100 + int.from_bytes(digest[:2], "big") % 880, 300 + int.from_bytes(digest[2:4], "big") % 1700
    return _tool_call(acts.Action(action="click", coordinate=(x, y)), "try this element")


def _fallback_logprob(body: dict[str, Any]) -> float:
    return -0.2 - hashlib.sha256(_user_text(body).encode()).digest()[0] / 255.0


def _tool_call(action: acts.Action, thought: str) -> str:
    call = json.dumps({"name": "mobile_use", "arguments": action.to_args()})
    return f"Thought: {thought}.\nAction: {action.describe()}.\n<tool_call>\n{call}\n</tool_call>"


def response(body: dict[str, Any], content: str, valid_logprob: float | None = None) -> dict[str, Any]:
    """The chat-completion response carrying ``content`` (and, for the process model, the
    first token's top log-probabilities of "valid" and "invalid")."""
    text = _user_text(body)
    choice: dict[str, Any] = {"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}
    if body.get("logprobs"):
        lv = _fallback_logprob(body) if valid_logprob is None else valid_logprob
        li = math.log1p(-math.exp(lv)) if lv < 0 else -1.6  # the two share the probability mass
        choice["logprobs"] = {"content": [{"token": content, "logprob": max(lv, li), "top_logprobs": [
            {"token": "valid", "logprob": lv}, {"token": "invalid", "logprob": li}]}]}
    return {"id": "cmpl-loopback", "object": "chat.completion", "created": 0, "model": body.get("model", ""),
            "choices": [choice], "usage": {"prompt_tokens": len(text) // 4, "completion_tokens": 16,
                                           "total_tokens": len(text) // 4 + 16}}


def answer(body: dict[str, Any]) -> dict[str, Any]:
    """The fallback chat-completion response for one request body."""
    return response(body, fallback(body))


def _user_text(body: dict[str, Any]) -> str:
    parts = []
    for msg in body.get("messages", []):
        content = msg.get("content")
        if isinstance(content, str):
            parts.append(content)
        elif isinstance(content, list):
            parts.extend(p.get("text", "") for p in content if isinstance(p, dict) and p.get("type") == "text")
    return "\n".join(parts)


def _image_url(body: dict[str, Any]) -> str | None:
    for msg in body.get("messages", []):
        content = msg.get("content")
        if isinstance(content, list):
            for p in content:
                if isinstance(p, dict) and p.get("type") == "image_url":
                    return (p.get("image_url") or {}).get("url")
    return None


@dataclass(frozen=True)
class Faults:
    """What a misbehaving model server does, at set rates (a soak test's faults).

    Each request draws once from a generator seeded with ``seed``, in the order requests
    arrive: with probability ``http_500`` it answers HTTP 500, with ``garbage`` a 200 whose
    message is no answer of any role (words, then a cut-off tool call), with ``hang`` it
    holds the request ``hang_s`` seconds (past the client's timeout) before answering 500."""

    http_500: float = 0.0
    garbage: float = 0.0
    hang: float = 0.0
    hang_s: float = 30.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("http_500", "garbage", "hang"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"fault rate {name} must lie in [0, 1], not {getattr(self, name)}")
        if self.http_500 + self.garbage + self.hang > 1.0:
            raise ValueError("the fault rates add up to more than 1")

    def drawer(self) -> Callable[[], str | None]:
        """A thread-safe draw: the fault of the next request (``http_500``, ``garbage``, ``hang``) or None."""
        rng, lock = random.Random(self.seed), threading.Lock()

        def draw() -> str | None:
            with lock:
                u = rng.random()
            for kind in ("http_500", "garbage", "hang"):
                u -= getattr(self, kind)
                if u < 0:
                    return kind
            return None

        return draw


GARBAGE = 'I think the answer is <tool_call>\n{"name": "mobile_use", "arguments": {"action": "cl'


class Unplaced(ValueError):
    """A request the simulated model cannot place on its phone (answered by the fallback)."""


class SimulatedModel:
    """The simulated agents behind the protocol, for the tasks being mined (see the module
    docstring).  ``seed``, ``width`` and ``height`` are the mining devices' (virtual phones'),
    ``agent_seed`` and ``quality`` the simulated agents'."""

    def __init__(self, tasks: Iterable[Task], *, seed: int = 0, width: int = 1080, height: int = 2400,
                 quality: simulated.Quality = simulated.Quality(), agent_seed: int = 0) -> None:
        self.tasks: dict[str, Task] = {}
        for t in tasks:
            other = self.tasks.setdefault(t.intent, t)
            if other.task_id != t.task_id:
                raise ValueError(f"two tasks share the intent {t.intent!r}: the server could not tell them apart")
        self.seed, self.device_size = seed, (width, height)
        self.spec = quality.to_dict()
        self.agent_seed = agent_seed
        self._oracles: dict[str, simulated.Oracle] = {}
        self._screens: dict[str, tuple[str, tuple[acts.Action, ...]]] = {}  # screenshot sha256 -> (intent, path)
        self._lock = threading.Lock()  # the oracles' replays are not thread-safe

    def _agent(self, role: str, oracle: simulated.Oracle) -> Any:
        spec = {k: v for k, v in self.spec.items() if k in simulated.KEYS[role]}
        return simulated.make_agent(role, spec, self.agent_seed, oracle)

    def _oracle(self, intent: str) -> simulated.Oracle:
        oracle = self._oracles.get(intent)
        if oracle is None:
            task = self.tasks.get(intent)
            if task is None:
                raise Unplaced(f"no task has the intent {intent!r}")
            phone = VirtualPhone(*self.device_size, self.seed, render=False)
            phone.reset_state(task)
            oracle = self._oracles[intent] = simulated.Oracle(phone)
        return oracle

    def answer(self, body: dict[str, Any]) -> tuple[str, float | None]:
        """(content, log-probability of "valid" or None) for one request; Unplaced if it cannot."""
        text = _user_text(body)
        url = _image_url(body) or ""
        shot = hashlib.sha256(url.encode()).hexdigest()
        model = _model_size(url)
        intent = _intent(text)
        with self._lock:
            if _MERGE in text:
                place = self._screens.get(shot)
                if place is None or place[0] != intent:
                    raise Unplaced("a merge question about a screen no history led to")
                oracle, path = self._oracle(intent), place[1]
            else:
                oracle, path = self._oracle(intent), tuple(self._device(a, model) for a in _history(text))
                self._screens[shot] = (intent, path)
            try:
                sit = oracle.at(path)
            except simulated.OracleError as err:
                raise Unplaced(str(err)) from None
            obs = Observation(*self.device_size, elements=sit.elements, foreground_app=sit.package, screenshot=b"")
            history = [Step(action=a, description="") for a in path]
            if body.get("logprobs"):
                j = self._agent("judge", oracle).process(intent, obs, history)
                return ("valid" if j.raw == "valid" else "invalid",
                        -math.log1p(math.exp(j.logit_invalid - j.logit_valid)))
            if _MERGE in text:
                cands = self._listed(text.split(_MERGE, 1)[1], r"(\d+):", model)
                groups = self._agent("orchestra", oracle).merge(intent, obs, cands).groups
                return json.dumps({"groups": [list(g) for g in groups]}), None
            if _RANK in text:
                options = self._listed(text.split(_RANK, 1)[1], r"([A-Z])\.", model)
                if not options:
                    raise Unplaced("a ranking question without options")
                pick = self._agent("orchestra", oracle).choose(intent, obs, history, options).index
                return qwen.LETTERS[pick], None
            if _OUTCOME in text:
                status = self._agent("judge", oracle).outcome(intent, obs, history).status
                return f"Rationale: the simulated judge's verdict.\nStatus: {status}", None
            previous = self._listed(text.split(_PREVIOUS, 1)[1], r"(\d+)\.", model) if _PREVIOUS in text else []
            proposal = self._agent("infer", oracle).propose(intent, obs, history, previous)
            return _tool_call(acts.to_model(proposal.action, self.device_size, model),
                              "the simulated agent's step"), None

    def _device(self, args: dict[str, Any], model: tuple[int, int]) -> acts.Action:
        try:
            a = acts.parse_action(args, screen=model)
        except (acts.ActionError, ValueError, TypeError) as err:
            raise Unplaced(f"an action the server cannot read: {err}") from None
        dw, dh = self.device_size
        a = acts.to_device(a, model, self.device_size)
        if a.coordinate is None:
            return a
        clamp = lambda p: None if p is None else (min(p[0], dw - 1), min(p[1], dh - 1))  # noqa: E731
        return acts.Action(**{**a.__dict__, "coordinate": clamp(a.coordinate), "coordinate2": clamp(a.coordinate2)})

    def _listed(self, section: str, label: str, model: tuple[int, int]) -> list[Candidate]:
        """The numbered or lettered actions of a section, as candidates in device pixels."""
        out: list[Candidate] = []
        for line in section.split("\n\n", 1)[0].strip("\n").splitlines():
            m = re.match(label + r" ", line)
            if m is None:
                continue
            rest = line[m.end():]
            if not rest.startswith("{"):  # "(not a valid action)"
                out.append(Candidate(raw=rest, action=None, backend=simulated.NAME, error="invalid"))
                continue
            try:
                args, _ = _JSON.raw_decode(rest)
            except ValueError:
                raise Unplaced(f"a candidate the server cannot read: {rest[:80]!r}") from None
            a = self._device(args, model)
            out.append(Candidate(raw=acts.format_action(a), action=a, backend=simulated.NAME))
        return out


def _intent(text: str) -> str:
    m = re.search(r"^The user (?:query|intent): (.*)$", text, re.M)
    if m is None:
        raise Unplaced("no intent in the request")
    return m.group(1).strip()


def _history(text: str) -> list[dict[str, Any]]:
    """The actions of "Step 1: {...} (label); Step 2: {...}; " in order."""
    m = _PROGRESS.search(text)
    line = m.group(1) if m else ""
    out, pos = [], 0
    while True:
        s = _STEP.search(line, pos)
        if s is None:
            return out
        try:
            args, pos = _JSON.raw_decode(line, s.end())
        except ValueError:
            raise Unplaced(f"a history step the server cannot read: {line[s.end():s.end() + 80]!r}") from None
        out.append(args)


def _model_size(url: str) -> tuple[int, int]:
    """The screenshot's size (the model's pixel space), from the data URL's image header."""
    from PIL import Image

    try:
        return Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).size
    except Exception:  # noqa: BLE001 - Pillow raises many types for bad data
        raise Unplaced("a request without a readable screenshot") from None


class _HTTPServer(ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request: Any, client_address: Any) -> None:
        """A client that went away (its timeout, a killed miner) is no error of the server's."""
        if isinstance(sys.exc_info()[1], (ConnectionError, TimeoutError)):
            return
        super().handle_error(request, client_address)


class LoopbackModelServer:
    """``with LoopbackModelServer(latency_s=1.0, model=SimulatedModel(tasks)) as server: ... server.url ...``

    Every answer takes ``latency_s`` in all (the time to compute it included).  ``requests``,
    ``max_in_flight``, ``placed`` (answers of the simulated agents) and ``fallbacks`` count
    what it served; ``unplaced`` keeps the last reason a request got the fallback."""

    def __init__(self, latency_s: float = 1.0, lifetime_s: float = 3600.0, model: SimulatedModel | None = None,
                 faults: Faults | None = None) -> None:
        self.latency_s = latency_s
        self.model = model
        self.faults = faults
        self._draw = faults.drawer() if faults is not None else (lambda: None)
        self.injected: dict[str, int] = {"http_500": 0, "garbage": 0, "hang": 0}
        self.requests = 0
        self.in_flight = 0
        self.max_in_flight = 0
        self.placed = 0
        self.fallbacks = 0
        self.unplaced = ""
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"  # keep-alive, as vLLM serves

            def log_message(self, *args: Any) -> None:
                pass

            def do_POST(self) -> None:
                t0 = time.perf_counter()
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                with server._lock:
                    server.requests += 1
                    server.in_flight += 1
                    server.max_in_flight = max(server.max_in_flight, server.in_flight)
                fault = server._draw()
                try:
                    if fault in ("http_500", "hang"):
                        status, data = 500, json.dumps({"error": {"message": f"injected fault: {fault}"}}).encode()
                    elif fault == "garbage":
                        status, data = 200, json.dumps(response(body, GARBAGE)).encode()
                    else:
                        status, data = 200, json.dumps(server._respond(body)).encode()
                except Exception as err:  # noqa: BLE001 - a bug of the server's own: say it, as a server would
                    status, data = 500, json.dumps({"error": {"message": f"{type(err).__name__}: {err}"}}).encode()
                if fault is not None:
                    with server._lock:
                        server.injected[fault] += 1
                try:
                    hold = server.faults.hang_s if fault == "hang" else server.latency_s
                    time.sleep(max(0.0, hold - (time.perf_counter() - t0)))
                finally:
                    with server._lock:
                        server.in_flight -= 1
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.httpd = _HTTPServer(("127.0.0.1", 0), Handler)
        self._thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self._thread.start()
        self._watchdog = threading.Timer(lifetime_s, self.httpd.shutdown)
        self._watchdog.daemon = True
        self._watchdog.start()

    @property
    def url(self) -> str:
        """The server's OpenAI-compatible base URL (``http://127.0.0.1:PORT/v1``)."""
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def _respond(self, body: dict[str, Any]) -> dict[str, Any]:
        if self.model is not None:
            try:
                content, valid = self.model.answer(body)
            except Unplaced as why:
                with self._lock:
                    self.fallbacks += 1
                    self.unplaced = str(why)
            else:
                with self._lock:
                    self.placed += 1
                return response(body, content, valid)
        elif body:
            with self._lock:
                self.fallbacks += 1
        return answer(body)

    def reset_counts(self) -> None:
        """Zero the request, placement, fallback and injected-fault counters; the peak in flight restarts."""
        with self._lock:
            self.requests = self.placed = self.fallbacks = 0
            self.injected = dict.fromkeys(self.injected, 0)
            self.max_in_flight = self.in_flight

    def stop(self) -> None:
        """Shut the HTTP server down and wait for its thread."""
        self._watchdog.cancel()
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=5)

    def __enter__(self) -> "LoopbackModelServer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def counts(self) -> dict[str, Any]:
        """A snapshot of the counters (requests, placed, fallbacks, in flight, injected faults)."""
        with self._lock:
            counts = {k: getattr(self, k) for k in _COUNTS}
            counts["injected"] = dict(self.injected)
            return counts


_COUNTS = ("requests", "max_in_flight", "placed", "fallbacks", "unplaced")


def _serve(conn: Any, latency_s: float, lifetime_s: float, model: Callable[[], SimulatedModel] | None,
           faults: Faults | None = None) -> None:
    """The child process of :class:`LoopbackProcess`: a server, and its counts on request."""
    with LoopbackModelServer(latency_s, lifetime_s, model() if model is not None else None, faults) as server:
        conn.send(server.url)
        while True:
            try:
                msg = conn.recv()
            except EOFError:  # the parent is gone
                return
            if msg == "stop":
                conn.send(None)
                return
            if msg == "reset":
                server.reset_counts()
            conn.send(server.counts())


class LoopbackProcess:
    """The server in a process of its own, as a model server is (its work then competes with
    nobody's threads for the interpreter): ``with LoopbackProcess(1.0, model=partial(SimulatedModel,
    tasks)) as server: ... server.url ... server.requests``.  ``model`` is what builds the
    SimulatedModel there (picklable: a class and its arguments)."""

    def __init__(self, latency_s: float = 1.0, lifetime_s: float = 3600.0,
                 model: Callable[[], SimulatedModel] | None = None, faults: Faults | None = None) -> None:
        ctx = multiprocessing.get_context("spawn")  # no fork of a process that runs threads
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, latency_s, lifetime_s, model, faults), daemon=True,
                                 name="m2-loopback-model")
        self._proc.start()
        if not self._conn.poll(120):
            self._proc.kill()
            raise RuntimeError("the loopback model server did not start within 120 s")
        self.url: str = self._conn.recv()
        self._lock = threading.Lock()

    def _ask(self, msg: str) -> Any:
        with self._lock:
            self._conn.send(msg)
            return self._conn.recv()

    def counts(self) -> dict[str, Any]:
        """The server process's counters (:meth:`LoopbackModelServer.counts`)."""
        return self._ask("counts")

    def reset_counts(self) -> None:
        """Zero the server process's counters."""
        self._ask("reset")

    def __getattr__(self, name: str) -> Any:  # requests, max_in_flight, placed, fallbacks, unplaced
        if name in _COUNTS:
            return self.counts()[name]
        raise AttributeError(name)

    def stop(self) -> None:
        """Stop the server process: ask it to stop, then kill it if it has not exited in 10 s."""
        if self._proc.is_alive():
            try:
                self._ask("stop")
            except (BrokenPipeError, EOFError):
                pass
            self._proc.join(10)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5)

    def __enter__(self) -> "LoopbackProcess":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()
