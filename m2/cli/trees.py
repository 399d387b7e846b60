"""``m2 trees``, ``m2 sql``, ``m2 replay``: reading trees out of the log."""

from __future__ import annotations

import csv
import io
import json
import sys

import click

from m2.cli._common import UserError, echo_json, format_table, rows_as_dicts, store_option
from m2.cli._reading import open_for_reading
from m2store.projections import verify
from m2store.replay import frames


@click.command()
@store_option
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def trees(store_dir: str, as_json: bool) -> None:
    """List the trees in the store."""
    with open_for_reading(store_dir) as store:
        cols, rows = store.sql(
            "SELECT tree_id, task_id, variant, outcome, success, iterations, nodes, "
            "intent, CASE WHEN error_kind IS NOT NULL THEN error_kind || ': ' || error_message END AS error "
            "FROM trees ORDER BY started_at")
    if as_json:
        echo_json(rows_as_dicts(cols, rows))
    elif rows:
        click.echo(format_table(cols, rows))
    else:
        click.echo("no trees yet; 'm2 mine' mines some")


@click.command()
@click.argument("query")
@store_option
@click.option("--json", "fmt", flag_value="json", help="Rows as a JSON list of objects.")
@click.option("--csv", "fmt", flag_value="csv", help="Rows as CSV with a header.")
def sql(query: str, store_dir: str, fmt: str | None) -> None:
    """Run any DuckDB SQL over the store (views: trees, nodes, edges, candidates,
    judgments, trajectories, events).  QUERY '-' reads the SQL from standard input."""
    if query == "-":
        query = sys.stdin.read()
    if not query.strip():
        raise UserError("empty query; pass SQL, e.g. m2 sql \"select * from trees\"")
    with open_for_reading(store_dir) as store:
        cols, rows = store.sql(query)
    if fmt == "json":
        echo_json(rows_as_dicts(cols, rows))
    elif fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(cols)
        w.writerows(rows)
        click.echo(buf.getvalue(), nl=False)
    elif cols:
        click.echo(format_table(cols, rows))


@click.command()
@click.argument("tree_id")
@store_option
@click.option("--until", "until_seq", type=int, default=None, help="Stop after the event with this seq.")
@click.option("--json", "as_json", is_flag=True, help="One JSON object per event (JSON lines).")
@click.option("--verify", "check", is_flag=True, help="Fold the stream and check invariants and projections.")
def replay(tree_id: str, store_dir: str, until_seq: int | None, as_json: bool, check: bool) -> None:
    """Rebuild a tree from the log, event by event, showing the state after each."""
    with open_for_reading(store_dir) as store:
        tid = store.resolve_tree(tree_id)
        out = sys.stdout
        for f in frames(store, tid, until_seq):
            if as_json:
                out.write(json.dumps(f.to_dict()) + "\n")
            else:
                touched = " ".join(
                    f"[{t['node']} {t['status'] or '-'} Q={t['q']:.3f} N={t['n']}]" for t in f.touched[:6])
                more = f" +{len(f.touched) - 6}" if len(f.touched) > 6 else ""
                out.write(f"{f.seq:>7} v{f.version:<5} {f.type:<20} {f.summary}\n"
                          f"{'':14}{touched}{more}  best {'→'.join(map(str, f.best_path))}\n")
        if check:
            report = verify(store, [tid])
            for p in report.problems[:50]:
                click.echo(f"problem: {p}", err=True)
            if report.problems:
                raise UserError(f"tree {tid}: {len(report.problems)} problem(s)")
            click.echo(f"verified: {report.events} events; versions contiguous, parents exist, "
                       "0 <= Q <= 1, N never decreases, projections equal the fold", err=True)
