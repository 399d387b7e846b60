"""m2 serve's application over a real store: 404s (never a traceback) for unknown ids and
path tricks, images only by content hash, no writes to the store, a store being written."""

from __future__ import annotations

import hashlib
import subprocess
import sys
import time
from pathlib import Path

import pytest

from m2store import Store
from tests.viewer.conftest import REPO
from viewer.app import create_app
from viewer.tree import records


def _fingerprint(store_dir: Path) -> dict[str, tuple]:
    out = {}
    for p in sorted(store_dir.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(store_dir))] = (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
    return out


def _client(store_dir, ids):
    app = create_app(str(store_dir), hosts=["127.0.0.1", "localhost"], refresh_s=0.1)
    with app.test_client() as c:
        c.environ_base["HTTP_HOST"] = "127.0.0.1"
        yield c, store_dir, ids
    app.extensions["m2_live"].close()


@pytest.fixture
def client(synth_session):
    """The viewer over a store the tests only read."""
    yield from _client(*synth_session)


@pytest.fixture
def own_client(synth):
    """The viewer over a store of the test's own (it may damage it)."""
    yield from _client(*synth)


def _shots(store_dir: Path, tree_id: str) -> tuple[str, str]:
    with Store.open(store_dir, create=False, snapshot=True) as s:
        root = s.fold(tree_id).nodes[0].observation
    return root["screenshot"], root["ui"]


def test_pages_and_data(client):
    c, _, ids = client
    index = c.get("/")
    assert index.status_code == 200 and ids[0].encode() in index.data
    assert c.get("/?variant=m2&length=2").status_code == 200
    assert c.get("/trees/t-synth000").status_code == 404  # a prefix of two trees names neither
    page = c.get(f"/trees/{ids[0]}")
    assert page.status_code == 200 and ids[0].encode() in page.data
    data = c.get(f"/api/trees/{ids[0]}").get_json()
    nodes = records(data["nodes"])
    with Store.open(c.application.extensions["m2_live"].root, create=False, snapshot=True) as s:
        state = s.fold(ids[0])
    assert data["tree"]["tree_id"] == ids[0] and [n["id"] for n in nodes] == sorted(state.nodes)
    assert [(n["q"], n["n"], n["status"]) for n in nodes] == [(m.q, m.n, m.status)
                                                              for _, m in sorted(state.nodes.items())]
    v = data["tree"]["version"]
    first = c.get(f"/api/trees/{ids[0]}/state?version=1").get_json()
    assert records(first["nodes"])[0]["id"] == 0 and len(first["nodes"]["id"]) == 1
    assert first["event"]["type"] == "tree_started"
    assert c.get(f"/api/trees/{ids[0]}/state?version={v}").get_json()["nodes"] == data["nodes"]
    node = c.get(f"/api/trees/{ids[0]}/nodes/0").get_json()
    assert node["proposed"] and node["cost"]["calls"] > 0
    assert c.get(f"/api/trees/{ids[0]}/cost").get_json()["total"]["calls"] > 0
    for url in ("/cost", "/plots"):
        assert c.get(url).status_code == 200, url
    r = c.get("/")
    assert "default-src 'none'" in r.headers["Content-Security-Policy"]
    assert r.headers["X-Content-Type-Options"] == "nosniff"


@pytest.mark.parametrize("url", [
    "/trees/t-nosuchtree", "/trees/%3Cscript%3E", "/api/trees/t-nosuch", "/api/trees/t-synth0000/nodes/99999",
    "/api/trees/t-synth0000/state?version=0", "/api/trees/t-synth0000/state?version=999999",
    "/api/trees/t-synth0000/state?version=abc", "/blobs/../../etc/passwd", "/blobs/..%2f..%2fm2.duckdb",
    "/blobs/%2e%2e%2f%2e%2e%2fetc%2fpasswd", "/blobs/" + "0" * 64, "/blobs/" + "g" * 64, "/blobs/m2.duckdb",
    "/thumbs/../m2.duckdb", "/thumbs/" + "a" * 63, "/static/../app.py", "/static/..%2fapp.py",
    "/static/%2e%2e/%2e%2e/m2store/store.py", "/plots/nosuch.png", "/plots/../../etc/passwd.png",
    "/trees/..%2f..%2fetc%2fpasswd", "/m2.duckdb", "/blobs", "/nothing/here",
])
def test_bad_ids_and_paths_are_404_pages_without_a_traceback(client, url):
    c, _, _ = client
    r = c.get(url)
    assert r.status_code == 404, (url, r.status_code)
    body = r.get_data(as_text=True)
    assert "Traceback" not in body and "File \"" not in body
    assert "root:" not in body and "DUCK" not in body


def test_only_screenshots_are_served_and_only_by_hash(own_client):
    c, store_dir, ids = own_client
    shot, ui = _shots(store_dir, ids[0])
    r = c.get(f"/blobs/{shot}")
    assert r.status_code == 200 and r.mimetype == "image/png" and hashlib.sha256(r.data).hexdigest() == shot
    t = c.get(f"/thumbs/{shot}")
    assert t.status_code == 200 and t.mimetype == "image/jpeg" and t.data[:3] == b"\xff\xd8\xff"
    assert c.get(f"/blobs/{ui}").status_code == 404  # a UI dump: not an image
    # a blob whose bytes no longer match its name is not served
    target = store_dir / "blobs" / shot[:2] / shot
    target.write_bytes(target.read_bytes() + b"x")
    assert c.get(f"/blobs/{shot}").status_code == 404


def test_another_host_name_is_refused(client):
    c, _, _ = client
    assert c.get("/", headers={"Host": "attacker.example"}).status_code == 400


def test_browsing_writes_nothing_to_the_store(client):
    c, store_dir, ids = client
    before = _fingerprint(store_dir)
    for tid in ids:
        data = c.get(f"/api/trees/{tid}").get_json()
        for n in records(data["nodes"])[:10]:
            c.get(f"/api/trees/{tid}/nodes/{n['id']}")
            if n["shot"]:
                c.get(f"/thumbs/{n['shot']}")
        c.get(f"/api/trees/{tid}/state?version=3")
    for url in ("/", "/cost", "/plots", "/api/plots/success", "/api/plots/stages", "/api/version"):
        c.get(url)
    assert _fingerprint(store_dir) == before


@pytest.mark.slow
def test_a_store_being_written_is_read_while_the_writer_holds_it(synth, tmp_path):
    """A writer process holds the store (DuckDB's lock) and appends; the viewer reads
    snapshots, never blocks the writer, and sees the new events."""
    store_dir, _ = synth
    writer = subprocess.Popen([sys.executable, str(REPO / "tests/viewer/_slow_writer.py"), str(store_dir), "t-11-0",
                               "0.05"], stdout=subprocess.PIPE, text=True, cwd=REPO,
                              env={"PYTHONPATH": str(REPO), "PATH": ""})
    try:
        assert writer.stdout.readline().startswith("ack")  # it holds the lock and has committed a batch
        app = create_app(str(store_dir), refresh_s=0.05)
        c = app.test_client()
        seen = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(set(seen)) < 3:
            r = c.get("/api/version")
            assert r.status_code == 200
            seen.append(r.get_json()["last_seq"])
            assert c.get("/").status_code == 200
            time.sleep(0.1)
        assert len(set(seen)) >= 3 and seen == sorted(seen), seen  # it followed the writer
        tree = c.get("/api/trees/t-11-0")
        assert tree.status_code == 200 and tree.get_json()["tree"]["version"] > 0
        assert writer.poll() is None  # still writing: the viewer never stood in its way
        app.extensions["m2_live"].close()
    finally:
        writer.kill()
        writer.wait(10)


@pytest.mark.slow
def test_live_snapshots_fold_only_the_new_events_and_agree_with_the_fold(tmp_path):
    """While a writer appends, each new snapshot continues the previous one's state; at
    every step it equals the fold of the whole log (whatever was computed before)."""
    import random

    from m2store.synthetic import tree_batches
    from viewer.snapshots import LiveStore
    from viewer.tree import tree_payload

    writer = Store.open(tmp_path / "s", durable=False)
    batches = list(tree_batches(random.Random(2), 30))
    v = writer.append("t-g", 0, batches[0]).version
    live = LiveStore(tmp_path / "s", min_interval=0)
    try:
        for i, b in enumerate(batches[1:]):
            v = writer.append("t-g", v, b).version
            tc = live.tree("t-g")
            if i % 3 == 1:
                tc.events  # sometimes the events were read before the state
            want = writer.fold("t-g")
            assert tc.version == v and tc.state.version == v
            assert tree_payload(tc.state)["nodes"] == tree_payload(want)["nodes"], f"after batch {i}"
            assert [e.version for e in tc.events] == list(range(1, v + 1))
        assert live.generation >= len(batches) - 1
    finally:
        live.close()
        writer.close()


def test_the_index_filters_with_counts_and_escapes_what_it_shows(client, injected):
    c, _, ids = client
    page = c.get("/?app=clock").get_data(as_text=True)
    assert "t-synth0001" in page and "t-synth0000" not in page
    assert "clock (1)" in page and "notes (1)" in page  # counts of the other values under the other filters
    assert "1 of 2" in page
    store, tid = injected
    app = create_app(str(store))
    html = app.test_client().get("/", headers={"Host": "127.0.0.1"}).get_data(as_text=True)
    assert "&lt;img src=x onerror=" in html and "<img src=x" not in html and "<script>window" not in html
    app.extensions["m2_live"].close()


def test_a_miner_can_start_while_the_viewer_is_open(synth):
    """The viewer holds no lock on the live file: a writer process starts and commits."""
    store_dir, _ = synth
    app = create_app(str(store_dir))
    try:
        assert app.test_client().get("/", headers={"Host": "127.0.0.1"}).status_code == 200
        done = subprocess.run([sys.executable, str(REPO / "tests/viewer/_slow_writer.py"), str(store_dir), "t-new",
                               "0", "3"], capture_output=True, text=True, cwd=REPO, env={"PYTHONPATH": str(REPO)},
                              timeout=120)
        assert done.returncode == 0 and done.stdout.splitlines()[-1] == "done", done.stderr
    finally:
        app.extensions["m2_live"].close()
