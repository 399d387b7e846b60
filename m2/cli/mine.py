"""``m2 mine`` and ``m2 show``."""

from __future__ import annotations

import contextlib
import os
import random
import signal
import sys
import threading

import click

from environments.devices import DeviceSpecError, device_specs
from environments.phone import instantiate, list_templates
from m2.cli._common import UserError, echo_json, format_table, store_option
from m2.cli._reading import open_for_reading
from m2core.environment import Task
from m2core.errors import ConfigError, DeviceError
from m2store import Store
from miner import config as mconfig
from miner.pool import build_pool
from miner.ray_engine import build_ray_pool, connect
from miner.session import MiningSession, run_to_resume
from recycler import events as recycling


def _choose_tasks(app: str | None, templates: tuple[str, ...], intent: str | None, n: int, seed: int):
    all_templates = list_templates()
    ids = [t.id for t in all_templates]
    apps = sorted({t.app for t in all_templates})
    if app is not None and app not in apps:
        raise UserError(f"unknown app {app!r}; the virtual phone has: {', '.join(apps)}")
    if intent is not None:
        if app is None:
            raise UserError("--intent needs --app to say where the task starts")
        return [Task(task_id=f"intent:{app}:{seed}", intent=intent, app=app, seed=seed)]
    for t in templates:
        if t not in ids:
            raise UserError(f"unknown task {t!r}; choose from: {', '.join(ids)} (m2 sim tasks lists them)")
    if templates:
        return [instantiate(t, seed=seed + i) for i, t in enumerate(templates)]
    pool = [t.id for t in all_templates if app is None or t.app == app]
    rng = random.Random(seed)
    picked = rng.sample(pool, min(n, len(pool))) if n <= len(pool) else [rng.choice(pool) for _ in range(n)]
    return [instantiate(t, seed=seed + i) for i, t in enumerate(picked)]


@click.command()
@store_option
@click.option("--app", default=None, help="Only tasks of this app.")
@click.option("--task", "templates", multiple=True, help="A task template id (repeatable); see 'm2 sim tasks'.")
@click.option("--intent", default=None, help="Mine a free intent (with --app): no ground truth to check it.")
@click.option("--tasks", "n_tasks", type=click.IntRange(1), default=5, show_default=True,
              help="How many tasks to sample.")
@click.option("--seed", type=int, default=None, help="Seed for task sampling, parameters and agents [0].")
@click.option("--variant", type=click.Choice(["m2", "vanilla", "orchestra", "judge"]), default=None,
              help="Search variant [m2].")
@click.option("--k", type=click.IntRange(1), default=None, help="Candidate actions per expansion [4].")
@click.option("--iterations", type=click.IntRange(1), default=None, help="Iteration budget per tree [40].")
@click.option("--max-calls", type=click.IntRange(1), default=None,
              help="Model-call budget per tree, beside --iterations (compare variants at equal cost).")
@click.option("--max-depth", type=click.IntRange(1), default=None, help="Depth limit (steps) [15].")
@click.option("--config", "config_file", type=click.Path(dir_okay=False), default=None,
              help="TOML file: backends, environment, search parameters.")
@click.option("--resume", is_flag=True, help="Continue the last interrupted run in the store.")
@click.option("--retry-errored", is_flag=True,
              help="With --resume: mine the run's errored trees again (new trees; the errored ones stay in the log).")
@click.option("--devices", "n_devices", type=click.IntRange(1), default=None,
              help="Mine on N virtual phones at once (several trees in parallel, one writer); "
                   "list ADB devices in the config's [[devices]] instead.")
@click.option("--ray", "ray_address", default=None, metavar="auto|ADDRESS",
              help="Mine on a Ray cluster: each device in an actor, this process the one writer.")
def mine(store_dir, app, templates, intent, n_tasks, seed, variant, k, iterations, max_calls, max_depth, config_file,
         resume, retry_errored, n_devices, ray_address):
    """Mine intent → trajectory trees with MCTS (default: the virtual phone, offline agents).

    A tree whose search raises an unexpected error is recorded as errored (m2 show TREE says
    why) and the run goes on; the exit status is then 3.  SIGTERM or Ctrl-C stop the run
    after the last committed iteration; --resume continues it."""
    options = mconfig.MineOptions(seed=seed, variant=variant, k=k, iterations=iterations, max_calls=max_calls,
                                  max_depth=max_depth, devices=n_devices, ray=ray_address)
    try:  # the command line over the config file over the defaults; a resumed run's config is the recorded one
        cfg = mconfig.load(config_file, mconfig.MineOptions() if resume else options)
    except ValueError as err:  # a search parameter out of range (a ConfigError says the same)
        raise UserError(str(err)) from None
    _check_resume_options(resume, retry_errored, (
        ("--app", app), ("--task", templates), ("--intent", intent), ("--seed", seed), ("--variant", variant),
        ("--k", k), ("--iterations", iterations), ("--max-calls", max_calls), ("--max-depth", max_depth),
        ("--config", config_file)))
    if cfg.engine == "ray" and not resume:
        connect(cfg.ray)  # before the store is created: an unreachable cluster leaves nothing behind
    # a read-only command that opened the store while it was free holds it until it ends: wait a little
    with _exit_at_once_after_sigterm(), Store.open(store_dir, create=True, wait_s=READERS_WAIT_S) as store:
        if resume:
            cfg, run_id, tasks = _run_to_resume(store, retry_errored, options)
        else:
            tasks = _choose_tasks(app, templates, intent, n_tasks, cfg.seed)
            run_id = None
        session, env = _session(store, cfg)
        summary = _mine_tasks(session, env, tasks, cfg, run_id, retry_errored)
    _report(store_dir, summary)


def _check_resume_options(resume: bool, retry_errored: bool, run_options: tuple[tuple[str, object], ...]) -> None:
    """UserError for --retry-errored without --resume, and for --resume with any of ``run_options`` given
    (option name, value; None or () when not given): a resumed run keeps its recorded ones."""
    if retry_errored and not resume:
        raise UserError("--retry-errored goes with --resume: m2 mine --resume --retry-errored")
    if resume:
        given = [name for name, v in run_options if v not in (None, ())]
        if given:
            raise UserError(f"--resume continues the run as it was recorded; drop {', '.join(given)}")


def _run_to_resume(store: Store, retry_errored: bool, options: mconfig.MineOptions):
    """(config, run id, tasks) of the run to resume, its recorded config under ``options`` (only
    --devices and --ray can be given); UserError when every run has finished."""
    found = run_to_resume(store, retry_errored)
    if found is None:
        if not retry_errored and run_to_resume(store, retry_errored=True) is not None:
            raise UserError(f"nothing to resume: every run in {store.root} has finished, some with errored "
                            "trees; m2 mine --resume --retry-errored mines them again")
        what = "finished without errored trees" if retry_errored else "finished"
        raise UserError(f"nothing to resume: every run in {store.root} has {what}")
    run_id, started = found
    # only --devices and --ray were given (checked above): resume on another pool or cluster
    cfg = mconfig.with_options(
        mconfig.MiningConfig.from_dict(started["config"], where="the run's recorded config"), options)
    tasks = [Task.from_dict(t) for t in started["tasks"]]
    click.echo(f"resuming run {run_id}: {len(tasks)} tasks", err=True)
    return cfg, run_id, tasks


def _session(store: Store, cfg: mconfig.MiningConfig):
    """(what mines, what to close after): a device pool for --devices or Ray (it closes its devices'
    environments), else one session on one environment."""
    if cfg.devices or cfg.engine == "ray":
        pool = _pool(store, cfg)
        return pool, pool
    env = mconfig.build_environment(cfg)
    agents = mconfig.build_agents(cfg, env)
    return MiningSession(store, env, agents, cfg.search, seed=cfg.seed,
                         environment_info=mconfig.describe_environment(cfg)), env


def _mine_tasks(session, env, tasks: list[Task], cfg: mconfig.MiningConfig, run_id: str | None,
                retry_errored: bool):
    """Mine the tasks as a new run (``run_id`` None) or resume ``run_id``, a progress bar on stderr;
    the run's summary.  SIGTERM and Ctrl-C stop it between iterations; ``env`` is closed in any case."""
    with _sigterm_stops_the_run(), click.progressbar(length=len(tasks), label="mining", file=sys.stderr,
                                                     item_show_func=lambda s: s) as bar:
        lock = threading.Lock()  # a pool reports from several threads

        def progress(i, result):
            with lock:
                bar.update(1, f"{result.task.task_id}: {'success' if result.success else result.outcome}")

        try:
            if run_id is not None:
                return session.resume(run_id, tasks, progress=progress, retry_errored=retry_errored)
            return session.run(tasks, config_record=cfg.to_dict(), progress=progress)
        except KeyboardInterrupt:  # Ctrl-C: stopped between iterations, like SIGTERM
            click.echo(f"\nm2: interrupted (Ctrl-C); {_KEPT}", err=True)
            raise _Terminated(INTERRUPTED_EXIT) from None
        finally:
            env.close()


def _report(store_dir, summary) -> None:
    """Print the run's trees and totals and what to run next; a run with errored trees lists them
    on stderr and exits with status 3."""
    rows = [(t.tree_id, t.task.task_id, t.task.length, "yes" if t.success else "no", t.iterations,
             t.model_calls, t.env_steps, f"{t.wall_s:.1f}") for t in summary.trees]
    columns = ["tree", "task", "length", "success", "iterations", "model calls", "env steps", "wall s"]
    click.echo(format_table(columns, rows))
    tot = summary.totals()
    errored = summary.errored
    click.echo(f"\n{tot['trees']} trees, {tot['successes']} successes, mining success ratio "
               f"{tot['mining_success_ratio']:.0%}, {tot['model_calls']} model calls, {tot['env_steps']} environment "
               f"steps, {tot['wall_s']:.1f} s wall ({tot['store_s']:.2f} s in the store); run {summary.run_id}"
               + (f"; {len(errored)} errored" if errored else ""))
    click.echo(_next_steps(store_dir, summary))
    if errored:
        skipped = sum(t.skipped for t in errored)
        click.echo(f"m2: {len(errored)} of {len(summary.trees)} trees errored"
                   + (f" ({skipped} left from before; m2 mine --resume --retry-errored mines them again)"
                      if skipped else "")
                   + "; see m2 show TREE for each:", err=True)
        for t in errored:
            click.echo(f"  m2 show {t.tree_id}    # {t.task.task_id}: {t.error}", err=True)
        sys.exit(ERRORED_EXIT)


def _pool(store, cfg):
    try:
        specs = device_specs(cfg.devices or [{}], cfg.environment)  # no list: the [environment] device
        if cfg.engine == "ray":
            return build_ray_pool(store, cfg, specs, cfg.ray)
        return build_pool(store, cfg, specs)
    except (DeviceSpecError, DeviceError) as err:
        raise ConfigError(f"devices: {err}") from None


ERRORED_EXIT = 3  # the run finished, but some trees errored
READERS_WAIT_S = 15.0  # how long m2 mine waits for a store another process holds before it says so
TERMINATED_EXIT = 128 + signal.SIGTERM
INTERRUPTED_EXIT = 128 + signal.SIGINT
_KEPT = "every committed iteration is kept: m2 mine --resume continues"


class _Terminated(SystemExit):
    """The SystemExit a stopped run raises (SIGTERM or Ctrl-C; told apart from any other exit)."""


@contextlib.contextmanager
def _exit_at_once_after_sigterm():
    """After SIGTERM, once the run has stopped and the store is closed (this context is
    entered before the store), leave without the interpreter's finalization: native threads
    of the libraries a pool's device threads used (a model's, the database's) can abort the
    process there ('terminate called without an active exception'), turning a clean stop
    into a crash exit status.  Nothing is left to write at that point."""
    try:
        yield
    except _Terminated as stop:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(stop.code)


@contextlib.contextmanager
def _sigterm_stops_the_run():
    """SIGTERM raises SystemExit where the miner is, like Ctrl-C: the iteration in flight is
    never appended (one transaction per iteration), the store is closed cleanly, and
    ``--resume`` continues from the last committed iteration."""
    def stop(signum, frame):
        click.echo(f"\nm2: terminated (SIGTERM); {_KEPT}", err=True)
        raise _Terminated(TERMINATED_EXIT)

    try:
        previous = signal.signal(signal.SIGTERM, stop)
    except ValueError:  # not the main thread (an embedding application): leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _next_steps(store_dir, summary) -> str:
    """Where the data is and what to run next."""
    store = "" if str(store_dir) in ("m2data", "./m2data") else f" --store {store_dir}"
    won = next((t for t in summary.trees if t.success), None)
    example = (won or summary.trees[0]).tree_id if summary.trees else "TREE_ID"
    steps = [(f"m2 show {example}{store}", "a tree, its success path marked"),
             (f"m2 export jsonl out/{store}", "the mined trajectories as a dataset"),
             (f"m2 recycle --all{store}", "new intents from the trees' other paths")]
    width = max(len(cmd) for cmd, _ in steps) + 2
    return "\n".join([f"\nThe trees are in {store_dir}/ (event log m2.duckdb, screenshots in blobs/). Next:"]
                     + [f"  {cmd:<{width}}# {why}" for cmd, why in steps])


@click.command()
@click.argument("tree_id")
@store_option
@click.option("--json", "as_json", is_flag=True, help="The tree as JSON (nodes with their children).")
@click.option("--traceback", "with_traceback", is_flag=True, help="An errored tree: print the full traceback.")
def show(tree_id: str, store_dir: str, as_json: bool, with_traceback: bool) -> None:
    """A tree in the terminal: actions, statuses, Q/N, rewards; the success path marked;
    for an errored tree, what went wrong and where."""
    with open_for_reading(store_dir) as store:
        folded = recycling.fold(store.events(store.resolve_tree(tree_id)))
        state, recycled = folded.tree, folded.recycled
        err = state.error
        tb = store.get_blob(err["traceback"]).decode("utf-8", "replace") if err and err.get("traceback") else None
    if with_traceback:
        if err is None:
            raise UserError(f"tree {state.tree_id} did not error; it has no traceback")
        click.echo(tb or "(no traceback was recorded)", nl=False)
        return
    best = set(state.best_path()) if state.successes else set()
    recycled_on = {n for nid in recycled for n in state.path_to(nid) if n != 0}
    if as_json:
        echo_json({
            "tree_id": state.tree_id, "intent": state.intent, "task": state.task, "outcome": state.outcome,
            "success_nodes": state.success_nodes(), "best_path": state.best_path(), "error": err,
            "nodes": [{"node_id": n.node_id, "parent_id": n.parent_id, "depth": n.depth,
                       "action": None if n.action is None else n.action.to_args(),
                       "description": n.description, "rank": n.rank, "prior": n.prior, "executed": n.expanded,
                       "status": n.status, "reward": n.reward, "q": n.q, "n": n.n, "children": n.children,
                       "on_success_path": n.node_id in best, "on_recycled_path": n.node_id in recycled_on,
                       "recycled_intent": recycled.get(n.node_id)} for n in state.nodes.values()],
            "recycled": [{"node_id": nid, "intent": intent, "path": state.path_to(nid)}
                         for nid, intent in sorted(recycled.items())],
        })
        return
    click.echo(f"tree {state.tree_id}: {state.intent}")
    click.echo(f"task {state.task.get('task_id')}  outcome {state.outcome or 'running'}  "
               f"iterations {state.iterations}  nodes {len(state.nodes)}  model calls {state.model_calls}")
    if err is not None:
        at = "" if err.get("node_id") is None else f" at node {err['node_id']}" + (
            "" if err["node_id"] in state.nodes else " (created in the iteration that failed: not in the tree)")
        click.echo(click.style(f"errored in {err['phase']}{at}: {err['kind']}: {err['message']}", fg="red", bold=True))
        click.echo(f"  where {err['where']}; the full traceback: m2 show {state.tree_id} --traceback")

    def line(nid: int, prefix: str, last: bool) -> None:
        n = state.nodes[nid]
        mark = "*" if nid in best else ("+" if nid in recycled_on else " ")
        what = "root" if nid == 0 else (n.description or str(n.action.to_args()))
        status = n.status or ("not executed" if not n.expanded else "-")
        reward = "" if n.reward is None else f" r={n.reward:.2f}"
        branch = "" if nid == 0 else ("└─ " if last else "├─ ")
        text = f"{prefix}{branch}{mark}[{nid}] {what}  ({status}, Q={n.q:.3f}, N={n.n}{reward})"
        if nid in recycled:
            text += f"  ♻ recycled: {recycled[nid]}"
        if err is not None and err.get("node_id") == nid:
            text += f"  ✗ errored here: {err['kind']}"
        if nid in best:
            text = click.style(text, fg="green", bold=True)
        elif nid in recycled_on:
            text = click.style(text, fg="red", bold=nid in recycled)
        click.echo(text)
        kids = n.children
        for i, c in enumerate(kids):
            line(c, prefix + ("" if nid == 0 else ("   " if last else "│  ")), i == len(kids) - 1)

    line(0, "", True)
    if best:
        click.echo("* the success path")
    if recycled:
        click.echo(f"+ a recycled path (red; ♻ marks its last node and intent): {len(recycled)} recycled")
