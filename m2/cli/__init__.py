"""The ``m2`` command.  Each sub-module defines one command or group; they are attached here."""

from __future__ import annotations

import importlib
import sys

import click

from m2.cli._common import UserError, run_cli
from m2.errors import M2Error

# name -> (module, attribute): a command's module is imported only when the command runs
# (or when --help lists them all), so `m2 sim ...` never loads the store or the models
COMMANDS: dict[str, tuple[str, str]] = {
    "db": ("m2.cli.db", "db"),
    "trees": ("m2.cli.trees", "trees"),
    "sql": ("m2.cli.trees", "sql"),
    "replay": ("m2.cli.trees", "replay"),
    "sim": ("m2.cli.sim", "sim"),
    "mine": ("m2.cli.mine", "mine"),
    "show": ("m2.cli.mine", "show"),
    "export": ("m2.cli.export", "export"),
    "eval": ("m2.cli.eval", "eval_"),
    "train": ("m2.cli.train", "train"),
    "loop": ("m2.cli.loop", "loop"),
    "recycle": ("m2.cli.recycle", "recycle"),
    "serve": ("m2.cli.view", "serve"),
    "view": ("m2.cli.view", "view"),
    "cost": ("m2.cli.view", "cost"),
    "plot": ("m2.cli.view", "plot"),
    "status": ("m2.cli.status", "status"),
}


class M2Group(click.Group):
    """Turns every user-facing error of the libraries (an :class:`~m2.errors.M2Error`) into
    one clear line, exit status 1 (also under CliRunner); anything else is a bug and keeps
    its stack trace."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module, attr = COMMANDS[name]
        try:
            return getattr(importlib.import_module(module), attr)
        except ModuleNotFoundError as err:  # a part not built yet, or an extra not installed
            if err.name and err.name.startswith("m2.cli"):
                return None
            raise

    def invoke(self, ctx: click.Context):  # type: ignore[override]
        try:
            return super().invoke(ctx)
        except M2Error as err:
            raise UserError(err.user_message()) from None
        except Exception as err:
            duckdb = sys.modules.get("duckdb")  # not imported yet: no duckdb error can have happened
            if duckdb is None or not isinstance(err, duckdb.Error):
                raise
            # a damaged file surfaces here, past the open checks
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise UserError(f"database error: {first}; the store may be damaged ('m2 db verify' checks it)") from None


@click.group(cls=M2Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="m2")
def cli() -> None:
    """M²-Miner: mine intent → trajectory data for mobile GUI agents with MCTS.

    Every search step is an event in a DuckDB log (the store, default ./m2data).
    """


def main() -> None:
    run_cli(cli)


__all__ = ["cli", "main", "UserError"]
