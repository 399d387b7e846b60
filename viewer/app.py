"""``m2 serve``: a local web app over a store (Flask).

Safe by default, because everything it shows comes from untrusted sources (model outputs,
intents, texts read off real apps' screens):

* **text only**: templates autoescape, the page's script writes data with ``textContent``
  and never builds HTML from it, and a Content-Security-Policy allows only the viewer's own
  script and styles (an injected ``<script>`` or ``onerror=`` could not run even if it got
  into the markup);
* **read-only**: the store is read through private snapshots (:mod:`viewer.snapshots`);
  nothing here opens the live database file, so nothing can write to it;
* **blobs by content hash only**: ``/blobs/<sha256>`` and ``/thumbs/<sha256>`` accept 64 hex
  digits, read ``blobs/ab/<hash>`` through the store (which verifies the hash) and serve only
  images — no URL names a path;
* **404 pages, never a traceback**: unknown trees, nodes, plots and paths are 404s; any
  other failure is a one-line 500 page (the traceback goes to the server's log);
* bound to 127.0.0.1 unless told otherwise, and requests for another host name are refused
  (a web page cannot reach the viewer through DNS rebinding).
"""

from __future__ import annotations

import logging
import socket
import threading
from collections import OrderedDict
from typing import Any

import orjson
from flask import Flask, Response, abort, render_template, request
from werkzeug.exceptions import HTTPException
from werkzeug.serving import get_sockaddr, make_server, select_address_family

from m2store.errors import BlobCorrupt, BlobMissing, StoreError, UnknownTree
from viewer import cost as costs
from viewer import listing as lst
from viewer import plots
from viewer.images import image_type, thumbnail
from viewer.snapshots import LiveStore, TreeCache
from viewer.tree import node_details, state_at

log = logging.getLogger("m2.viewer")

CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; "
       "base-uri 'none'; form-action 'self'; frame-ancestors 'none'")
_THUMBS_KEPT = 4000


def _json(obj: Any, status: int = 200) -> Response:
    return Response(orjson.dumps(obj, option=orjson.OPT_NON_STR_KEYS), status=status, mimetype="application/json")


def create_app(store_dir: str, *, prices: costs.PriceTable | None = None, hosts: list[str] | None = None,
               refresh_s: float = 1.0) -> Flask:
    """The viewer's application over the store at ``store_dir`` (read through snapshots)."""
    app = Flask(__name__)
    app.config["TRUSTED_HOSTS"] = hosts
    app.json.sort_keys = False  # type: ignore[attr-defined]
    shared = _Shared(LiveStore(store_dir, min_interval=refresh_s), prices or costs.PriceTable())
    app.extensions["m2_live"] = shared.live
    _add_headers_and_errors(app)
    _add_pages(app, shared)
    _add_api(app, shared)
    _add_images(app, shared)
    _add_plots(app, shared)
    return app


class _Shared:
    """What the routes of one app share: the store's snapshots, the prices, and the values
    kept per snapshot generation."""

    def __init__(self, live: LiveStore, prices: costs.PriceTable) -> None:
        self.live = live
        self.prices = prices
        self.memo: dict[tuple, Any] = {}
        self.memo_lock = threading.Lock()

    def memoized(self, key: tuple, make):
        """Per snapshot generation: plots, costs and listings are recomputed when the log grew."""
        key = (self.live.generation, *key)
        with self.memo_lock:
            if key in self.memo:
                return self.memo[key]
        value = make()
        with self.memo_lock:
            for k in [k for k in self.memo if k[0] != self.live.generation]:
                del self.memo[k]
            self.memo[key] = value
        return value

    def tree_or_404(self, tree_id: str) -> TreeCache:
        """A tree of the current snapshot; a 404 for an unknown or ambiguous id."""
        try:
            return self.live.tree(tree_id)
        except UnknownTree:
            abort(404, description=f"no tree {tree_id!r} in this store")

    def tree_cost(self, tc: TreeCache) -> costs.TreeCost:
        """A tree's cost at the app's prices, computed once per snapshot of it."""
        return tc.memo("cost", lambda: costs.tree_cost(tc.tree_id, tc.events, self.prices, tc.state))


def _add_headers_and_errors(app: Flask) -> None:
    """The security headers of every response, and the 404/500/503 pages (JSON under ``/api/``)."""

    @app.after_request
    def headers(resp: Response) -> Response:
        resp.headers["Content-Security-Policy"] = CSP
        resp.headers["X-Content-Type-Options"] = "nosniff"
        resp.headers["Referrer-Policy"] = "no-referrer"
        resp.headers["X-Frame-Options"] = "DENY"
        resp.headers.setdefault("Cache-Control", "no-store")
        return resp

    def error_page(code: int, message: str):
        if request.path.startswith("/api/"):
            return _json({"error": message, "status": code}, code)
        try:
            return render_template("error.html", code=code, message=message), code
        except Exception:  # noqa: BLE001 - no URL adapter (a refused host name): plain text
            return Response(f"{code}: {message}\n", status=code, mimetype="text/plain")

    @app.errorhandler(HTTPException)
    def http_error(err: HTTPException):
        return error_page(err.code or 500, err.description or "")

    @app.errorhandler(Exception)
    def failure(err: Exception):
        if isinstance(err, StoreError):  # e.g. the store was moved away: say so, in one line
            message, code = str(err), 503
        else:
            log.exception("viewer error on %s", request.path)
            message, code = f"internal error ({type(err).__name__}); the server's log has the details", 500
        return error_page(code, message)


def _add_pages(app: Flask, shared: _Shared) -> None:
    """The HTML pages: the trees (``/``), a tree, the cost, the plots; and what every template is given."""
    live = shared.live

    @app.context_processor
    def common() -> dict[str, Any]:
        return {"store_path": str(live.root), "standalone": False}

    @app.get("/")
    def index():
        params = {k: request.args.get(k, "") for k in lst.FILTERS}
        with live.read() as store:
            listing = shared.memoized(("listing", tuple(sorted(params.items()))), lambda: lst.listing(store, params))
            runs = shared.memoized(("runs",), lambda: lst.runs(store))
            last_seq = store.last_seq
        return render_template("index.html", listing=listing, runs=runs, filters=lst.FILTERS, last_seq=last_seq)

    @app.get("/trees/<tree_id>")
    def tree_page(tree_id: str):
        try:
            full = live.resolve(tree_id)
        except UnknownTree:
            abort(404, description=f"no tree {tree_id!r} in this store")
        live.prefetch(full, "state", "payload")  # while the browser loads the page's script
        return render_template("tree.html", tree_id=full, intent="", data_json=None)

    @app.get("/cost")
    def cost_page():
        with live.read() as store:
            report = shared.memoized(("cost-report",), lambda: costs.store_cost(store, shared.prices))
        return render_template("cost.html", report=report, summary=report.summary(), runs=report.runs(),
                               backends=report.by_backend())

    @app.get("/plots")
    def plots_page():
        return render_template("plots.html", names=plots.NAMES)


def _add_api(app: Flask, shared: _Shared) -> None:
    """The JSON the pages read: the store's version, a tree, its version, its state at a version, a node, its cost."""
    live, prices = shared.live, shared.prices

    @app.get("/api/version")
    def version():
        with live.read() as store:
            return _json({"generation": live.generation, "last_seq": store.last_seq})

    @app.get("/api/trees/<tree_id>")
    def tree_data(tree_id: str):
        tc = shared.tree_or_404(tree_id)
        out = Response(tc.payload, mimetype="application/json")
        # the node panel, the replay and the cost come next: read them while the page draws
        threading.Thread(target=lambda: (tc.details, shared.tree_cost(tc)), daemon=True).start()
        return out

    @app.get("/api/trees/<tree_id>/version")
    def tree_version(tree_id: str):
        tc = shared.tree_or_404(tree_id)
        return _json({"version": len(tc.events), "generation": live.generation})

    @app.get("/api/trees/<tree_id>/state")
    def tree_state(tree_id: str):
        tc = shared.tree_or_404(tree_id)
        v = request.args.get("version", type=int)
        if v is None or not 1 <= v <= len(tc.events):
            abort(404, description=f"version must be between 1 and {len(tc.events)}")
        return _json(state_at(tc.tree_id, tc.events, v, columnar=True))

    @app.get("/api/trees/<tree_id>/nodes/<int:node_id>")
    def node(tree_id: str, node_id: int):
        tc = shared.tree_or_404(tree_id)
        if node_id not in tc.state.tree.nodes:
            abort(404, description=f"tree {tc.tree_id} has no node {node_id}")
        # the whole tree's index when it is there, else this node's own facts (a first click
        # on a large tree need not wait for all of them)
        d = dict((tc.details if tc.has("details") else node_details(tc.events, only=node_id)).get(node_id) or {})
        spent = shared.tree_cost(tc).by_node.get(node_id) if tc.has("cost") else \
            costs.node_tally(tc.events, node_id, prices, tc.state.tree.agents)
        d["cost"] = spent.to_dict() if spent else None
        return _json(d)

    @app.get("/api/trees/<tree_id>/cost")
    def tree_cost_data(tree_id: str):
        tc = shared.tree_or_404(tree_id)
        c = shared.tree_cost(tc)
        return _json({**c.to_dict(), **c.summary(), "currency": prices.currency,
                      "by_trajectory": [t.to_dict() for t in c.trajectories]})


def _add_images(app: Flask, shared: _Shared) -> None:
    """Screenshots by sha256 (``/blobs/``) and their thumbnails (``/thumbs/``, the latest few thousand kept)."""
    live = shared.live
    thumbs: OrderedDict[str, bytes] = OrderedDict()
    thumbs_lock = threading.Lock()

    def blob_image(digest: str) -> tuple[bytes, str]:
        with live.read() as store:
            try:
                data = store.get_blob(digest)
            except (BlobMissing, BlobCorrupt):
                abort(404, description="no such screenshot")
        mime = image_type(data)
        if mime is None:  # a UI dump or an environment snapshot: not for the browser
            abort(404, description="no such screenshot")
        return data, mime

    @app.get("/blobs/<digest>")
    def blob(digest: str):
        data, mime = blob_image(digest)
        return Response(data, mimetype=mime, headers={"Cache-Control": "max-age=31536000, immutable"})

    @app.get("/thumbs/<digest>")
    def thumb(digest: str):
        with thumbs_lock:
            small = thumbs.get(digest)
        if small is None:
            data, _ = blob_image(digest)
            small = thumbnail(data)
            with thumbs_lock:
                thumbs[digest] = small
                while len(thumbs) > _THUMBS_KEPT:
                    thumbs.popitem(last=False)
        return Response(small, mimetype="image/jpeg", headers={"Cache-Control": "max-age=31536000, immutable"})


def _add_plots(app: Flask, shared: _Shared) -> None:
    """The plots as PNG, drawn once per snapshot generation, and a JSON check that one can be drawn."""
    live = shared.live

    def plot_or_404(name: str) -> bytes:
        if name not in plots.NAMES:
            abort(404, description=f"no plot {name!r}; there are: {', '.join(plots.NAMES)}")

        def draw() -> bytes | str:
            try:
                with live.read() as store:  # read under the lock, draw outside it (t-SNE takes a while)
                    data = plots.gather(name, store)
                return plots.draw(name, data)
            except plots.NoData as err:
                return str(err)

        out = shared.memoized(("plot", name), draw)
        if isinstance(out, str):
            abort(404, description=out)
        return out

    @app.get("/plots/<name>.png")
    def plot_png(name: str):
        return Response(plot_or_404(name), mimetype="image/png")

    @app.get("/api/plots/<name>")
    def plot_check(name: str):
        plot_or_404(name)
        return _json({"plot": name, "ok": True})


def serve(app: Flask, host: str, port: int, *, ready=None) -> None:
    """Serve until interrupted (threaded; one snapshot read at a time)."""
    logging.getLogger("werkzeug").setLevel(logging.WARNING)
    # bound here, not by werkzeug: a port in use is our OSError (one line from m2 serve), not
    # werkzeug's two printed lines and exit
    family = select_address_family(host, port)
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(get_sockaddr(host, port, family))
        sock.listen(128)
        server = make_server(host, port, app, threaded=True, fd=sock.fileno())  # holds its own copy
    if ready is not None:
        ready(server.port)
    try:
        server.serve_forever()
    finally:
        server.server_close()
        app.extensions["m2_live"].close()


__all__ = ["CSP", "create_app", "serve"]
