"""The ``m2`` command.  Each sub-module defines one command or group; they are attached here."""

from __future__ import annotations

import importlib
import sys

import click

# the application's stream catalogs (intent recycling's, the loop's), registered in every m2
# process beside the store's own (trees, runs): every command folds and projects alike
import recycler.events  # noqa: F401
import trainer.events  # noqa: F401
from m2.cli._common import UserError, run_cli
from m2core.errors import M2Error

# name -> (module, attribute): a command's module is imported only when the command runs
# (--help lists them from SUMMARIES), so `m2 sim ...` never loads the store or the models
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


# what `m2 --help` lists beside each name, so that listing them imports no command module
# (tests/test_cli_help.py checks each against its command's own help)
SUMMARIES: dict[str, str] = {
    'cost': 'What mining cost: model calls, prompt and...',
    'db': 'Create, inspect and check a store.',
    'eval': 'Evaluate agents step by step, and measure...',
    'export': 'Write the success trajectories as a...',
    'loop': 'Run the stages: generate intents, mine,...',
    'mine': 'Mine intent → trajectory trees with MCTS...',
    'plot': 'Draw plots as PNG files: success (mining...',
    'recycle': 'Recycle intents from finished trees:...',
    'replay': 'Rebuild a tree from the log, event by...',
    'serve': 'A local web viewer over the store: runs...',
    'show': 'A tree in the terminal: actions, statuses,...',
    'sim': 'The virtual phone: its apps and task...',
    'sql': 'Run any DuckDB SQL over the store (views:...',
    'status': 'Per device its tree, iterations done,...',
    'train': 'Train a LoRA adapter: sft / dpo (the...',
    'trees': 'List the trees in the store.',
    'view': "Write a tree's page as one self-contained...",
}


class M2Group(click.Group):
    """Turns every user-facing error of the libraries (an :class:`~m2core.errors.M2Error`) into
    one clear line, exit status 1 (also under CliRunner); anything else is a bug and keeps
    its stack trace."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        """Every command's name, sorted (none of their modules imported)."""
        return sorted(COMMANDS)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The help's command list from the stored summaries, without importing any command."""
        rows = [(name, SUMMARIES.get(name, "")) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        """The command, its module imported now; None for an unknown name or a part of m2 not built yet."""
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
        """Run the command; an M2Error or a DuckDB error becomes a one-line UserError."""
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
    """The ``m2`` console script: run the CLI with one-line errors and their exit statuses."""
    run_cli(cli)


__all__ = ["cli", "main", "UserError"]
