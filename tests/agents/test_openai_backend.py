"""The OpenAI-compatible backend against a scripted /v1/chat/completions server on 127.0.0.1.

The server records every request (so the tests check what the backend sends: the image
part, the tool schema, the logprob parameters, the earlier proposals) and answers from a
script of replies, including malformed answers, HTTP errors and replies too slow to wait for.
"""

from __future__ import annotations

import base64
import io
import json
import math
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from m2agents import backends, qwen
from m2agents import openai_backend as ob
from m2core import prompts
from m2core.actions import Action, smart_resize
from m2core.agents import Candidate, Step
from m2core.environment import Observation
from miner.config import ConfigError
from tests.optional import requires

pytestmark = requires("openai", extra="openai")

W, H = 1080, 2400
MH, MW = smart_resize(H, W)  # 2408 x 1092: what the model sees


# -- the scripted server ------------------------------------------------------------------
class Reply:
    def __init__(self, content: str | None = "", *, status: int = 200, delay: float = 0.0, logprobs=None,
                 tool_calls=None, usage=(123, 7), error: str = "boom"):
        self.content, self.status, self.delay = content, status, delay
        self.logprobs, self.tool_calls, self.usage, self.error = logprobs, tool_calls, usage, error

    def body(self) -> dict:
        if self.status != 200:
            return {"error": {"message": self.error, "type": "server_error", "code": self.status}}
        msg = {"role": "assistant", "content": self.content}
        if self.tool_calls:
            msg["tool_calls"] = self.tool_calls
        choice = {"index": 0, "message": msg, "finish_reason": "stop"}
        if self.logprobs is not None:
            choice["logprobs"] = {"content": self.logprobs}
        return {"id": "cmpl-1", "object": "chat.completion", "created": 0, "model": "qwen", "choices": [choice],
                "usage": {"prompt_tokens": self.usage[0], "completion_tokens": self.usage[1],
                          "total_tokens": sum(self.usage)}}


class FakeServer:
    """A bounded chat-completions server: it answers from ``script`` and shuts itself down after
    ``lifetime_s`` even if a test forgets to."""

    def __init__(self, lifetime_s: float = 60.0):
        self.script: list[Reply] = []
        self.requests: list[dict] = []
        self.headers: list[dict] = []
        self.lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # keep pytest output clean
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                with server.lock:
                    server.requests.append(body)
                    server.headers.append({k.lower(): v for k, v in self.headers.items()})
                    reply = server.script.pop(0) if server.script else Reply(status=500, error="script exhausted")
                if self.path != "/v1/chat/completions":
                    reply = Reply(status=404, error=f"no route {self.path}")
                if reply.delay:
                    time.sleep(reply.delay)
                data = json.dumps(reply.body()).encode()
                try:
                    self.send_response(reply.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout)
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()
        self.watchdog = threading.Timer(lifetime_s, self.httpd.shutdown)
        self.watchdog.daemon = True
        self.watchdog.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def stop(self) -> None:
        self.watchdog.cancel()
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)


@pytest.fixture
def server(monkeypatch):
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    monkeypatch.setenv("no_proxy", "127.0.0.1,localhost")
    s = FakeServer()
    yield s
    s.stop()


def spec(server: FakeServer, **kw) -> dict:
    return {"backend": "openai", "base_url": server.url, "model": "qwen2.5-vl-72b", "timeout": 5.0,
            "retries": 2, "backoff_s": 0.01, **kw}


# -- observations -----------------------------------------------------------------------
def observation(color=(30, 120, 200), fmt="PNG") -> Observation:
    buf = io.BytesIO()
    Image.new("RGB", (W, H), color).save(buf, fmt)
    return Observation(W, H, (), "com.m2.maps", buf.getvalue(), "png" if fmt == "PNG" else "jpeg")


OBS = observation()


def tool(args: dict, thought: str = "The Route button starts navigation.") -> str:
    return f"Thought: {thought}\nAction: tap Route\n<tool_call>\n" + json.dumps(
        {"name": "mobile_use", "arguments": args}) + "\n</tool_call>"


def user_parts(req: dict) -> tuple[list[dict], str]:
    user = req["messages"][-1]
    images = [p for p in user["content"] if p["type"] == "image_url"]
    text = "".join(p["text"] for p in user["content"] if p["type"] == "text")
    return images, text


def decoded_image(part: dict) -> Image.Image:
    url = part["image_url"]["url"]
    head, b64 = url.split(",", 1)
    assert head in ("data:image/png;base64", "data:image/jpeg;base64")
    return Image.open(io.BytesIO(base64.b64decode(b64)))


# -- InferAgent ---------------------------------------------------------------------------
def test_propose_sends_qwen_mobile_use_request_and_maps_coordinates_back(server):
    server.script.append(Reply(tool({"action": "click", "coordinate": [546, 1204]}), usage=(4321, 42)))
    agent = ob.make_agent("infer", spec(server), seed=7)
    hist = [Step(Action(action="click", coordinate=(540, 1200)), "click 'Maps'", observation=OBS)]
    cand = agent.propose("Get a route to the airport", OBS, hist, [])

    assert cand.valid and cand.action == Action(action="click", coordinate=(540, 1200))
    assert cand.thought == "The Route button starts navigation." and cand.description == "tap Route"
    assert cand.backend == "openai:qwen2.5-vl-72b"
    assert (cand.usage.prompt_tokens, cand.usage.completion_tokens, cand.usage.calls) == (4321, 42, 1)
    assert cand.usage.latency_s > 0

    (req,) = server.requests
    assert req["model"] == "qwen2.5-vl-72b" and req["seed"] == 7
    system = req["messages"][0]
    assert system["role"] == "system"
    tools = system["content"].split("<tools>\n", 1)[1].split("\n</tools>", 1)[0]
    schema = json.loads(tools)["function"]
    assert schema["name"] == "mobile_use"
    assert set(schema["parameters"]["properties"]["action"]["enum"]) == {
        "key", "click", "long_press", "swipe", "type", "system_button", "open", "wait", "terminate"}
    assert f"The screen's resolution is {MW}x{MH}." in schema["description"]
    images, text = user_parts(req)
    assert len(images) == 1  # only the current screenshot
    assert decoded_image(images[0]).size == (MW, MH)
    assert "The user query: Get a route to the airport" in text
    # history as text, in model pixels: device (540, 1200) -> model (546, 1204)
    assert 'Task progress (You have done the following operation on the current device): Step 1: ' \
           '{"action": "click", "coordinate": [546, 1204]}' in text
    assert "already proposed" not in text
    assert agent.prompts == {n: prompts.load(n).sha256 for n in ("mobile_use_tool", "infer_system", "infer_user")}


def test_previous_proposals_are_listed_in_the_prompt(server):
    server.script.append(Reply(tool({"action": "swipe", "coordinate": [500, 1800], "coordinate2": [500, 600]})))
    agent = ob.make_agent("infer", spec(server), seed=0)
    prev = [Candidate(raw="", action=Action(action="click", coordinate=(540, 1200)), backend="b",
                      description="click 'Route'"),
            Candidate(raw="junk", action=None, backend="b", error="bad"),
            Candidate(raw="", action=Action(action="system_button", button="Back"), backend="b")]
    cand = agent.propose("Find a restaurant", OBS, [], prev)
    assert cand.action.action == "swipe"
    _, text = user_parts(server.requests[0])
    assert prompts.load("infer_previous").text.splitlines()[0] in text
    assert '1. {"action": "click", "coordinate": [546, 1204]} (click \'Route\')' in text
    assert '2. {"action": "system_button", "button": "Back"}' in text
    assert "junk" not in text


def test_jpeg_screenshots_and_small_max_pixels(server):
    server.script.append(Reply(tool({"action": "click", "coordinate": [10, 10]})))
    agent = ob.make_agent("infer", spec(server, max_pixels=400 * 28 * 28, image_format="jpeg"), seed=0)
    cand = agent.propose("x", observation(fmt="JPEG"), [], [])
    images, _ = user_parts(server.requests[0])
    size = decoded_image(images[0]).size
    mh, mw = smart_resize(H, W, max_pixels=400 * 28 * 28)
    assert size == (mw, mh) and size[0] % 28 == 0 and size[1] % 28 == 0
    assert cand.action.coordinate == (round(10 * W / mw), round(10 * H / mh))


@pytest.mark.parametrize("answer, error", [
    ('<tool_call>\n{"name": "mobile_use", "arguments": {"action": "click", "coordinate": [1, 2}\n</tool_call>',
     "not valid JSON"),
    (tool({"action": "fly", "coordinate": [1, 2]}), "unknown action type 'fly'"),
    (tool({"action": "click"}), "missing parameter 'coordinate'"),
    (tool({"action": "swipe", "coordinate": [1, 2]}), "missing parameter 'coordinate2'"),
    (tool({"action": "click", "coordinate": [5000, 10]}), "off the 1092x2408 screen"),
    ("I would tap the Route button.", "no <tool_call>"),
    ("", "empty output"),
    ('<tool_call>{"name": "computer_use", "arguments": {"action": "wait", "time": 1}}</tool_call>', "unknown tool"),
])
def test_malformed_answers_become_invalid_candidates(server, answer, error):
    server.script.append(Reply(answer))
    cand = ob.make_agent("infer", spec(server), 0).propose("x", OBS, [], [])
    assert cand.action is None and error in cand.error
    assert cand.raw == answer and cand.usage.prompt_tokens == 123


def test_server_side_tool_calls_are_parsed(server):
    call = {"id": "c1", "type": "function", "function": {
        "name": "mobile_use", "arguments": json.dumps({"action": "type", "text": "airport"})}}
    server.script.append(Reply(None, tool_calls=[call]))
    cand = ob.make_agent("infer", spec(server), 0).propose("x", OBS, [], [])
    assert cand.action == Action(action="type", text="airport")
    assert '"airport"' in cand.raw


def test_a_500_is_retried(server):
    server.script += [Reply(status=500), Reply(status=503), Reply(tool({"action": "wait", "time": 2}))]
    cand = ob.make_agent("infer", spec(server), 0).propose("x", OBS, [], [])
    assert cand.action == Action(action="wait", time=2.0)
    assert len(server.requests) == 3


def test_timeouts_are_retried_then_raise_backend_error(server):
    server.script += [Reply(tool({"action": "wait", "time": 1}), delay=1.0) for _ in range(3)]
    agent = ob.make_agent("infer", spec(server, timeout=0.2, retries=2), 0)
    with pytest.raises(ob.BackendError, match="did not answer after 3 attempts"):
        agent.propose("x", OBS, [], [])
    assert len(server.requests) == 3


def test_a_timeout_then_an_answer_succeeds(server):
    # the answer must come within the timeout: 1 s, so that a busy machine's slow reply is not a
    # second timeout (with 0.2 s it could be, and the third attempt found the script exhausted)
    server.script += [Reply("", delay=3.0), Reply(tool({"action": "system_button", "button": "Home"}))]
    cand = ob.make_agent("infer", spec(server, timeout=1.0), 0).propose("x", OBS, [], [])
    assert cand.action == Action(action="system_button", button="Home")


def test_a_client_error_is_not_retried(server):
    server.script.append(Reply(status=400, error="top_logprobs must be <= max_logprobs (20)"))
    with pytest.raises(ob.BackendError, match="HTTP 400.*max_logprobs"):
        ob.make_agent("infer", spec(server), 0).propose("x", OBS, [], [])
    assert len(server.requests) == 1


def test_connection_refused_raises_backend_error(monkeypatch):
    monkeypatch.setenv("NO_PROXY", "127.0.0.1")
    s = FakeServer()
    url = s.url
    s.stop()
    agent = ob.make_agent("infer", {"backend": "openai", "base_url": url, "model": "m", "retries": 1,
                                    "backoff_s": 0.01, "timeout": 1.0}, 0)
    with pytest.raises(ob.BackendError, match="did not answer after 2 attempts"):
        agent.propose("x", OBS, [], [])


def test_api_key_comes_from_the_named_environment_variable(server, monkeypatch):
    monkeypatch.setenv("M2_TEST_KEY", "s3cret")
    server.script.append(Reply(tool({"action": "wait", "time": 1})))
    ob.make_agent("infer", spec(server, api_key_env="M2_TEST_KEY"), 0).propose("x", OBS, [], [])
    assert server.headers[0]["authorization"] == "Bearer s3cret"


# -- JudgeAgent ---------------------------------------------------------------------------
def lp(first: str, entries: dict[str, float]) -> list[dict]:
    return [{"token": first, "logprob": entries.get(first, -0.5), "bytes": None,
             "top_logprobs": [{"token": t, "logprob": v, "bytes": None} for t, v in entries.items()]}]


def test_process_reward_is_the_softmax_of_the_served_logprobs(server):
    served = {"valid": -0.35, "invalid": -1.25, "Valid": -4.0, "The": -6.0}
    server.script.append(Reply("valid", logprobs=lp("valid", served), usage=(900, 1)))
    judge = ob.make_agent("judge", spec(server, top_logprobs=5), 0)
    hist = [Step(Action(action="click", coordinate=(540, 1200)), "click 'Route'", observation=OBS)]
    pj = judge.process("Get a route", OBS, hist)
    lv = math.log(math.exp(-0.35) + math.exp(-4.0))  # "valid" and "Valid" are the same answer
    expected = math.exp(lv) / (math.exp(lv) + math.exp(-1.25))
    assert pj.reward == pytest.approx(expected, rel=1e-12)
    assert (pj.logit_valid, pj.logit_invalid) == (pytest.approx(lv), -1.25)
    assert pj.usage.prompt_tokens == 900 and pj.raw == "valid"
    (req,) = server.requests
    assert req["logprobs"] is True and req["top_logprobs"] == 5
    assert req["max_tokens"] == 1 and req["temperature"] == 0
    images, text = user_parts(req)
    assert len(images) == 1 and decoded_image(images[0]).size == (MW, MH)
    assert '"valid" or "invalid"' in text and "Get a route" in text and "Step 1:" in text


def test_a_missing_word_counts_as_the_floor(server):
    server.script.append(Reply("invalid", logprobs=lp("invalid", {"invalid": -0.01, "in": -5.0})))
    server.script.append(Reply("Hello", logprobs=lp("Hello", {"Hello": -0.1})))
    server.script.append(Reply("valid"))  # a server that ignored logprobs
    judge = ob.make_agent("judge", spec(server), 0)
    pj = judge.process("x", OBS, [])
    assert pj.logit_valid == qwen.LOGPROB_FLOOR and pj.reward == pytest.approx(0.0, abs=1e-300)
    assert "'valid'" in pj.rationale
    for _ in range(2):
        pj = judge.process("x", OBS, [])
        assert pj.reward == 0.5 and pj.logit_valid == pj.logit_invalid == qwen.LOGPROB_FLOOR


def test_process_batch_asks_once_per_node(server):
    server.script += [Reply("valid", logprobs=lp("valid", {"valid": -0.1, "invalid": -2.4})),
                      Reply("invalid", logprobs=lp("invalid", {"valid": -3.0, "invalid": -0.05}))]
    out = ob.make_agent("judge", spec(server), 0).process_batch("x", [OBS, OBS], [[], []])
    assert [round(p.reward, 6) for p in out] == [round(1 / (1 + math.exp(-2.3)), 6),
                                                 round(1 / (1 + math.exp(2.95)), 6)]


@pytest.mark.parametrize("answer, status", [
    ("Rationale: The route is shown.\nStatus: success", "success"),
    ("Rationale: The app crashed.\nStatus: impossible_to_succeed", "failure"),
    ("Rationale: Still on the home screen.\nStatus: not_yet_succeeded", "intermediate"),
    ("failure", "failure"),
    ("I am not sure what this shows.", "intermediate"),
])
def test_outcome_statuses(server, answer, status):
    server.script.append(Reply(answer))
    out = ob.make_agent("judge", spec(server), 0).outcome("x", OBS, [])
    assert out.status == status and out.raw == answer
    _, text = user_parts(server.requests[0])
    assert "success" in text and "intermediate" in text


# -- OrchestraAgent -----------------------------------------------------------------------
CANDS = [Candidate(raw="", action=Action(action="click", coordinate=(540, 1200)), backend="a"),
         Candidate(raw="", action=Action(action="click", coordinate=(545, 1210)), backend="b"),
         Candidate(raw="", action=Action(action="system_button", button="Back"), backend="b")]


def test_merge_groups_and_structured_output(server):
    server.script.append(Reply('{"groups": [[1, 0], [2]]}'))
    orch = ob.make_agent("orchestra", spec(server, structured_output=True), 0)
    res = orch.merge("x", OBS, CANDS)
    assert res.groups == ((0, 1), (2,))
    req = server.requests[0]
    assert req["structured_outputs"]["json"]["required"] == ["groups"]
    _, text = user_parts(req)
    assert '0: {"action": "click", "coordinate": [546, 1204]}' in text
    assert '2: {"action": "system_button", "button": "Back"}' in text


@pytest.mark.parametrize("answer, groups", [
    ("no idea", ((0,), (1,), (2,))),
    ('{"groups": [[0, 0, 7], ["x"]]}', ((0,), (1,), (2,))),
    ('The groups are [[0, 2], [1]].', ((0, 2), (1,))),
    ('{"groups": [[2, 0, 1]]}', ((0, 1, 2),)),
])
def test_malformed_merges_fall_back_to_a_partition(server, answer, groups):
    server.script.append(Reply(answer))
    res = ob.make_agent("orchestra", spec(server), 0).merge("x", OBS, CANDS)
    assert res.groups == groups
    assert "structured_outputs" not in server.requests[0]


def test_choose_is_one_multiple_choice_question(server):
    server.script += [Reply("B"), Reply("Answer: (C)"), Reply("something else")]
    orch = ob.make_agent("orchestra", spec(server, structured_output=True), 0)
    assert orch.choose("x", OBS, [], CANDS).index == 1
    assert orch.choose("x", OBS, [], CANDS).index == 2
    assert orch.choose("x", OBS, [], CANDS).index == 0  # documented fallback
    req = server.requests[0]
    assert req["structured_outputs"] == {"choice": ["A", "B", "C"]}
    _, text = user_parts(req)
    assert "A. " in text and "C. " in text and "(A, B, C)" in text


def test_single_candidates_cost_no_call(server):
    orch = ob.make_agent("orchestra", spec(server), 0)
    assert orch.merge("x", OBS, CANDS[:1]).groups == ((0,),)
    assert orch.choose("x", OBS, [], CANDS[:1]).index == 0
    assert server.requests == []


# -- configuration ------------------------------------------------------------------------
@pytest.mark.parametrize("bad, message", [
    ({"base_url": "http://x/v1", "model": "m", "temprature": 0.2}, "unknown key 'temprature'"),
    ({"model": "m"}, "base_url is required"),
    ({"base_url": "http://x/v1"}, "model is required"),
    ({"base_url": "http://x/v1", "model": "m", "retries": -1}, "retries must be a non-negative integer"),
    ({"base_url": "http://x/v1", "model": "m", "image_format": "gif"}, "image_format"),
])
def test_bad_config_is_one_clear_line(bad, message):
    with pytest.raises(ConfigError, match=message) as err:
        ob.make_agent("infer", {"backend": "openai", **bad}, 0)
    assert "\n" not in str(err.value)


def test_make_agent_roles():
    base = {"backend": "openai", "base_url": "http://127.0.0.1:9/v1", "model": "m", "count": 3}
    assert isinstance(ob.make_agent("infer", base, 0), ob.OpenAIInferAgent)
    assert isinstance(ob.make_agent("orchestra", base, 0), ob.OpenAIOrchestraAgent)
    assert isinstance(ob.make_agent("judge", base, 0), ob.OpenAIJudgeAgent)
    with pytest.raises(ConfigError, match="unknown agent role"):
        ob.make_agent("critic", base, 0)
    split = backends.make_agent("judge", {**base, "process": {"backend": "openai", "base_url": "http://127.0.0.1:9/v1",
                                                        "model": "judge-7b"}}, 0)
    assert isinstance(split, backends.SplitJudgeAgent)
    assert split.outcome_agent.config.model == "m" and split.process_agent.config.model == "judge-7b"


def test_the_documented_paper_config_builds_its_agents():
    import tomllib
    from pathlib import Path

    cfg = tomllib.loads((Path(__file__).parents[2] / "docs/examples/paper.toml").read_text())
    assert cfg["environment"] == {"kind": "adb", "serial": "emulator-5554"}
    infer = [ob.make_agent("infer", s, 0) for s in cfg["agents"]["infer"]]
    assert [s["count"] for s in cfg["agents"]["infer"]] == [1, cfg["search"]["k"] - 1]
    assert {a.config.model for a in infer} == {"m2-infer", "qwen2.5-vl-72b"}
    orch = ob.make_agent("orchestra", cfg["agents"]["orchestra"], 0)
    judge = backends.make_agent("judge", cfg["agents"]["judge"], 0)
    assert orch.config.structured_output and judge.outcome_agent.config.model == "qwen2.5-vl-72b"
    assert judge.process_agent.config.model == "m2-judge"


# -- prompts ------------------------------------------------------------------------------
def test_prompts_are_files_with_hashes_and_strict_variables():
    for name in prompts.NAMES:
        p = prompts.load(name)
        assert p.text and len(p.sha256) == 64
    p = prompts.load("process")
    assert p.variables == {"intent", "history"}
    with pytest.raises(prompts.PromptError, match="missing variable.*history"):
        p.render(intent="x")
    with pytest.raises(prompts.PromptError, match="unexpected variable.*colour"):
        p.render(intent="x", history="", colour="red")
    assert "valid" in p.render(intent="x", history="")
    with pytest.raises(prompts.PromptError, match="unknown prompt"):
        prompts.load("nope")


# -- parsers never raise --------------------------------------------------------------------
IMG = qwen.ModelImage(image=Image.new("RGB", (MW, MH)), device_size=(W, H))
texts = st.one_of(
    st.text(max_size=300),
    st.builds(lambda a, b: f"{a}<tool_call>{b}</tool_call>", st.text(max_size=40), st.text(max_size=120)),
    st.builds(lambda d: "<tool_call>\n" + json.dumps({"name": "mobile_use", "arguments": d}) + "\n</tool_call>",
              st.dictionaries(st.sampled_from(["action", "coordinate", "coordinate2", "text", "time", "button",
                                               "status", "x"]),
                              st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=8),
                                        st.lists(st.one_of(st.integers(-10, 10**7), st.floats()), max_size=3),
                                        st.sampled_from(["click", "swipe", "wait", "terminate", "Back", "success"])),
                              max_size=4)),
    st.recursive(st.one_of(st.integers(-3, 9), st.text(max_size=5), st.booleans(), st.none()),
                 lambda ch: st.lists(ch, max_size=4) | st.dictionaries(st.just("groups"), ch, max_size=1),
                 max_leaves=12).map(json.dumps),
)


@settings(max_examples=300, deadline=None)
@given(text=texts, n=st.integers(0, 30))
def test_parsers_never_raise(text, n):
    cand = qwen.parse_candidate(text, IMG, "b")
    assert cand.valid or cand.error
    if cand.valid:
        cand.action.check_on_screen(W, H)
    groups, _ = qwen.parse_groups(text, n)
    assert sorted(i for g in groups for i in g) == list(range(n))
    index, _ = qwen.parse_letter(text, n)
    assert 0 <= index < max(n, 1)
    status, _, _ = qwen.parse_status(text)
    assert status in ("success", "failure", "intermediate")
    score = qwen.parse_score(text)
    assert score is None or 0 <= score <= 10
    qwen.parse_intent(text)
    assert all(isinstance(s, str) for s in qwen.parse_intents(text))


@settings(max_examples=200, deadline=None)
@given(top=st.lists(st.tuples(st.sampled_from(["valid", " valid", "invalid", "Invalid", "x", ""]),
                              st.one_of(st.floats(allow_nan=True), st.integers(-50, 0))), max_size=6))
def test_process_logprobs_never_raise(top):
    from m2core.agents import process_reward

    lv, li, _ = qwen.process_logprobs(top)
    assert math.isfinite(lv) and math.isfinite(li)
    assert 0.0 <= process_reward(lv, li) <= 1.0
