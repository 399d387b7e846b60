"""``m2 serve``, ``m2 view``, ``m2 cost``, ``m2 plot``: seeing the trees (the ``viewer`` package)."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import click

from m2.cli._common import UserError, echo_json, format_table, store_option
from m2.cli._reading import open_for_reading
from m2store import Store
from viewer import plots
from viewer.cost import PriceTable, store_cost

_LOOPBACK = ("127.0.0.1", "localhost", "::1")
_PLOTS = ("success", "calls", "stages", "tsne")


def _prices(config_file: str | None):
    return PriceTable.load(config_file)


def _config_option(f):
    return click.option("--config", "config_file", type=click.Path(dir_okay=False), default=None,
                        help="TOML file with a [prices] table (per backend and model; see 'm2 cost --help').")(f)


def _need(extra: str, err: ModuleNotFoundError) -> UserError:
    return UserError(f"this command needs {err.name}, which is not installed; pip install 'm2[{extra}]'")


@click.command()
@store_option
@click.option("--host", default="127.0.0.1", show_default=True,
              help="Address to listen on; anything but loopback shows the store to the network.")
@click.option("--port", type=click.IntRange(0, 65535), default=8765, show_default=True, help="0: any free port.")
@_config_option
@click.option("--refresh", "refresh_s", type=click.FloatRange(0.1), default=1.0, show_default=True,
              help="Seconds between checks for new events (while m2 mine writes).")
def serve(store_dir: str, host: str, port: int, config_file: str | None, refresh_s: float) -> None:
    """A local web viewer over the store: runs and trees, the search tree with screenshots,
    each node's candidates and judgments, a replay slider, cost and plots.  Read-only: it
    reads snapshots of the store, so m2 mine can write meanwhile (the pages follow it)."""
    try:
        from viewer.app import create_app
        from viewer.app import serve as run_server
    except ModuleNotFoundError as err:
        raise _need("viewer", err) from None
    prices = _prices(config_file)
    hosts = ["127.0.0.1", "localhost", "[::1]", "::1"] if host in _LOOPBACK else (
        None if host in ("0.0.0.0", "::", "") else [host, "127.0.0.1", "localhost"])
    app = create_app(store_dir, prices=prices, hosts=hosts, refresh_s=refresh_s)

    def ready(bound: int) -> None:
        shown = f"[{host}]" if ":" in host else host
        click.echo(f"m2 viewer on http://{shown}:{bound}/ — store {store_dir}, read-only; Ctrl-C stops", err=True)
        click.echo(f"http://{shown}:{bound}/", nl=True)
        sys.stdout.flush()

    try:
        run_server(app, host, port, ready=ready)
    except OSError as err:
        raise UserError(f"cannot listen on {host}:{port}: {err.strerror or err}; pick another with --port") from None
    except KeyboardInterrupt:
        click.echo("m2: viewer stopped", err=True)


@click.command()
@click.argument("tree_id")
@click.option("--out", "out", type=click.Path(dir_okay=False), required=True, help="The HTML file to write.")
@store_option
@_config_option
def view(tree_id: str, out: str, store_dir: str, config_file: str | None) -> None:
    """Write a tree's page as one self-contained HTML file to share: screenshots embedded,
    replay included, no network access when opened."""
    try:
        from viewer.standalone import render
    except ModuleNotFoundError as err:
        raise _need("viewer", err) from None
    prices = _prices(config_file)
    target = Path(out)
    if not target.parent.is_dir():
        raise UserError(f"cannot write {target}: {target.parent} is not a directory")
    with Store.open(store_dir, create=False, snapshot=True) as store:
        html = render(store, tree_id, prices)
    fd, tmp = tempfile.mkstemp(prefix=".m2-view-", suffix=".html", dir=target.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(html)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 is for the temporary name only
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    click.echo(f"wrote {target} ({len(html.encode()) / 1e6:.1f} MB); open it in a browser", err=True)


def _money(v: float | None) -> str:
    return "-" if v is None else f"{v:.4f}"


@click.command()
@click.argument("tree_ids", nargs=-1)
@store_option
@_config_option
@click.option("--trajectories", "list_trajectories", is_flag=True, help="Also list every mined trajectory.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def cost(tree_ids: tuple[str, ...], store_dir: str, config_file: str | None, list_trajectories: bool,
         as_json: bool) -> None:
    """What mining cost: model calls, prompt and completion tokens, latency, device seconds and
    money, per run, tree, mined trajectory and image (all trees, or TREE_IDS).

    Money comes from the [prices] table of --config (per backend kind and model):

    \b
      [prices]
      currency = "USD"
      device_per_hour = 0.40
      [prices.openai."qwen2.5-vl-72b"]   # backend "openai:qwen2.5-vl-72b"
      prompt_per_mtok = 0.80
      completion_per_mtok = 0.80
      [prices."offline-infer"]           # a backend named without a colon
      per_call = 0.0

    Keys: prompt_per_mtok, completion_per_mtok, per_call, per_hour (of model latency)."""
    prices = _prices(config_file)
    with open_for_reading(store_dir) as store:
        report = store_cost(store, prices, list(tree_ids) or None)
    if as_json:
        echo_json(report.to_dict())
        return
    if not report.trees:
        click.echo("no trees yet; 'm2 mine' mines some")
        return
    s = report.summary()
    cur = s["currency"]
    click.echo(f"{s['trees']} trees, {s['trajectories']} mined trajectories, {s['images']} images: "
               f"{_money(s['money'])} {cur} in all, {_money(s['money_per_trajectory'])} per trajectory, "
               f"{_money(s['money_per_image'])} per image")
    click.echo(f"{s['calls']} model calls, {s['prompt_tokens']} prompt + {s['completion_tokens']} completion tokens, "
               f"{s['latency_s']:.1f} s model latency, {s['device_s']:.1f} device s ({s['env_steps']} steps)\n")
    cols = ["calls", "prompt tok", "completion tok", "latency s", "device s", f"money {cur}"]

    def nums(t):
        return (t.calls, t.prompt_tokens, t.completion_tokens, round(t.latency_s, 2), round(t.device_s, 2),
                _money(t.money))

    click.echo(format_table(["backend", *cols], [(k, *nums(v)) for k, v in report.by_backend().items()]))
    click.echo("")
    click.echo(format_table(["run", "trees", "succeeded", "trajectories", "images", *cols],
                            [(k, r["trees"], r["successes"], r["trajectories"], r["images"], *nums(r["total"]))
                             for k, r in report.runs().items()]))
    click.echo("")
    click.echo(format_table(["tree", "task", "variant", "trajectories", *cols, "per trajectory"],
                            [(t.tree_id, t.task_id or "-", t.variant or "-", len(t.trajectories), *nums(t.total),
                              _money(t.total.money / len(t.trajectories)) if t.trajectories else "-")
                             for t in report.trees]))
    if list_trajectories:
        click.echo("")
        click.echo(format_table(["tree", "node", "source", "images", "calls on path", f"path {cur}", f"share {cur}"],
                                [(tr.tree_id, tr.node_id, tr.source, tr.length, tr.path.calls, _money(tr.path.money),
                                  _money(tr.share)) for t in report.trees for tr in t.trajectories]))
    if s["unpriced_backends"]:
        click.echo(f"\nno price for {', '.join(s['unpriced_backends'])}: their calls count as 0; "
                   "add them to the [prices] table of --config", err=True)


@click.command()
@click.argument("names", nargs=-1, required=True, type=click.Choice([*_PLOTS, "all"]))
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=".", show_default=True,
              help="Directory for the PNG files (NAME.png).")
@store_option
def plot(names: tuple[str, ...], out_dir: str, store_dir: str) -> None:
    """Draw plots as PNG files: success (mining success by task length), calls (model calls per
    success by variant), stages (the model-in-the-loop's stages), tsne (original and recycled
    intents; loads the embedding model), or all."""
    try:
        import matplotlib  # noqa: F401 - only to say what is missing, before any work
    except ModuleNotFoundError as err:
        raise _need("viewer", err) from None
    wanted = list(_PLOTS) if "all" in names else list(dict.fromkeys(names))
    out = Path(out_dir)
    drawn, skipped = [], []
    with open_for_reading(store_dir) as store:
        gathered = {}
        for name in wanted:
            gathered[name] = plots.gather(name, store)
    for name in wanted:
        try:
            png = plots.draw(name, gathered[name])
        except plots.NoData as err:
            if "all" not in names:
                raise UserError(f"plot {name}: {err}") from None
            skipped.append(f"{name} ({err})")
            continue
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{name}.png"
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_bytes(png)
        os.replace(tmp, path)
        drawn.append(path)
        click.echo(str(path))
    for s in skipped:
        click.echo(f"m2: skipped {s}", err=True)
    if not drawn:
        raise UserError("no plot could be drawn: the store has no data for any of them yet")
