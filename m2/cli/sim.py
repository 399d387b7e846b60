"""``m2 sim``: the virtual phone from the command line (apps, tasks, screenshots, playback)."""

from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
import threading
from typing import Iterator

import click

from environments.phone import VirtualPhone, get_task, instantiate, list_templates, reference_solution
from environments.phone.adbd import VirtualAdbDevice
from environments.phone.adbd.faults import parse_spec
from environments.phone.apps import APPS, app_by_name
from environments.phone.fuzz import FuzzReport, fuzz
from m2.cli._common import UserError, echo_json
from m2core.actions import ActionError, parse_action


@click.group()
def sim() -> None:
    """The virtual phone: its apps and task templates, screenshots and playback."""


def _template(template_id: str):
    return get_task(template_id)


@sim.command("apps")
def apps_cmd() -> None:
    """List the installed apps."""
    for a in APPS.values():
        if a.id != "launcher":
            click.echo(f"{a.name:<10} {a.package:<18} {len(a.screens)} screens")


@sim.command("tasks")
@click.option("--app", "app", default=None, help="Only templates that use this app (name or id).")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
@click.option("--seed", default=0, show_default=True, help="Seed for the example intent and length.")
def tasks_cmd(app: str | None, as_json: bool, seed: int) -> None:
    """List task templates with an example intent and the reference-solution length."""
    app_id = None
    if app is not None:
        found = app_by_name(app) if app != "launcher" else APPS["launcher"]
        if found is None:
            names = ", ".join(a.id for a in APPS.values())
            raise UserError(f"unknown app {app!r}; choose one of: {names}")
        app_id = found.id
    rows = []
    for t in list_templates(app_id):
        task = instantiate(t.id, seed)
        rows.append({"template": t.id, "app": t.app, "apps": list(t.apps or (t.app,)), "length": task.length,
                     "intent": task.intent})
    if as_json:
        echo_json(rows)
        return
    for r in rows:
        click.echo(f"{r['template']:<36} {r['length']:>3}  {r['intent']}")


@sim.command("shot")
@click.argument("task")
@click.option("--seed", default=0, show_default=True)
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="PNG file to write.")
@click.option("--width", default=1080, show_default=True)
@click.option("--height", default=2400, show_default=True)
def shot_cmd(task: str, seed: int, out: str, width: int, height: int) -> None:
    """Render TASK's start screen (TASK is a template id) to a PNG file."""
    _template(task)
    phone = VirtualPhone(width, height, seed)
    phone.reset_state(instantiate(task, seed))
    image = phone.renderer.paint(phone.layout().ops)
    directory = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(directory):
        raise UserError(f"directory {directory} does not exist")
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".shot-", suffix=".png")
    try:
        with os.fdopen(fd, "wb") as f:
            image.save(f, "PNG")
        os.replace(tmp, out)
    except BaseException:
        os.unlink(tmp)
        raise
    click.echo(f"wrote {out} ({width}x{height}, the start screen of {task}#s{seed})")


def _read_actions(text: str) -> Iterator[tuple[int, object]]:
    """(line number, parsed JSON or raw text) for a JSON list or one action per line."""
    stripped = text.strip()
    if stripped.startswith("["):
        try:
            items = json.loads(stripped)
        except json.JSONDecodeError as err:
            raise UserError(f"line {err.lineno}: not a JSON list of actions: {err.msg}") from None
        for i, item in enumerate(items, 1):
            yield i, item
        return
    for n, line in enumerate(text.splitlines(), 1):
        if line.strip() and not line.lstrip().startswith("#"):
            yield n, line


@sim.command("play")
@click.argument("task")
@click.argument("actions_file", required=False, type=click.File("r"))
@click.option("--seed", default=0, show_default=True)
@click.option("--reference", is_flag=True, help="Play the task's reference solution.")
@click.option("--labels", default=6, show_default=True, help="Visible labels shown per step.")
def play_cmd(task: str, actions_file, seed: int, reference: bool, labels: int) -> None:
    """Execute actions on TASK's start and print each step, then the ground-truth verdict.

    ACTIONS_FILE (or - for stdin) holds a JSON list of mobile_use argument objects, or one
    tool call / JSON object per line.  With --reference the reference solution is played.
    """
    _template(task)
    if reference == (actions_file is not None):
        raise UserError("give an ACTIONS_FILE (or - for stdin) or --reference, not both or neither")
    phone = VirtualPhone(1080, 2400, seed)
    t = instantiate(task, seed)
    if reference:
        actions = reference_solution(t, phone)
    else:  # parse everything first: a bad line fails before anything runs
        actions = []
        for n, item in _read_actions(actions_file.read()):
            try:
                actions.append(parse_action(item, screen=(phone.width, phone.height)))
            except ActionError as err:
                raise UserError(f"line {n}: {err}") from None
    obs = phone.reset(t)
    click.echo(f"task {t.task_id}: {t.intent}  (reference length {t.length})")
    _summary(0, "start", obs, labels)
    for i, action in enumerate(actions, 1):
        result = phone.execute(action)
        if not result.ok:
            click.echo(f"step {i}: {action.describe()} -> rejected: {result.error}")
            continue
        _summary(i, action.describe(), phone.observe(), labels)
    ok = phone.check(t)
    click.echo(f"verdict: {'success' if ok else 'fail'}")
    for line in phone.ground_truth.log:
        click.echo(f"  effect: {line}")
    if not phone.ground_truth.log:
        click.echo("  effects: none")
    sys.stdout.flush()


def _summary(step: int, what: str, obs, labels: int) -> None:
    shown = [e.label for e in obs.elements if (e.clickable or e.editable) and e.label and
             not e.package.startswith(("com.android.systemui", "com.m2.keyboard"))]
    click.echo(f"step {step}: {what} -> {obs.foreground_app} | {', '.join(shown[:labels])}")


@sim.command("adbd")
@click.option("--port", type=click.IntRange(0, 65535), default=6520, show_default=True,
              help="TCP port on 127.0.0.1 (0: any free one; odd ports in 5555-5585 look like emulators to adb).")
@click.option("--task", "task_id", default=None, help="Task template to provision (default: the home screen).")
@click.option("--seed", default=0, show_default=True, help="Seed of the task's parameters and the phone's world.")
@click.option("--width", default=1080, show_default=True)
@click.option("--height", default=2400, show_default=True)
@click.option("--idle-timeout", type=click.FloatRange(min=0.1), default=600.0, show_default=True,
              help="Stop after this many seconds without ADB traffic.")
@click.option("--adb-keyboard", is_flag=True, help="Pretend the ADBKeyboard IME is installed (non-ASCII typing).")
@click.option("--console-port", type=click.IntRange(1, 65535), default=None,
              help="Also answer `adb emu avd snapshot save|load` here, as an emulator's console (PORT - 1).")
@click.option("--verbose", "-v", is_flag=True, help="Print every shell command the device receives.")
@click.option("--fault", "faults", multiple=True, metavar="KIND[:times=N|always,after=N,command=PREFIX]",
              help="Misbehave like a faulty phone (repeatable): truncated_png, malformed_xml, drop, hang.")
def adbd_cmd(port: int, task_id: str | None, seed: int, width: int, height: int, idle_timeout: float,
             adb_keyboard: bool, console_port: int | None, verbose: bool, faults: tuple[str, ...]) -> None:
    """Serve the virtual phone as an ADB device on 127.0.0.1:PORT (then: adb connect 127.0.0.1:PORT)."""
    fault_specs = [parse_spec(f) for f in faults]

    task = None
    if task_id is not None:
        _template(task_id)
        task = instantiate(task_id, seed)
    phone = VirtualPhone(width, height, seed, image_format="png")
    echo = (lambda line: click.echo(f"adbd: {line}", err=True)) if verbose else None
    dev = VirtualAdbDevice(phone, task=task, port=port, idle_timeout=idle_timeout, adb_keyboard=adb_keyboard,
                           console_port=console_port, on_command=echo)
    for fault in fault_specs:
        dev.faults.add(fault.kind, times=fault.times, after=fault.after, command=fault.command)
    try:
        dev.start()
    except OSError as err:
        raise UserError(f"{err}; choose another --port") from None
    what = f"{task.task_id} ({task.intent})" if task else "the home screen"
    click.echo(f"serving {what} on {dev.serial}; connect with: adb connect {dev.serial}", err=True)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    while not stop.is_set() and not dev.stopped:
        stop.wait(0.2)
    dev.stop()
    click.echo(f"stopped ({'idle for ' + format(idle_timeout, 'g') + ' s' if not stop.is_set() else 'signal'}; "
               f"{len(dev.commands)} commands served)", err=True)


@sim.command("fuzz")
@click.option("--steps", type=click.IntRange(1), default=10_000, show_default=True, help="Steps per seed.")
@click.option("--seed", "seeds", type=int, multiple=True, help="A seed (repeatable) [0].")
@click.option("--width", default=540, show_default=True)
@click.option("--height", default=1200, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="The report as JSON.")
def fuzz_cmd(steps: int, seeds: tuple[int, ...], width: int, height: int, as_json: bool) -> None:
    """Walk every app at random and check the phone's invariants after every step."""
    total = FuzzReport()
    for seed in seeds or (0,):
        report = fuzz(seed=seed, steps=steps, width=width, height=height)
        total.merge(report)
        if not as_json:
            click.echo(f"seed {seed}: {report.summary()}", err=True)
    if as_json:
        echo_json({"steps": total.steps, "seeds": total.seeds, "apps": total.apps, "wall_s": round(total.wall_s, 3),
                   "refused": total.refused, "screens": len(total.screens), "dialogs": len(total.overlays),
                   "actions": dict(total.actions), "failures": [str(f) for f in total.failures]})
    else:
        click.echo(total.summary())
        for f in total.failures:
            click.echo(f"\n{f}")
    if total.failures:
        raise UserError(f"{len(total.failures)} failure(s): the phone broke an invariant (details above)")
