"""Mines nothing, but writes like a miner: holds the store and appends one synthetic
iteration every PERIOD seconds (bounded), printing each acknowledged batch.
Usage: python _slow_writer.py STORE_DIR TREE_ID PERIOD [BATCHES]"""

import random
import sys
import time

from m2store import Store
from m2store.synthetic import tree_batches


def main() -> None:
    store_dir, tree_id, period = sys.argv[1], sys.argv[2], float(sys.argv[3])
    limit = int(sys.argv[4]) if len(sys.argv) > 4 else 400
    store = Store.open(store_dir)
    version = 0
    for i, batch in enumerate(tree_batches(random.Random(9), limit)):
        version = store.append(tree_id, version, batch).version
        print(f"ack {tree_id} {version}", flush=True)
        time.sleep(period)
    print("done", flush=True)


if __name__ == "__main__":
    main()
