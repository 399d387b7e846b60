"""Synthetic trees with real screenshots, for the viewer's benchmark and tests (nothing here
is used by the viewer itself).

:func:`m2store.synthetic.tree_batches` gives valid tree streams whose observations name
random hashes; :func:`with_screens` points them at a few real images put in the store, so
the page has thumbnails and screenshots to load, as it has for a mined tree.
"""

from __future__ import annotations

import io
import random

from PIL import Image, ImageDraw

from m2store import Store
from m2store import events as store_events
from m2store.synthetic import tree_batches

_PALETTE = ("#2563eb", "#16a34a", "#d97706", "#7c3aed", "#db2777", "#0891b2")


def screens(store: Store, n: int = 8, width: int = 1080, height: int = 2400) -> list[store_events.ObservationRef]:
    """``n`` distinct phone-like screenshots (a title bar and list rows) stored as blobs."""
    out = []
    for i in range(n):
        im = Image.new("RGB", (width, height), "#fafafa")
        d = ImageDraw.Draw(im)
        d.rectangle([0, 0, width, 220], fill=_PALETTE[i % len(_PALETTE)])
        for row in range(12):
            y = 300 + row * 170
            d.rectangle([60, y, width - 60, y + 130], outline="#d4d4d8", width=4)
            d.ellipse([90, y + 25, 170, y + 105], fill=_PALETTE[(i + row) % len(_PALETTE)])
        buf = io.BytesIO()
        im.save(buf, format="PNG")
        shot = store.put_blob(buf.getvalue())
        ui = store.put_blob(f"<hierarchy screen='{i}'/>".encode())
        out.append(store_events.ObservationRef(screenshot=shot, ui=ui, ui_hash=f"screen-{i}", width=width,
                                               height=height, foreground_app="com.example.synthetic"))
    return out


def with_screens(batches: list[list[store_events.Event]], refs: list[store_events.ObservationRef],
                 rng: random.Random) -> list[list[store_events.Event]]:
    """The same batches with every observation an event holds (the root's, an executed
    node's) replaced by one of ``refs``, whatever the event."""
    out = []
    for batch in batches:
        new = []
        for ev in batch:
            shown = [name for name, value in ev if isinstance(value, store_events.ObservationRef)]
            if shown:
                ev = ev.model_copy(update={name: rng.choice(refs) for name in shown})
            new.append(ev)
        out.append(new)
    return out


def append_tree(store: Store, tree_id: str, iterations: int, *, seed: int = 0, k: int = 3,
                refs: list[store_events.ObservationRef] | None = None, finish: bool = True,
                per_iteration: bool = True) -> int:
    """Append a synthetic tree with real screenshots, one transaction per iteration as the
    miner does (or all of it in one, ``per_iteration=False``, for a large tree); returns its version."""
    rng = random.Random(seed)
    refs = refs or screens(store)
    batches = with_screens(list(tree_batches(rng, iterations, k=k, finish=finish)), refs, rng)
    if not per_iteration:
        batches = [[ev for b in batches for ev in b]]
    version = 0
    for batch in batches:
        version = store.append(tree_id, version, batch).version
    return version


__all__ = ["append_tree", "screens", "with_screens"]
