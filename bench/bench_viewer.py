"""The viewer: how soon the tree page of a 10,000-node tree is interactive in headless Chromium,
against the time to fold that tree (read its events and apply the reducer) as baseline.

    python bench/bench_viewer.py            # a 10,000-node tree, 3 rounds
    python bench/bench_viewer.py --quick    # a 2,000-node tree, 1 round; docs not written

"Interactive" is the page's own mark: the tree is drawn and its click handlers are attached
(``window.m2ReadyAt``, from the start of the navigation).  Then the root is clicked and the
time to its node panel is taken too.  A cold page comes from a freshly started ``m2 serve``
(nothing cached), once with the store's projection tables stale (the server must fold the
tree from its events) and once with them current (it reads the reducer's stored state);
a warm page is the same page loaded again.  The browser is warmed on the index page first.
Rounds alternate the order of baseline and page.  Figures go to the "Viewer" section of
docs/BENCHMARKS.md with this command.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from _report import command_line, write_section  # noqa: E402

from m2store import Store  # noqa: E402
from m2store.projections import refresh  # noqa: E402
from viewer.sample_trees import append_tree  # noqa: E402

TREE = "t-bench10k"


def build(store_dir: Path, iterations: int) -> int:
    with Store.open(store_dir, durable=False) as store:
        append_tree(store, TREE, iterations, seed=7, per_iteration=False)
        return len(store.fold(TREE).nodes)


def fold_seconds(store_dir: Path) -> float:
    """The baseline: read the tree's events from a snapshot of the store and fold them."""
    with Store.open(store_dir, create=False, snapshot=True) as store:
        t = time.perf_counter()
        store.fold(TREE)
        return time.perf_counter() - t


class Server:
    def __init__(self, store_dir: Path) -> None:
        env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "m2", "serve", "--store", str(store_dir), "--port", "0"],
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env, cwd=ROOT)
        self.url = self.proc.stdout.readline().strip().rstrip("/")
        if not self.url.startswith("http://127.0.0.1:"):
            self.stop()
            raise SystemExit("m2 serve did not start")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(20)


def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = "/usr/bin/chromium"
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1500,950"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)


def wait(driver, script: str, timeout: float = 120.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = driver.execute_script(f"return ({script});")
        if v:
            return v
        time.sleep(0.01)
    raise SystemExit(f"timed out waiting for {script}")


def page(driver, url: str) -> dict[str, float]:
    """Load the tree page; interactive time, drawn nodes, then the time from a click on the
    root to its node panel."""
    driver.get(url)
    ready = wait(driver, "window.m2ReadyAt") / 1000.0
    drawn = driver.execute_script("return document.querySelectorAll('g.node').length")
    t0 = driver.execute_script("return performance.now()")
    driver.find_element("css selector", 'g.node[data-node-id="0"]').click()
    panel = (wait(driver, "window.m2PanelAt") - t0) / 1000.0
    return {"ready": ready, "drawn": drawn, "panel": panel}


def expand_all(driver) -> tuple[float, int]:
    t0 = driver.execute_script("return performance.now()")
    driver.find_element("id", "expand-all").click()
    n = driver.execute_script("return document.querySelectorAll('g.node').length")
    return (driver.execute_script("return performance.now()") - t0) / 1000.0, n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=5300,
                    help="MCTS iterations of the synthetic tree (5300: ~10k nodes)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="a 2,000-node tree, one round, docs not written")
    args = ap.parse_args()
    if args.quick:
        args.iterations, args.rounds = 1100, 1
    load_before = os.getloadavg()[0]
    tmp = Path(tempfile.mkdtemp(prefix="m2-bench-viewer-"))
    stale, current = tmp / "stale", tmp / "current"
    try:
        nodes = build(stale, args.iterations)
        shutil.copytree(stale, current)
        with Store.open(current, create=False) as s:
            refresh(s)  # what any read command (m2 trees, m2 db verify) leaves behind
        driver = browser()
        figures: dict[str, list[float]] = {k: [] for k in (
            "fold", "cold_stale", "cold_current", "warm", "panel_cold", "panel_warm")}
        drawn = 0
        try:
            for rnd in range(args.rounds):
                if rnd % 2 == 0:
                    figures["fold"].append(fold_seconds(stale))
                for key, store_dir in (("cold_stale", stale), ("cold_current", current)):
                    server = Server(store_dir)
                    try:
                        driver.get(server.url + "/")  # the browser warm, the tree cold
                        cold = page(driver, f"{server.url}/trees/{TREE}")
                        figures[key].append(cold["ready"])
                        figures["panel_cold"].append(cold["panel"])
                        if key == "cold_stale":
                            warm = page(driver, f"{server.url}/trees/{TREE}")
                            figures["warm"].append(warm["ready"])
                            figures["panel_warm"].append(warm["panel"])
                            drawn = warm["drawn"]
                            if rnd == 0:
                                expand_s, expanded = expand_all(driver)
                    finally:
                        server.stop()
                if rnd % 2 == 1:
                    figures["fold"].append(fold_seconds(stale))
        finally:
            driver.quit()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    med = {k: statistics.median(v) for k, v in figures.items() if v}
    base = med["fold"]
    rows = [
        ("baseline: fold the tree (read its events + the reducer)", med["fold"], "1.00x"),
        ("page interactive, cold server, projections stale (folds)", med["cold_stale"],
         f"{med['cold_stale'] / base:.2f}x"),
        ("page interactive, cold server, projections current", med["cold_current"],
         f"{med['cold_current'] / base:.2f}x"),
        ("page interactive, warm server", med["warm"], f"{med['warm'] / base:.2f}x"),
        ("click on the root → its node panel (cold / warm)", None,
         f"{med['panel_cold']:.2f} s / {med['panel_warm']:.2f} s"),
        (f"expand all: draw every node ({expanded})", expand_s, f"{expand_s / base:.2f}x"),
    ]
    lines = ["| what | seconds | vs fold |", "| --- | --- | --- |"]
    for what, secs, ratio in rows:
        lines.append(f"| {what} | {'' if secs is None else f'{secs:.2f}'} | {ratio} |")
    worst = max(med["cold_stale"], med["cold_current"], med["warm"])
    body = "\n".join(lines) + (
        f"\n\nA synthetic tree of {nodes:,} nodes ({args.iterations} iterations, K=3, real screenshot blobs) in "
        f"headless Chromium (Debian's chromium, selenium). The page opens with {drawn} nodes drawn (breadth-first, "
        "the best and success paths open; the rest collapsed under +N), thumbnails only for the cards on screen. "
        f"Target: interactive in <= 2 s — {'met' if worst <= 2.0 else 'NOT met'} (worst case {worst:.2f} s). "
        f"Median of {args.rounds} round(s), baseline and page alternated; load average {load_before:.1f} before and "
        f"{os.getloadavg()[0]:.1f} after (other jobs on the machine slow both sides alike).\n\n"
        f"Command: `{command_line()}`\n")
    print(body)
    if not args.quick:
        write_section("Viewer", body)


if __name__ == "__main__":
    main()
