"""`m2 mine`'s options reach the search by name: the command line over the config file over
the defaults (miner.config.MineOptions, load, with_options)."""

from __future__ import annotations

import dataclasses

from click.testing import CliRunner

from m2.cli import cli
from m2store import Store
from miner import config as mconfig
from miner.search import SearchConfig


def test_an_option_goes_from_the_command_line_to_the_trees_search_config(tmp_path):
    cfg = tmp_path / "m2.toml"
    cfg.write_text("seed = 7\n[search]\niterations = 5\nk = 2\nmax_depth = 4\n")
    r = CliRunner().invoke(cli, ["mine", "--store", str(tmp_path / "s"), "--config", str(cfg), "--task",
                                 "settings.wifi", "--iterations", "3", "--max-calls", "40"])
    assert r.exit_code == 0, r.output + r.stderr
    with Store.open(tmp_path / "s") as store:
        (tree,) = store.tree_ids()
        started = store.events(tree)[0]
        state = store.fold(tree)
    assert started.type == "tree_started"
    search = started.payload["config"]
    assert search["iterations"] == 3 and search["max_calls"] == 40  # the command line
    assert search["k"] == 2 and search["max_depth"] == 4 and started.payload["seed"] == 7  # the file
    assert search["c"] == SearchConfig().c and search["variant"] == "m2"  # the defaults
    assert state.iterations <= 3


def test_each_option_given_replaces_its_value_and_none_leaves_it():
    base = mconfig.MiningConfig(search=SearchConfig(k=2, iterations=5, max_calls=9), seed=3)
    assert mconfig.with_options(base, mconfig.MineOptions()) == base
    got = mconfig.with_options(base, mconfig.MineOptions(seed=1, variant="vanilla", k=6, iterations=7, max_calls=8,
                                                          max_depth=2, devices=2, ray="auto"))
    assert got.search == dataclasses.replace(base.search, variant="vanilla", k=6, iterations=7, max_calls=8,
                                             max_depth=2)
    assert (got.seed, got.engine, got.ray) == (1, "ray", "auto")
    assert got.devices == [{"kind": "virtual-phone"}] * 2
    assert base.search.iterations == 5 and base.seed == 3 and not base.devices  # the config itself is untouched
    assert mconfig.load(None, mconfig.MineOptions(iterations=4)).search.iterations == 4


def test_resume_refuses_the_options_that_would_change_the_recorded_run(tmp_path):
    r = CliRunner().invoke(cli, ["mine", "--store", str(tmp_path / "s"), "--resume", "--iterations", "3", "--k", "2"])
    assert r.exit_code == 1
    assert r.stderr.strip() == "m2: --resume continues the run as it was recorded; drop --k, --iterations"
