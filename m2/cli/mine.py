"""``m2 mine`` and ``m2 show``."""

from __future__ import annotations

import random
import sys

import click

from m2.cli._common import UserError, echo_json, format_table, open_for_reading, store_option


def _choose_tasks(app: str | None, templates: tuple[str, ...], intent: str | None, n: int, seed: int):
    from miner.environment import Task
    from miner.phone import list_templates
    from miner.phone import instantiate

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
@click.option("--tasks", "n_tasks", type=click.IntRange(1), default=5, show_default=True, help="How many tasks to sample.")
@click.option("--seed", type=int, default=None, help="Seed for task sampling, parameters and agents [0].")
@click.option("--variant", type=click.Choice(["m2", "vanilla", "orchestra", "judge"]), default=None,
              help="Search variant [m2].")
@click.option("--k", type=click.IntRange(1), default=None, help="Candidate actions per expansion [6].")
@click.option("--iterations", type=click.IntRange(1), default=None, help="Iteration budget per tree [40].")
@click.option("--max-calls", type=click.IntRange(1), default=None,
              help="Model-call budget per tree, beside --iterations (compare variants at equal cost).")
@click.option("--max-depth", type=click.IntRange(1), default=None, help="Depth limit (steps) [15].")
@click.option("--config", "config_file", type=click.Path(dir_okay=False), default=None,
              help="TOML file: backends, environment, search parameters.")
@click.option("--resume", is_flag=True, help="Continue the last interrupted run in the store.")
def mine(store_dir, app, templates, intent, n_tasks, seed, variant, k, iterations, max_calls, max_depth, config_file,
         resume):
    """Mine intent → trajectory trees with MCTS (default: the virtual phone, offline agents)."""
    import dataclasses

    from m2store import Store
    from miner import config as mconfig
    from miner.session import MiningSession, unfinished_run

    try:
        cfg = mconfig.load(config_file) if config_file else mconfig.MiningConfig()
        overrides = {k2: v for k2, v in {"variant": variant, "k": k, "iterations": iterations,
                                          "max_calls": max_calls, "max_depth": max_depth}.items() if v is not None}
        if overrides:
            cfg.search = dataclasses.replace(cfg.search, **overrides)
        if seed is not None:
            cfg.seed = seed
    except (mconfig.ConfigError, ValueError) as err:
        raise UserError(str(err)) from None

    if resume:
        given = [name for name, v in (("--app", app), ("--task", templates), ("--intent", intent),
                                      ("--seed", seed), ("--variant", variant), ("--k", k),
                                      ("--iterations", iterations), ("--max-calls", max_calls),
                                      ("--max-depth", max_depth),
                                      ("--config", config_file)) if v not in (None, ())]
        if given:
            raise UserError(f"--resume continues the run as it was recorded; drop {', '.join(given)}")
    with Store.open(store_dir, create=True) as store:
        if resume:
            found = unfinished_run(store)
            if found is None:
                raise UserError(f"nothing to resume: every run in {store.root} has finished")
            run_id, started = found
            try:
                cfg = mconfig.MiningConfig.from_dict(started["config"], where="the run's recorded config")
            except mconfig.ConfigError as err:
                raise UserError(str(err)) from None
            from miner.environment import Task

            tasks = [Task.from_dict(t) for t in started["tasks"]]
            click.echo(f"resuming run {run_id}: {len(tasks)} tasks", err=True)
        else:
            tasks = _choose_tasks(app, templates, intent, n_tasks, cfg.seed)
            run_id = None
        try:
            env = mconfig.build_environment(cfg)
            agents = mconfig.build_agents(cfg, env)
        except mconfig.ConfigError as err:
            raise UserError(str(err)) from None
        session = MiningSession(store, env, agents, cfg.search, seed=cfg.seed,
                                environment_info=mconfig.describe_environment(cfg))
        with click.progressbar(length=len(tasks), label="mining", file=sys.stderr,
                               item_show_func=lambda s: s) as bar:
            def progress(i, result):
                bar.update(1, f"{result.task.task_id}: {'success' if result.success else result.outcome}")

            if resume:
                summary = session.resume(run_id, tasks, progress=progress)
            else:
                summary = session.run(tasks, config_record=cfg.to_dict(), progress=progress)
        env.close()
    rows = [(t.tree_id, t.task.task_id, t.task.length, "yes" if t.success else "no", t.iterations,
             t.model_calls, t.env_steps, f"{t.wall_s:.1f}") for t in summary.trees]
    click.echo(format_table(["tree", "task", "length", "success", "iterations", "model calls", "env steps", "wall s"], rows))
    tot = summary.totals()
    click.echo(f"\n{tot['trees']} trees, {tot['successes']} successes, mining success ratio "
               f"{tot['mining_success_ratio']:.0%}, {tot['model_calls']} model calls, {tot['env_steps']} environment "
               f"steps, {tot['wall_s']:.1f} s wall ({tot['store_s']:.2f} s in the store); run {summary.run_id}")


@click.command()
@click.argument("tree_id")
@store_option
@click.option("--json", "as_json", is_flag=True, help="The tree as JSON (nodes with their children).")
def show(tree_id: str, store_dir: str, as_json: bool) -> None:
    """A tree in the terminal: actions, statuses, Q/N, rewards; the success path marked."""
    with open_for_reading(store_dir) as store:
        state = store.fold(tree_id)
    best = set(state.best_path()) if state.successes else set()
    recycled_on = {n for nid in state.recycled for n in state.path_to(nid) if n != 0}
    if as_json:
        echo_json({
            "tree_id": state.tree_id, "intent": state.intent, "task": state.task, "outcome": state.outcome,
            "success_nodes": state.success_nodes(), "best_path": state.best_path(),
            "nodes": [{"node_id": n.node_id, "parent_id": n.parent_id, "depth": n.depth, "action": n.action,
                       "description": n.description, "rank": n.rank, "prior": n.prior, "executed": n.expanded,
                       "status": n.status, "reward": n.reward, "q": n.q, "n": n.n, "children": n.children,
                       "on_success_path": n.node_id in best, "on_recycled_path": n.node_id in recycled_on,
                       "recycled_intent": state.recycled.get(n.node_id)} for n in state.nodes.values()],
            "recycled": [{"node_id": nid, "intent": intent, "path": state.path_to(nid)}
                         for nid, intent in sorted(state.recycled.items())],
        })
        return
    click.echo(f"tree {state.tree_id}: {state.intent}")
    click.echo(f"task {state.task.get('task_id')}  outcome {state.outcome or 'running'}  "
               f"iterations {state.iterations}  nodes {len(state.nodes)}  model calls {state.model_calls}")

    def line(nid: int, prefix: str, last: bool) -> None:
        n = state.nodes[nid]
        mark = "*" if nid in best else ("+" if nid in recycled_on else " ")
        what = "root" if nid == 0 else (n.description or str(n.action))
        status = n.status or ("not executed" if not n.expanded else "-")
        reward = "" if n.reward is None else f" r={n.reward:.2f}"
        branch = "" if nid == 0 else ("└─ " if last else "├─ ")
        text = f"{prefix}{branch}{mark}[{nid}] {what}  ({status}, Q={n.q:.3f}, N={n.n}{reward})"
        if nid in state.recycled:
            text += f"  ♻ recycled: {state.recycled[nid]}"
        if nid in best:
            text = click.style(text, fg="green", bold=True)
        elif nid in recycled_on:
            text = click.style(text, fg="red", bold=nid in state.recycled)
        click.echo(text)
        kids = n.children
        for i, c in enumerate(kids):
            line(c, prefix + ("" if nid == 0 else ("   " if last else "│  ")), i == len(kids) - 1)

    line(0, "", True)
    if best:
        click.echo("* the success path")
    if state.recycled:
        click.echo(f"+ a recycled path (red; ♻ marks its last node and intent): {len(state.recycled)} recycled")
