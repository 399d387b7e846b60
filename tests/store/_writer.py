"""Appends synthetic tree batches in a loop, printing each acknowledged batch.

Run by the crash tests as a subprocess and killed with SIGKILL at a random moment.
Usage: python _writer.py STORE_DIR SEED [hold]
"""

import random
import sys
import time

from m2store import Store
from m2store.synthetic import tree_batches


def batches_for(seed: int):
    """The deterministic batch sizes of each stream the writer appends (for checking)."""
    rng = random.Random(seed)
    return {f"t-{seed}-{i}": list(tree_batches(random.Random(rng.randrange(1 << 30)), 400)) for i in range(4)}


def main() -> None:
    store_dir, seed = sys.argv[1], int(sys.argv[2])
    store = Store.open(store_dir)
    if len(sys.argv) > 3 and sys.argv[3] == "hold":
        print("holding", flush=True)
        time.sleep(60)
        return
    streams = batches_for(seed)
    cursors = {sid: 0 for sid in streams}
    versions = {sid: store.stream_version(sid) for sid in streams}
    # resume where an earlier (killed) run stopped
    for sid, batches in streams.items():
        done = 0
        while cursors[sid] < len(batches) and done + len(batches[cursors[sid]]) <= versions[sid]:
            done += len(batches[cursors[sid]])
            cursors[sid] += 1
    active = [sid for sid in streams if cursors[sid] < len(streams[sid])]
    while active:
        sid = active[len(active) and (sum(cursors.values()) % len(active))]
        batch = streams[sid][cursors[sid]]
        result = store.append(sid, versions[sid], batch)
        versions[sid] = result.version
        cursors[sid] += 1
        print(f"ack {sid} {result.version}", flush=True)
        if cursors[sid] == len(streams[sid]):
            active.remove(sid)
    print("done", flush=True)


if __name__ == "__main__":
    main()
