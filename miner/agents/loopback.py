"""A loopback OpenAI-compatible model server for benchmarks and tests of concurrency.

It speaks the real ``/v1/chat/completions`` protocol the OpenAI backend uses and answers
every role of the miner after a set latency, as a served model would: the InferAgent gets a
``mobile_use`` tool call (a tap somewhere on the screen, a pure function of the request,
so a run is reproducible), the OrchestraAgent a merge into singletons and the first option,
the JudgeAgent's outcome "intermediate" and the process model's first-token top
log-probabilities for "valid" / "invalid".  It counts requests and the most it had in
flight at once (what ``max_concurrency`` bounds).  Listens on 127.0.0.1 only; it stops by
itself after ``lifetime_s``.
"""

from __future__ import annotations

import hashlib
import json
import re
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

_MERGE = "Candidate actions proposed for this screen"
_RANK = "which one of the following actions"
_N_CANDIDATES = re.compile(r"^\s*(\d+)[.:)]", re.M)


def answer(body: dict[str, Any]) -> dict[str, Any]:
    """The chat-completion response for one request body."""
    text = _user_text(body)
    digest = hashlib.sha256(text.encode()).digest()
    logprobs = None
    if body.get("logprobs"):
        content = "valid"
        good = -0.2 - digest[0] / 255.0
        logprobs = {"content": [{"token": "valid", "logprob": good, "top_logprobs": [
            {"token": "valid", "logprob": good}, {"token": "invalid", "logprob": -1.6}]}]}
    elif _MERGE in text:
        n = max([int(m) for m in _N_CANDIDATES.findall(text.split(_MERGE, 1)[1])] or [1])
        content = json.dumps({"groups": [[i] for i in range(n)]})
    elif _RANK in text:
        content = "A"
    elif "Decide the status of the task" in text:
        content = "Rationale: the task is still in progress.\nStatus: intermediate"
    else:  # the InferAgent: a tap, somewhere in the middle of the screen
        x, y = 100 + int.from_bytes(digest[:2], "big") % 880, 300 + int.from_bytes(digest[2:4], "big") % 1700
        call = json.dumps({"name": "mobile_use", "arguments": {"action": "click", "coordinate": [x, y]}})
        content = f"Thought: try this element.\nAction: tap at ({x}, {y}).\n<tool_call>\n{call}\n</tool_call>"
    choice: dict[str, Any] = {"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}
    if logprobs is not None:
        choice["logprobs"] = logprobs
    return {"id": "cmpl-loopback", "object": "chat.completion", "created": 0, "model": body.get("model", ""),
            "choices": [choice], "usage": {"prompt_tokens": len(text) // 4, "completion_tokens": 16,
                                           "total_tokens": len(text) // 4 + 16}}


def _user_text(body: dict[str, Any]) -> str:
    parts = []
    for msg in body.get("messages", []):
        content = msg.get("content")
        if isinstance(content, str):
            parts.append(content)
        elif isinstance(content, list):
            parts.extend(p.get("text", "") for p in content if isinstance(p, dict) and p.get("type") == "text")
    return "\n".join(parts)


class LoopbackModelServer:
    """``with LoopbackModelServer(latency_s=1.0) as server: ... server.url ...``"""

    def __init__(self, latency_s: float = 1.0, lifetime_s: float = 3600.0) -> None:
        self.latency_s = latency_s
        self.requests = 0
        self.in_flight = 0
        self.max_in_flight = 0
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"  # keep-alive, as vLLM serves

            def log_message(self, *args: Any) -> None:
                pass

            def do_POST(self) -> None:
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                with server._lock:
                    server.requests += 1
                    server.in_flight += 1
                    server.max_in_flight = max(server.max_in_flight, server.in_flight)
                try:
                    time.sleep(server.latency_s)
                    data = json.dumps(answer(body)).encode()
                finally:
                    with server._lock:
                        server.in_flight -= 1
                try:
                    self.send_response(200)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self._thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self._thread.start()
        self._watchdog = threading.Timer(lifetime_s, self.httpd.shutdown)
        self._watchdog.daemon = True
        self._watchdog.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def reset_counts(self) -> None:
        with self._lock:
            self.requests = 0
            self.max_in_flight = self.in_flight

    def stop(self) -> None:
        self._watchdog.cancel()
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=5)

    def __enter__(self) -> "LoopbackModelServer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()
