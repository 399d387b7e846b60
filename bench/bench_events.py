"""Typed events and one reducer per stream (issue 16), measured against an earlier revision.

    python bench/bench_events.py                    # against main's typed events and the revision before them
    python bench/bench_events.py --baseline REV     # against any revision (repeat for several)

The same measurement runs on this working tree and on the baseline revision (extracted
with ``git archive`` into a temporary directory), each in its own process, twice, order
alternated; figures are CPU seconds of that process (other jobs share the machine).

* live fold: a tree's batches folded as the miner commits them (``MiningSession.commit``);
* log fold: the same tree read back from DuckDB and folded (``m2store.reducer.fold``);
* replay: ``m2store.replay.frames`` over a 10,000-node tree;
* refresh: the projection tables brought up to 1,000 new events (median of 5).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from _report import command_line, write_section  # noqa: E402

# main with issue 16's typed reducers (f330a6e), and main before them (4552135)
BASELINES = ["f330a6e", "4552135"]
NOTE = ("The live fold (what the search pays per iteration) folds the typed events it just appended. At f330a6e a "
        "fold of events read back built each payload into its event classes, nested models included (~3.5 objects "
        "an event, about 4 µs); now it builds the event object alone over its payload (`m2store.catalog.shallow`), "
        "its nested parts read as the payload holds them (`catalog.part`), dispatched on its class as before; replay "
        "frames are named tuples. Baselines run on the same store builder, each in its own process.")

# Runs inside the measured checkout (its own m2store); prints one JSON line.
_MEASURE = r'''
import gc, json, random, statistics, sys, tempfile, time
from pathlib import Path
sys.path.insert(0, "bench")
from bench_store import build_tree
from m2store import Store
from m2store.events import RecordedEvent
from m2store import reducer
from m2store.reducer import TreeState, fold
from m2store.replay import frames
from m2store.projections import refresh
from m2store.synthetic import tree_batches

def cpu(fn):
    gc.collect()
    c = time.process_time(); out = fn(); return time.process_time() - c, out

batches = list(tree_batches(random.Random(1), 600, k=4, finish=True))
n_live = sum(len(b) for b in batches)
def live():
    t, seq = TreeState("t"), 1
    for b in batches:
        if hasattr(reducer, "commit"):
            reducer.commit(t, seq, b)
        else:  # the session's old path: dump each payload, fold the dict
            for i, ev in enumerate(b):
                reducer.apply(t, RecordedEvent(seq + i, ev.event_id, "t", t.version + 1, ev.TYPE, ev.payload()))
        seq += len(b)
live_s = statistics.median(cpu(live)[0] for _ in range(7))
d = Path(tempfile.mkdtemp())
store = Store.open(d / "s", durable=False)
n = build_tree(store, "t-big", 10_000, 3)
evs = store.events("t-big")
fold_s = statistics.median(cpu(lambda: fold(evs, "t-big"))[0] for _ in range(3))
replay_s = statistics.median(cpu(lambda: sum(1 for _ in frames(store, "t-big")))[0] for _ in range(3))
s4 = Store.open(d / "s4", durable=False)
for i in range(20):
    build_tree(s4, f"t-{i}", 500, 100 + i)
full_s, _ = cpu(lambda: refresh(s4))
inc = []
for r in range(5):
    more = []
    for b in tree_batches(random.Random(999 + r), 10**9, k=4, finish=False):
        more.extend(b)
        if len(more) >= 1000:
            break
    s4.append(f"t-new{r}", 0, more[:1000])
    inc.append(cpu(lambda: refresh(s4))[0])
print(json.dumps({"live": n_live / live_s, "fold": n / fold_s, "replay_s": replay_s, "events": n,
                  "refresh_ms": statistics.median(inc) * 1000, "rebuild_ms": full_s * 1000}))
'''


def measure(checkout: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(checkout), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", _MEASURE], cwd=checkout, env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def extract(rev: str, into: Path) -> Path:
    into.mkdir(parents=True)
    archive = into / "base.tar"
    subprocess.run(["git", "archive", "-o", str(archive), rev], cwd=ROOT, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into / "base", filter="data")
    return into / "base"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", action="append", help="a revision to compare with (repeatable) "
                    f"[{', '.join(BASELINES)}]")
    args = ap.parse_args()
    revs = args.baseline or BASELINES
    with tempfile.TemporaryDirectory() as tmp:
        where = {"now": ROOT, **{rev: extract(rev, Path(tmp) / rev) for rev in revs}}
        runs: dict[str, list[dict]] = {who: [] for who in where}
        order = list(where)
        for who in order + order[::-1]:  # each twice, the second round in the reverse order
            runs[who].append(measure(where[who]))
    med = {who: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for who, rs in runs.items()}
    whos = list(where)
    def row(label: str, key: str, fmt: str) -> str:
        return f"| {label} | " + " | ".join(format(med[w][key], fmt) for w in whos) + " |"
    lines = ["| what | now | " + " | ".join(f"`{r}`" for r in revs) + " |", "| --- |" + " ---: |" * len(whos),
             row("live fold (batches as committed), events per CPU-second", "live", ",.0f"),
             row(f"log fold ({int(med['now']['events']):,} events read back), events per CPU-second", "fold", ",.0f"),
             row("replay of a 10,000-node tree, CPU s (target <= 1 s)", "replay_s", ".2f"),
             row("projection refresh of 1,000 new events, CPU ms (target <= 50 ms)", "refresh_ms", ".1f"),
             row("projection rebuild of 20 trees, CPU ms", "rebuild_ms", ",.0f")]
    load = os.getloadavg()[0]
    body = (f"Baselines: revisions {', '.join(f'`{r}`' for r in revs)}, measured in the same run; "
            "each twice in its own process, the second round in the reverse order, medians; CPU seconds of the "
            f"measuring process (load average {load:.1f} on {os.cpu_count()} cores at the end).\n\n"
            + "\n".join(lines) + "\n\n" + NOTE + f"\n\nCommand: `{command_line()}`")
    print(body)
    write_section("Typed events, one reducer per stream (bench_events.py)", body)


if __name__ == "__main__":
    main()
