"""See the trees: a local web viewer over the store, cost accounting and plots.

Modules, by reason to change::

    snapshots   the store as a long-lived reader sees it (private snapshots, retaken as the log grows)
    tree        what the tree page shows, computed by the one reducer (records, replay frames, node details)
    cost        model calls, tokens, latency, device seconds and money, per run, tree, trajectory and image
    plots       the figures (matplotlib PNG) for ``m2 plot`` and the viewer
    app         ``m2 serve``: the Flask application (read-only, text-only rendering, 404s)
    standalone  ``m2 view``: one self-contained HTML file of a tree page

Nothing here writes to a store.  The libraries never import click; ``m2.cli.view`` is the glue.
"""
