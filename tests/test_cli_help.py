"""`m2 --help` lists every command without importing it (the CLI imports only the stream
catalogs it registers), and what it lists is each command's own short help."""

from __future__ import annotations

import subprocess
import sys

import click
from click.testing import CliRunner

from m2.cli import COMMANDS, SUMMARIES, cli


def test_every_listed_summary_is_its_commands_own_short_help():
    ctx = click.Context(cli)
    assert set(SUMMARIES) == set(COMMANDS)
    for name in COMMANDS:
        assert SUMMARIES[name] == cli.get_command(ctx, name).get_short_help_str(limit=45), name


def test_help_lists_every_command():
    out = CliRunner().invoke(cli, ["--help"]).output
    for name, summary in SUMMARIES.items():
        assert name in out and summary in out


def test_help_imports_no_command_module_and_no_model():
    code = ("import sys; from m2.cli import main; sys.argv = ['m2', '--help']\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "bad = [m for m in sys.modules if m.startswith('m2.cli.') and m not in ('m2.cli._common',)]\n"
            "bad += [m for m in ('torch', 'transformers', 'miner.search') if m in sys.modules]\n"
            "print('LOADED', bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120).stdout
    assert "LOADED []" in out, out
