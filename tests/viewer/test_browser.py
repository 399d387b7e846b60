"""The viewer in a real headless Chromium (Debian's chromium + chromedriver, driven by
selenium): m2 serve on a free loopback port, and m2 view's file opened from disk."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

from m2.cli import cli
from tests.viewer.conftest import INJECT_IMG, INJECT_SCRIPT, REPO, wait_for


def _open_tree(browser, url):
    browser.get(url)
    wait_for(browser, "document.body.dataset.ready === '1'")
    return browser.execute_script("return document.querySelectorAll('g.node').length")


def _click_node(browser, node_id):
    browser.execute_script("window.m2PanelAt = undefined")
    browser.find_element("css selector", f'g.node[data-node-id="{node_id}"]').click()
    wait_for(browser, f"document.getElementById('panel').dataset.node === '{node_id}'")


def _slide(browser, version):
    """Move the replay slider as a user's drag does (input events), and wait for the tree."""
    browser.execute_script(
        "const s = document.getElementById('slider'); s.value = arguments[0];"
        "s.dispatchEvent(new Event('input', {bubbles: true}));", version)
    wait_for(browser, f"document.getElementById('tree-page').dataset.version === '{version}'")


def _pwned(browser):
    return browser.execute_script("return [window.__m2_pwned, window.__m2_pwned_script]")


def test_tree_page_node_panel_and_replay(browser, serve, synth_session):
    """Fast tier: open a tree, click a node, move the replay slider back and forward."""
    store, ids = synth_session
    server = serve(store)
    drawn = _open_tree(browser, f"{server.url}/trees/{ids[0]}")
    assert drawn > 5
    latest = int(browser.execute_script("return document.getElementById('slider').max"))
    _click_node(browser, 0)
    panel = browser.find_element("id", "panel").text
    assert "Node #0" in panel and "Candidates proposed here" in panel
    assert browser.find_elements("css selector", "#panel .candidate")
    _slide(browser, 2)
    assert browser.execute_script("return document.querySelectorAll('g.node').length") == 1  # only the root yet
    assert "tree_started" in browser.find_element("id", "event-label").text or \
        "node_selected" in browser.find_element("id", "event-label").text
    _slide(browser, latest // 2)
    middle = browser.execute_script("return document.querySelectorAll('g.node').length")
    assert 1 < middle <= drawn
    browser.find_element("id", "latest").click()
    wait_for(browser, f"document.getElementById('tree-page').dataset.version === '{latest}'")
    assert browser.execute_script("return document.querySelectorAll('g.node').length") == drawn


@pytest.mark.slow
def test_a_mined_tree_end_to_end(browser, serve, mined_viewer, tmp_path):
    server = serve(mined_viewer)
    browser.get(server.url + "/")
    links = browser.find_elements("css selector", "a.tree-link")
    assert len(links) == 2
    won = json.loads(CliRunner().invoke(cli, ["sql", "select tree_id from trees where success order by nodes desc",
                                              "--json", "--store", str(mined_viewer)]).output)[0]["tree_id"]
    browser.find_element("css selector", f'a.tree-link[href$="{won}"]').click()
    wait_for(browser, "document.body.dataset.ready === '1'")
    nodes = browser.execute_script("return document.querySelectorAll('g.node').length")
    assert browser.find_elements("css selector", "g.node.on-success")  # the success path is marked
    assert browser.find_elements("css selector", "path.link.on-success")
    # thumbnails load for the cards on screen
    wait_for(browser, "[...document.querySelectorAll('image.thumb')].some(i => i.getAttribute('href'))")
    success = browser.execute_script("return document.querySelector('g.node.st-success').dataset.nodeId")
    _click_node(browser, success)
    wait_for(browser, "[...document.querySelectorAll('#panel img.shot-img')]"
                      ".every(i => i.complete && i.naturalWidth > 0)")
    shots = browser.execute_script("return [...document.querySelectorAll('#panel img.shot-img')]"
                                   ".map(i => i.naturalWidth)")
    assert len(shots) == 2 and min(shots) >= 540  # the full screenshots, before and after the action
    assert browser.find_elements("css selector", "#panel .overlay circle.tap")  # the tap drawn on the screen
    panel = browser.find_element("id", "panel").text
    assert "JudgeAgent" in panel and "success" in panel
    _click_node(browser, 0)
    assert len(browser.find_elements("css selector", "#panel .candidate")) == 4  # K candidates at the root
    assert "raw output" in browser.find_element("id", "panel").text
    _slide(browser, 8)
    fewer = browser.execute_script("return document.querySelectorAll('g.node').length")
    assert fewer < nodes
    assert browser.find_elements("css selector", "g.node.touched")  # what the event changed
    png = browser.get_screenshot_as_png()
    (tmp_path / "viewer.png").write_bytes(png)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and struct.unpack(">II", png[16:24])[0] >= 1000
    for page, needle in (("/cost", "By backend"), ("/plots", "Mining success by task length")):
        browser.get(server.url + page)
        assert needle in browser.find_element("tag name", "body").text


def _network_requests(browser):
    out = []
    for entry in browser.get_log("performance"):
        msg = json.loads(entry["message"])["message"]
        if msg["method"] == "Network.requestWillBeSent":
            out.append(msg["params"]["request"]["url"])
    return out


@pytest.mark.slow
def test_the_view_file_makes_no_network_request(browser, mined_viewer, tmp_path):
    tid = json.loads(CliRunner().invoke(cli, ["trees", "--json", "--store", str(mined_viewer)]).output)[0]["tree_id"]
    out = tmp_path / "tree.html"
    r = CliRunner().invoke(cli, ["view", tid, "--out", str(out), "--store", str(mined_viewer)])
    assert r.exit_code == 0, r.output
    browser.get_log("performance")  # drop what came before
    _open_tree(browser, out.as_uri())
    _click_node(browser, 1)
    wait_for(browser, "[...document.querySelectorAll('#panel img.shot-img')]"
                      ".every(i => i.complete && i.naturalWidth > 0)")
    latest = int(browser.execute_script("return document.getElementById('slider').max"))
    _slide(browser, 5)
    _slide(browser, latest)
    urls = _network_requests(browser)
    assert urls, "the performance log recorded nothing: the check would prove nothing"
    assert all(u.startswith(("file://", "data:")) for u in urls), [u for u in urls if not u.startswith("data:")]
    assert [u for u in urls if u.startswith("file://")] == [out.as_uri()]


@pytest.mark.parametrize("mode", ["serve", pytest.param("file", marks=pytest.mark.slow)])
def test_injected_html_and_script_are_shown_as_text(browser, serve, injected, tmp_path, mode):
    store, tid = injected
    if mode == "serve":
        url = f"{serve(store).url}/trees/{tid}"
    else:
        out = tmp_path / "inject.html"
        assert CliRunner().invoke(cli, ["view", tid, "--out", str(out), "--store", str(store)]).exit_code == 0
        url = out.as_uri()
    _open_tree(browser, url)
    assert INJECT_IMG in browser.find_element("id", "intent").text  # the intent, as characters
    _click_node(browser, 0)
    panel = browser.find_element("id", "panel").text
    assert INJECT_IMG in panel and INJECT_SCRIPT in panel  # raw outputs and thoughts, as characters
    judged = browser.execute_script(
        "return [...document.querySelectorAll('g.node.st-intermediate, g.node.st-success, g.node.st-failure')]"
        ".map(g => g.dataset.nodeId).filter(id => id !== '0')")
    _click_node(browser, judged[0])
    assert "the screen reads " + INJECT_IMG in browser.find_element("id", "panel").text
    time.sleep(0.3)  # an injected onerror would have fired by now
    assert _pwned(browser) == [None, None]
    assert not browser.find_elements("css selector", "#panel img:not(.shot-img), svg image:not(.thumb)")


@pytest.mark.slow
def test_the_page_follows_a_store_being_written(browser, serve, tmp_path):
    """A writer holds the store and appends while the tree page is open: the page shows more."""
    from tests.viewer.conftest import synthetic_store

    store, _ = synthetic_store(tmp_path / "store", trees=1, iterations=5)
    writer = subprocess.Popen([sys.executable, str(REPO / "tests/viewer/_slow_writer.py"), str(store), "t-live", "0.2"],
                              stdout=subprocess.PIPE, text=True, cwd=REPO, env={"PYTHONPATH": str(REPO), "PATH": ""})
    try:
        assert writer.stdout.readline().startswith("ack")  # it holds the lock and has committed
        server = serve(store)
        _open_tree(browser, f"{server.url}/trees/t-live")
        first = int(browser.execute_script("return document.getElementById('tree-page').dataset.version"))
        nodes = browser.execute_script("return document.querySelectorAll('g.node').length")
        wait_for(browser, f"Number(document.getElementById('tree-page').dataset.version) > {first}", timeout=60)
        wait_for(browser, f"document.querySelectorAll('g.node').length > {nodes}", timeout=60)
        assert writer.poll() is None  # still writing: the viewer never stood in its way
    finally:
        writer.kill()
        writer.wait(10)
