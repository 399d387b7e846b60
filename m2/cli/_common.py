"""What every command shares: the store option, one-line errors, output formats."""

from __future__ import annotations

import json
import os
import sys
from typing import Any, Callable

import click


class UserError(click.ClickException):
    """A mistake the user can fix: printed as one line, exit status 1."""

    def show(self, file: Any = None) -> None:  # one clear line, no "Error:" noise
        """Print ``m2: <message>`` to stderr."""
        click.echo(f"m2: {self.format_message()}", err=True)


def store_option(f: Callable) -> Callable:
    """Add ``--store`` (passed as ``store_dir``; default ``m2data``, env ``M2_STORE``) to a command."""
    return click.option(
        "--store",
        "store_dir",
        envvar="M2_STORE",
        default="m2data",
        show_default=True,
        type=click.Path(file_okay=False),
        help="Store directory (DuckDB file + blobs); env M2_STORE.",
    )(f)


def run_cli(group: click.Group) -> None:
    """Run the group; turn the library's user-facing errors into one line and exit 1."""
    try:
        group.main(standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("m2: aborted", err=True)
        sys.exit(130)
    except click.ClickException as err:
        err.show()
        sys.exit(err.exit_code)
    except BrokenPipeError:
        os._exit(0)
    except SystemExit:
        raise
    except KeyboardInterrupt:
        click.echo("m2: interrupted", err=True)
        sys.exit(130)


def echo_json(obj: Any) -> None:
    """Print ``obj`` as JSON indented by 2, non-ASCII kept, anything else as its ``str``."""
    click.echo(json.dumps(obj, indent=2, default=str, ensure_ascii=False))


def format_table(columns: list[str], rows: list[tuple], max_width: int = 60) -> str:
    """A plain aligned text table (long cells are cut with an ellipsis)."""
    def cell(v: Any) -> str:
        if v is None:
            return ""
        if isinstance(v, float):
            s = f"{v:.4g}"
        else:
            s = str(v)
        s = s.replace("\n", " ")
        return s if len(s) <= max_width else s[: max_width - 1] + "…"

    body = [[cell(v) for v in r] for r in rows]
    widths = [max([len(c)] + [len(r[i]) for r in body]) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths)).rstrip()]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in body]
    return "\n".join(lines)


def rows_as_dicts(columns: list[str], rows: list[tuple]) -> list[dict[str, Any]]:
    """Each row as a dict from column name to value."""
    return [dict(zip(columns, r)) for r in rows]
