"""Stores, a running ``m2 serve`` and a real headless Chromium for the viewer's tests."""

from __future__ import annotations

import os
import random
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from m2store import Store
from m2store import events as E
from m2store.synthetic import tree_batches

REPO = Path(__file__).resolve().parents[2]
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"

# what a hostile model output or screen text might hold; the page must show it as text
INJECT_IMG = '<img src=x onerror="window.__m2_pwned = 1">'
INJECT_SCRIPT = "<script>window.__m2_pwned_script = 1</script>"


def _with_task(batches, task, intent=None):
    start = batches[0][0]
    update = {"task": task}
    if intent is not None:
        update["intent"] = intent
    batches[0][0] = start.model_copy(update=update)
    return batches


def synthetic_store(path: Path, trees: int = 2, iterations: int = 25, seed: int = 0) -> tuple[Path, list[str]]:
    """Synthetic trees with real screenshot blobs (fast: no agents, no phone)."""
    from viewer.sample_trees import screens, with_screens

    ids = []
    with Store.open(path, durable=False) as store:
        refs = screens(store, n=4)
        for i in range(trees):
            rng = random.Random(seed + i)
            batches = with_screens(list(tree_batches(rng, iterations, p_success=0.15)), refs, rng)
            batches = _with_task(batches, {"task_id": f"synthetic.{i}#s{i}", "template": f"synthetic.t{i % 2}",
                                           "app": "clock" if i % 2 else "notes", "length": 2 + i % 3})
            tid = f"t-synth{i:04d}"
            v = 0
            for b in batches:
                v = store.append(tid, v, b).version
            ids.append(tid)
    return path, ids


def injected_store(path: Path) -> tuple[Path, str]:
    """One tree whose intent, descriptions, raw outputs, thoughts, errors and judge rationale
    (what a model wrote, or text read off a screen) carry HTML and script."""
    from viewer.sample_trees import screens, with_screens

    rng = random.Random(3)
    with Store.open(path, durable=False) as store:
        refs = screens(store, n=2)
        batches = with_screens(list(tree_batches(rng, 12, p_invalid=0.3)), refs, rng)
        out = []
        for b in batches:
            nb = []
            for ev in b:
                if isinstance(ev, E.CandidatesProposed):
                    ev = ev.model_copy(update={"candidates": [
                        c.model_copy(update={"raw": f"Thought: {INJECT_IMG}\n{INJECT_SCRIPT}\n{c.raw}",
                                             "thought": INJECT_IMG, "description": f"click '{INJECT_IMG}'",
                                             "error": None if c.action else f"bad {INJECT_SCRIPT}"})
                        for c in ev.candidates]})
                elif isinstance(ev, E.ChildrenCreated):
                    ev = ev.model_copy(update={"children": [
                        c.model_copy(update={"description": f"click '{INJECT_IMG}'"}) for c in ev.children]})
                elif isinstance(ev, E.NodeJudged) and ev.outcome is not None:
                    ev = ev.model_copy(update={"outcome": ev.outcome.model_copy(update={
                        "rationale": f"the screen reads {INJECT_IMG}", "raw": INJECT_SCRIPT})})
                nb.append(ev)
            out.append(nb)
        out = _with_task(out, {"task_id": "inject", "app": "notes"}, intent=f"Open {INJECT_IMG} {INJECT_SCRIPT}")
        v = 0
        for b in out:
            v = store.append("t-inject", v, b).version
    return path, "t-inject"


@pytest.fixture(scope="session")
def synth_session(tmp_path_factory):
    """The synthetic store, built once; tests that only read share it."""
    return synthetic_store(tmp_path_factory.mktemp("viewer-synth") / "store")


@pytest.fixture
def synth(synth_session, tmp_path):
    """A test's own copy of the synthetic store (it may write to it)."""
    store, ids = synth_session
    return shutil.copytree(store, tmp_path / "store"), ids


@pytest.fixture(scope="session")
def injected(tmp_path_factory):
    return injected_store(tmp_path_factory.mktemp("viewer-inject") / "store")


@pytest.fixture(scope="session")
def mined_viewer(tmp_path_factory):
    """A store mined on the virtual phone with the offline agents, then recycled."""
    from click.testing import CliRunner

    from m2.cli import cli
    from tests.mined import mine_store

    store = mine_store(tmp_path_factory.mktemp("viewer-mined") / "store", tasks=("notes.pin_note", "settings.wifi"))
    r = CliRunner().invoke(cli, ["recycle", "--all", "--store", str(store)])
    assert r.exit_code == 0, r.output
    return store


class Server:
    def __init__(self, store: Path, *extra: str) -> None:
        env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "m2", "serve", "--store", str(store), "--port", "0", "--refresh", "0.2", *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
        line = self.proc.stdout.readline().strip()
        if not line.startswith("http://127.0.0.1:"):
            self.stop()
            raise AssertionError(f"m2 serve did not start: {line!r} {self.proc.stderr.read()}")
        self.url = line.rstrip("/")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


@pytest.fixture
def serve():
    started = []

    def start(store: Path, *extra: str) -> Server:
        s = Server(store, *extra)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()


def _browser_missing() -> str | None:
    if not (shutil.which(CHROMIUM) and shutil.which(CHROMEDRIVER)):
        return "Debian's chromium and chromium-driver are not installed (.ci/install installs them as root)"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install 'm2[test]')"
    return None


@pytest.fixture(scope="session")
def browser():
    """A real headless Chromium, driven by selenium; its performance log records network events."""
    reason = _browser_missing()
    if reason:
        pytest.skip(reason)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1500,950",
              "--disable-background-networking", "--no-first-run"):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"performance": "ALL", "browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(60)
    yield driver
    driver.quit()


def wait_for(driver, script: str, timeout: float = 30.0):
    """Poll a JavaScript expression until it is truthy; return its value."""
    end = time.monotonic() + timeout
    while True:
        v = driver.execute_script(f"return ({script});")
        if v:
            return v
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {script}")
        time.sleep(0.05)
