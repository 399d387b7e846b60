"""``m2 status``: the live state of a mining run, read from the log (a snapshot while mining)."""

from __future__ import annotations

import click

from m2.cli._common import echo_json, format_table, store_option
from m2store import Store
from miner.status import run_status


@click.command()
@store_option
@click.option("--run", "run_id", default=None, help="The run (default: the latest).")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def status(store_dir: str, run_id: str | None, as_json: bool) -> None:
    """Per device its tree, iterations done, iterations/s, last error and whether it is
    quarantined; the run's totals.  Works while m2 mine writes the store (it reads a snapshot)."""
    with Store.open(store_dir, create=False, snapshot_if_locked=True) as store:
        st = run_status(store, run_id, writing=store.snapshot_dir is not None)
    if as_json:
        echo_json(st.to_dict())
        return
    rows = [(d.device, d.kind, d.tree or "-", d.iterations, f"{d.iterations_per_s:.2f}",
             "yes" if d.quarantined else "no", d.last_error or "-") for d in st.devices]
    if rows:
        click.echo(format_table(["device", "kind", "tree", "iterations", "it/s", "quarantined", "last error"], rows))
    else:
        click.echo("(one device: the run was mined without a pool; m2 mine --devices N mines on several)")
    lost = sum(d.quarantined for d in st.devices)
    click.echo(f"\nrun {st.run_id} {st.state} ({st.engine or 'single device'}): {st.trees_finished + st.trees_errored}"
               f" of {st.tasks} trees done ({st.trees_errored} errored), {st.trees_started} started, {st.iterations} "
               f"iterations, {st.iterations_per_s:.2f} it/s over {st.elapsed_s:.1f} s; {len(st.devices) - lost} of "
               f"{len(st.devices)} devices in the pool")
