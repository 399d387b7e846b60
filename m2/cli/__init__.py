"""The ``m2`` command.  Each sub-module defines one command or group; they are attached here."""

from __future__ import annotations

import importlib

import click

# the application's stream catalogs (intent recycling's, the loop's), registered in every m2
# process beside the store's own (trees, runs): every command folds and projects alike
import recycler.events  # noqa: F401
import trainer.events  # noqa: F401
from m2.cli._common import UserError, run_cli

_SUBCOMMANDS = [
    # (module, attribute)
    ("m2.cli.db", "db"),
    ("m2.cli.trees", "trees"),
    ("m2.cli.trees", "sql"),
    ("m2.cli.trees", "replay"),
    ("m2.cli.sim", "sim"),
    ("m2.cli.mine", "mine"),
    ("m2.cli.mine", "show"),
    ("m2.cli.export", "export"),
    ("m2.cli.eval", "eval_"),
    ("m2.cli.train", "train"),
    ("m2.cli.loop", "loop"),
    ("m2.cli.recycle", "recycle"),
    ("m2.cli.view", "serve"),
    ("m2.cli.view", "view"),
    ("m2.cli.view", "cost"),
    ("m2.cli.view", "plot"),
    ("m2.cli.status", "status"),
]


def _environment_errors() -> tuple[type[BaseException], ...]:
    from miner.environment import DeviceError

    errors: list[type[BaseException]] = [DeviceError]
    try:
        from miner.agents.openai_backend import BackendError

        errors.append(BackendError)
    except ImportError:  # the openai extra is not installed
        pass
    return tuple(errors)


class M2Group(click.Group):
    """Turns the libraries' user-facing errors into one clear line (also under CliRunner)."""

    def invoke(self, ctx: click.Context):  # type: ignore[override]
        import duckdb

        from m2store.errors import StoreError

        try:
            return super().invoke(ctx)
        except StoreError as err:
            raise UserError(str(err)) from None
        except _environment_errors() as err:  # a device or model server the user must fix
            raise UserError(f"{type(err).__name__}: {err}") from None
        except duckdb.Error as err:  # a damaged file surfaces here, past the open checks
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise UserError(f"database error: {first}; the store may be damaged ('m2 db verify' checks it)") from None


@click.group(cls=M2Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="m2")
def cli() -> None:
    """M²-Miner: mine intent → trajectory data for mobile GUI agents with MCTS.

    Every search step is an event in a DuckDB log (the store, default ./m2data).
    """


for _module, _attr in _SUBCOMMANDS:
    try:
        _mod = importlib.import_module(_module)
    except ModuleNotFoundError as _err:  # a part not built yet, or an extra not installed
        if _err.name and _err.name.startswith("m2.cli"):
            continue
        raise
    cli.add_command(getattr(_mod, _attr))


def main() -> None:
    run_cli(cli)


__all__ = ["cli", "main", "UserError"]
