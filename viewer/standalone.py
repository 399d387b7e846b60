"""``m2 view TREE --out tree.html``: the tree page as one self-contained file to share.

Everything is inside the file: the viewer's script and styles, the vendored d3, the tree as
the reducer folded it, one frame per event for the replay slider (the records of the nodes
each event changed, computed by the reducer), the node details, and every screenshot as a
``data:`` URI.  Its Content-Security-Policy allows nothing to be fetched (``default-src
'none'``, images only from ``data:``) and only its own two scripts to run (by their sha256),
so neither a network request nor an injected script can happen when it is opened.
"""

from __future__ import annotations

import base64
import hashlib
from importlib import resources
from typing import Any

import orjson
from jinja2 import Environment, PackageLoader, select_autoescape

from m2store import Store
from m2store.errors import BlobCorrupt, BlobMissing
from recycler import events as recycling
from viewer import cost as costs
from viewer.images import image_type, thumbnail
from viewer.tree import frames, node_details, tree_payload

_ENV = Environment(loader=PackageLoader("viewer", "templates"), autoescape=select_autoescape(["html"]))


def _static(name: str) -> str:
    return resources.files("viewer").joinpath("static", name).read_text(encoding="utf-8")


def _csp_hash(text: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode("utf-8")).digest()).decode() + "'"


def _data_uri(data: bytes, mime: str) -> str:
    return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")


def script_json(obj: Any) -> str:
    """JSON that can sit inside a ``<script type="application/json">`` element: no ``<``,
    ``>`` or ``&`` (so no ``</script>`` or ``<!--`` can end or change it)."""
    text = orjson.dumps(obj, option=orjson.OPT_NON_STR_KEYS).decode("utf-8")
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def tree_data(store: Store, tree_id: str, prices: costs.PriceTable) -> dict[str, Any]:
    """What the page needs, all of it (the file has no server to ask)."""
    tree_id = store.resolve_tree(tree_id)
    events = store.events(tree_id)
    final = tree_payload(recycling.fold(events, tree_id), events[-1] if events else None)
    spent = costs.tree_cost(tree_id, events, prices)
    final["cost"] = spent.summary()
    details = node_details(events)
    for nid, d in details.items():
        t = spent.by_node.get(nid)
        d["cost"] = t.to_dict() if t else None
    images: dict[str, dict[str, str]] = {}
    for rec in final["nodes"]:
        h = rec["shot"]
        if not h or h in images:
            continue
        try:
            blob = store.get_blob(h)
        except (BlobMissing, BlobCorrupt):
            continue  # the page says "no screenshot"
        mime = image_type(blob)
        if mime:
            images[h] = {"thumb": _data_uri(thumbnail(blob), "image/jpeg"), "full": _data_uri(blob, mime)}
    return {"final": final, "frames": frames(tree_id, events), "details": details, "images": images}


def render(store: Store, tree_id: str, prices: costs.PriceTable | None = None) -> str:
    """The tree page of ``tree_id`` as one HTML document."""
    data = tree_data(store, tree_id, prices or costs.PriceTable())
    css, d3_js, viewer_js = _static("viewer.css"), _static("vendor/d3.min.js"), _static("viewer.js")
    csp = (f"default-src 'none'; script-src {_csp_hash(d3_js)} {_csp_hash(viewer_js)}; "
           f"style-src {_csp_hash(css)}; img-src data:; base-uri 'none'; form-action 'none'")
    return _ENV.get_template("tree.html").render(
        standalone=True, csp=csp, css=css, d3_js=d3_js, viewer_js=viewer_js, data_json=script_json(data),
        tree_id=data["final"]["tree"]["tree_id"], intent=data["final"]["tree"]["intent"])


__all__ = ["render", "script_json", "tree_data"]
