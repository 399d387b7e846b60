"""Trees compared 'up to ids and timestamps': the events of each tree with everything a
re-run may legitimately change (tree, run and event ids, clock readings) removed.

Compared with trees mined on another machine (the golden trees), a float may also differ in
its last digits: the offline agents' scores come from float32 arithmetic (MiniLM embeddings
from torch, numpy/BLAS scorers), and each CPU runs other kernels (AVX-512, AVX2 or none; MKL's
and OpenBLAS's code paths per processor) that add in another order, so an embedding moves by
~1e-7 relative (float32's epsilon is 1.2e-7) and the logits, rewards and UCT values built from
it by up to 2e-6 (measured here under ``ATEN_CPU_CAPABILITY=default``/``avx2``,
``MKL_CBWR=COMPATIBLE``, ``OPENBLAS_CORETYPE=Prescott``/``Sandybridge``/``SkylakeX`` and
``NPY_DISABLE_CPU_FEATURES``).  :func:`tree_differences` therefore compares every decision
exactly and every float to :data:`FLOAT_REL` / :data:`FLOAT_ABS`."""

from __future__ import annotations

import math
import re

from m2store import Store

_VOLATILE = {"run_id", "latency_s", "wall_s"}

# Floats agree when math.isclose(got, expected, rel_tol=FLOAT_REL, abs_tol=FLOAT_ABS).  The
# values are of order one (rewards and UCT values in [0, 1.1], logits of a few units), so 1e-5
# is 5x the largest difference another CPU's kernels were seen to make (1.9e-6, a logit) and
# still 2,000x below the smallest margin a decision in the golden trees rests on (0.022
# between the UCT values of two children; see test_mine.test_golden_trees).
FLOAT_REL = 1e-5
FLOAT_ABS = 1e-5

# A number printed inside a text ("policy +1.80" in a process judgment's rationale) is a float
# rounded for reading: a CPU difference of 1e-7 can carry it across a rounding boundary (1.805
# prints as 1.80 or 1.81), so it may differ by one unit in its last printed digit; every other
# character of the text must be the same.
_PRINTED = re.compile(r"[-+]?\d+\.\d+")


def _strip(value):
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k not in _VOLATILE}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def canonical_trees(store: Store) -> list[list[tuple[str, dict]]]:
    """Every tree's events (type, payload) in run order, volatile fields removed."""
    rows = store.sql("SELECT stream_id FROM events WHERE type = 'tree_started' "
                     "ORDER BY CAST(payload ->> '$.run_index' AS INTEGER), seq")[1]
    return [[(e.type, _strip(e.payload)) for e in store.events(tid)] for (tid,) in rows]


def _same_float(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=FLOAT_REL, abs_tol=FLOAT_ABS)


def _same_text(a: str, b: str) -> bool:
    if a == b:
        return True
    if _PRINTED.split(a) != _PRINTED.split(b):
        return False
    for x, y in zip(_PRINTED.findall(a), _PRINTED.findall(b)):
        decimals = len(x.split(".")[1])
        if decimals != len(y.split(".")[1]) or abs(float(x) - float(y)) > 1.001 * 10.0 ** -decimals:
            return False
    return True


def _differences(got, expected, where: str, out: list[str]) -> None:
    sequences = isinstance(got, (list, tuple)) and isinstance(expected, (list, tuple))  # JSON reads tuples as lists
    if type(got) is not type(expected) and not sequences:  # an int is not a float, nor a bool an int
        out.append(f"{where}: {got!r} is not {expected!r}")
    elif isinstance(got, dict):
        if got.keys() != expected.keys():
            out.append(f"{where}: keys {sorted(got)} are not {sorted(expected)}")
        else:
            for k in got:
                _differences(got[k], expected[k], f"{where}.{k}", out)
    elif isinstance(got, (list, tuple)):
        if len(got) != len(expected):
            out.append(f"{where}: {len(got)} items, not {len(expected)}")
        else:
            for i, (g, e) in enumerate(zip(got, expected)):
                _differences(g, e, f"{where}[{i}]", out)
    elif isinstance(got, float):
        if not _same_float(got, expected):
            out.append(f"{where}: {got!r} is not {expected!r} (beyond the tolerance of another CPU's kernels)")
    elif isinstance(got, str):
        if not _same_text(got, expected):
            out.append(f"{where}: {got!r} is not {expected!r}")
    elif got != expected:
        out.append(f"{where}: {got!r} is not {expected!r}")


def tree_differences(got: list, expected: list) -> list[str]:
    """Where canonical trees differ beyond what another CPU may
    change: any difference in an event's type or order, a key, an id, a count, an action, a
    status or a text is one; a float is one only outside the tolerance above."""
    out: list[str] = []
    if len(got) != len(expected):
        return [f"{len(got)} trees, not {len(expected)}"]
    for t, (g, e) in enumerate(zip(got, expected)):
        types_g, types_e = [x[0] for x in g], [x[0] for x in e]
        if types_g != types_e:
            first = next((i for i, (a, b) in enumerate(zip(types_g, types_e)) if a != b), min(len(g), len(e)))
            out.append(f"tree {t}: the events differ from event {first} on: "
                       f"{types_g[first:first + 3]} against {types_e[first:first + 3]}")
            continue
        for i, ((kind, pg), (_, pe)) in enumerate(zip(g, e)):
            _differences(pg, pe, f"tree {t} event {i} ({kind})", out)
    return out
