"""``m2 db migrate|info|verify``."""

from __future__ import annotations

import click

from m2.cli._common import UserError, echo_json, store_option
from m2.cli._reading import open_for_reading
from m2store import BlobCorrupt, BlobMissing, Store
from m2store.projections import checkpoint
from m2store.projections import verify as verify_store
from m2store.store import known_migrations


@click.group()
def db() -> None:
    """Create, inspect and check a store."""


@db.command()
@store_option
def migrate(store_dir: str) -> None:
    """Create the store if needed and apply pending schema migrations."""
    with Store.open(store_dir, create=True) as store:
        click.echo(f"{store.root}: schema version {store.schema_version} of {len(known_migrations())}")


@db.command()
@store_option
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def info(store_dir: str, as_json: bool) -> None:
    """Schema, events, trees and blobs of a store."""
    with open_for_reading(store_dir) as store:
        events, streams, last = store.con.execute(
            "SELECT count(*), count(DISTINCT stream_id), coalesce(max(seq), 0) FROM events").fetchall()[0]
        trees, finished = store.con.execute(
            "SELECT count(*), count(finished_at) FROM trees").fetchall()[0]
        blobs = [p for p in store.blobs.root.glob("??/*") if p.is_file()] if store.blobs.root.exists() else []
        db_file = store.root / "m2.duckdb"
        info = {
            "store": str(store.root),
            "database_bytes": db_file.stat().st_size,
            "schema_version": store.schema_version,
            "migrations": [f"{v:03d}_{n}" for v, n, _c, _t in store.applied_migrations()],
            "events": events,
            "streams": streams,
            "last_seq": last,
            "trees": trees,
            "finished_trees": finished,
            "projection_checkpoint": checkpoint(store),
            "blobs": len(blobs),
            "blob_bytes": sum(p.stat().st_size for p in blobs),
        }
    if as_json:
        echo_json(info)
    else:
        width = max(map(len, info))
        for k, v in info.items():
            click.echo(f"{k.replace('_', ' ').ljust(width)}  {', '.join(v) if isinstance(v, list) else v}")


@db.command()
@store_option
@click.option("--blobs/--no-blobs", default=True, help="Also read and hash every blob the log refers to.")
def verify(store_dir: str, blobs: bool) -> None:
    """Fold every tree and check it against the SQL projections, the invariants and the blobs."""
    with open_for_reading(store_dir) as store:
        report = verify_store(store)
        blob_count = 0
        if blobs:
            rows = store.con.execute(
                "SELECT DISTINCT h FROM (SELECT observation ->> '$.screenshot' AS h FROM proj_nodes "
                "UNION ALL SELECT observation ->> '$.ui' FROM proj_nodes) WHERE h IS NOT NULL").fetchall()
            for (digest,) in rows:
                try:
                    store.get_blob(digest)
                    blob_count += 1
                except (BlobMissing, BlobCorrupt) as err:
                    report.problems.append(str(err))
    if len(report.problems) == 1:
        raise UserError(report.problems[0])
    for p in report.problems[:50]:
        click.echo(f"problem: {p}", err=True)
    if report.problems:
        raise UserError(f"verify found {len(report.problems)} problem(s) in {report.trees} trees")
    click.echo(f"ok: {report.trees} trees, {report.events} events, {blob_count} blobs; "
               "the projections equal the fold and the invariants hold")
