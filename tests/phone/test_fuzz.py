"""No sequence of actions breaks the phone: the force-stop crash (issue 12), the random-walk
fuzz harness over every app and over an app declared here, and a hypothesis property."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from environments.phone import TASKS, VirtualPhone, instantiate, list_apps, ui
from environments.phone.app import App, Ctx
from environments.phone.apps import APPS, installed
from environments.phone.apps import settings as settings_app
from environments.phone.fuzz import fuzz, fuzz_many
from m2core.actions import Action


def _tap(phone, label, how="click"):
    el = next(e for e in phone.elements()
              if e.label == label and (e.long_clickable if how == "long_press" else e.clickable))
    extra = {"time": 1.0} if how == "long_press" else {}
    result = phone.execute(Action(action=how, coordinate=el.center, **extra))
    assert result.ok, result.error


def test_force_stop_of_the_foreground_app_returns_to_the_launcher():
    """Long-press Settings on the home screen, App info, Force stop: Settings stops itself."""
    phone = VirtualPhone()
    phone.reset(None)
    _tap(phone, "Settings", "long_press")
    _tap(phone, "App info")
    assert phone.foreground == "settings"
    _tap(phone, "Force stop")
    assert phone.foreground == "launcher" and "settings" not in phone.ground_truth.state()["stacks"]
    assert phone.invariants() == []
    assert "App stopped" in phone.observe().screen_text()
    assert phone.ground_truth.effects[-1]["kind"] == "app_stopped"
    _tap(phone, "Settings")  # it starts again from its first screen
    assert phone.foreground == "settings" and phone.ground_truth.state()["stacks"]["settings"][-1]["screen"] == "main"


def test_force_stop_of_another_app_keeps_the_screen():
    phone = VirtualPhone()
    phone.reset(None)
    assert phone.execute(Action(action="open", text="Maps")).ok
    assert phone.execute(Action(action="system_button", button="Home")).ok
    _tap(phone, "Maps", "long_press")
    _tap(phone, "App info")
    _tap(phone, "Force stop")
    assert phone.foreground == "settings" and "maps" not in phone.ground_truth.state()["stacks"]
    assert phone.invariants() == []


def test_a_short_walk_over_every_app_breaks_nothing():
    report = fuzz(seed=0, steps=1_200)
    assert report.ok, "\n\n".join(map(str, report.failures[:3]))
    assert report.steps >= 1_200 and report.restarts > 3
    assert {app for app, _ in report.screens} == set(APPS)  # every app was reached
    assert report.refused > 0  # off-screen taps, typing without a field, unknown apps: refused, not crashes
    assert set(report.actions) >= {"tap", "tap_anywhere", "long_press", "swipe", "type", "key", "button", "wait",
                                   "open"}


# -- an app declared in a test ---------------------------------------------------------
def _quiz_world(rng, data):
    return {"score": 0, "answers": [], "level": rng.randint(1, 3)}


def _quiz_home(ctx: Ctx) -> ui.View:
    d = ctx.data
    return ui.View("Quiz", back=False, menu="quiz_menu", body=(
        ui.Text(f"Score {d['score']} at level {d['level']}", "title"),
        ui.Field("answer", "Your answer", submit=ui.call("answer")),
        ui.Button("Submit", ui.call("answer"), id="submit"),
        ui.Row("Rules", on=ui.push("rules"), long=ui.overlay("quiz_menu")),
        *(ui.Row(f"Question {i}", sub=f"{i * 10} points", on=ui.push("question", n=i)) for i in range(14)),
    ))


def _quiz_question(ctx: Ctx) -> ui.View:
    n = ctx.args["n"]
    return ui.View(f"Question {n}", body=(
        ui.Text(f"What is {n} + {n}?"),
        ui.Buttons((ui.Button(str(2 * n), ui.call("right", n=n), id="right"),
                    ui.Button(str(2 * n + 1), ui.call("wrong"), "outlined", "wrong"))),
        ui.Button("Share", ui.launch("messages", "compose"), "text", "share"),  # an app this phone lacks
        ui.Button("Next", ui.replace("question", n=n + 1) if n < 20 else ui.POP, id="next"),
    ))


def _quiz_rules(ctx: Ctx) -> ui.View:
    return ui.View("Rules", body=(ui.Text("Answer quickly."), ui.Button("Reset score", ui.overlay("confirm"))))


def _quiz_menu(ctx: Ctx) -> ui.Menu:
    return ui.Menu((("Rules", ui.push("rules")), ("Settings", ui.launch("settings", "app_info", app="quiz"))))


def _quiz_confirm(ctx: Ctx) -> ui.Dialog:
    return ui.Dialog("Reset the score?", buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),
                                                  ui.Button("Reset", ui.call("reset"), id="ok")))


def _answer(ctx: Ctx) -> None:
    text = ctx.field("answer").strip()
    if text:
        ctx.data["answers"].append(text)
        ctx.set_field("answer", "")
        ctx.toast("Answer saved")


def _right(ctx: Ctx, n: int) -> None:
    ctx.data["score"] += n
    ctx.effect("quiz_answered", f"question {n} right", n=n)
    ctx.pop()


def _reset(ctx: Ctx) -> None:
    ctx.dismiss()
    ctx.data["score"] = 0


QUIZ = App(id="quiz", name="Quiz", letter="Q", color="green", start="home",
           screens={"home": _quiz_home, "question": _quiz_question, "rules": _quiz_rules},
           overlays={"quiz_menu": _quiz_menu, "confirm": _quiz_confirm},
           handlers={"answer": _answer, "right": _right, "wrong": lambda ctx: ctx.toast("Try again"),
                     "reset": _reset},
           loading={"question": 1.5}, world=_quiz_world)


@pytest.mark.slow  # fast siblings stay in the fast tier
def test_the_harness_walks_an_app_declared_in_a_test():
    phone = VirtualPhone(apps=[QUIZ])
    assert list(phone.apps) == ["calendar", "launcher", "settings", "quiz"]  # system apps and what they need
    report = fuzz([QUIZ], seed=1, steps=1_500)
    assert report.ok, "\n\n".join(map(str, report.failures[:3]))
    assert report.apps == ["calendar", "quiz", "settings"]
    assert {s for app, s in report.screens if app == "quiz"} == {"home", "question", "rules"}
    assert {o for app, o in report.overlays if app == "quiz"} == {"quiz_menu", "confirm"}


def _stop_myself(ctx: Ctx) -> None:
    ctx.state["stacks"].pop(ctx.app_id, None)  # what Settings' force-stop did before issue 12


@pytest.mark.slow  # fast siblings stay in the fast tier
def test_the_harness_finds_a_planted_crash_and_says_how_to_reach_it():
    buggy = dataclasses.replace(QUIZ, handlers={**QUIZ.handlers, "reset": _stop_myself})
    report = fuzz([buggy], seed=0, steps=3_000, max_failures=1)
    assert not report.ok
    failure = report.failures[0]
    assert failure.problem.startswith("execute raised AssertionError") and "_build" in failure.traceback
    assert failure.action == failure.trail[-1]
    # the failure is reproducible from what it reports: its start, then its steps
    phone = VirtualPhone(540, 1200, failure.seed, apps=[buggy])
    phone.reset_state(failure.task)
    for step in failure.trail[:-1]:
        phone.execute(step)
    with pytest.raises(AssertionError):
        phone.execute(failure.action)


@pytest.mark.slow
def test_the_fixed_settings_beside_the_old_force_stop():
    """The harness reaches issue 12's crash when Settings' old handler is put back."""
    def old_force_stop(ctx: Ctx, app: str) -> None:
        ctx.state["stacks"].pop(app, None)

    old = dataclasses.replace(settings_app.APP, handlers={**settings_app.APP.handlers, "force_stop": old_force_stop})
    assert installed([old])["settings"] is old
    for seed in range(8):  # it takes a few hundred steps on most seeds
        found = fuzz([old], seed=seed, steps=1_500, max_failures=1).failures
        if found:
            break
    assert found and found[0].problem.startswith("execute raised AssertionError")
    assert fuzz([settings_app.APP], seed=seed, steps=1_500).ok  # the fixed one, on the same walk


@pytest.mark.slow
def test_fifty_thousand_steps_over_every_app_break_nothing(capsys):
    report = fuzz_many(seeds=range(1, 6), steps=9_000)
    report.merge(fuzz(seed=6, steps=5_000, width=1080, height=2400))
    assert report.steps >= 50_000
    assert report.ok, "\n\n".join(map(str, report.failures[:3]))
    assert {app for app, _ in report.screens} == set(APPS)
    with capsys.disabled():
        print(f"\nfuzz: {report.summary()}")


# -- a property over short random sequences -------------------------------------------------
PHONE = VirtualPhone(seed=1)

point = st.tuples(st.integers(0, 1200), st.integers(0, 2600))
action = st.one_of(
    st.tuples(st.just("element"), st.integers(0, 200)),
    st.tuples(st.just("long"), st.integers(0, 200)),
    st.builds(lambda p: Action(action="click", coordinate=p), point),
    st.builds(lambda a, b: Action(action="swipe", coordinate=a, coordinate2=b), point, point),
    st.builds(lambda t: Action(action="type", text=t), st.text(min_size=1, max_size=12).filter(str.strip)),
    st.builds(lambda k: Action(action="key", text=k), st.sampled_from(
        ["enter", "back", "home", "del", "volume_up", "volume_down", "space", "menu", "x", "F13"])),
    st.builds(lambda b: Action(action="system_button", button=b), st.sampled_from(["Back", "Home", "Menu", "Enter"])),
    st.builds(lambda a: Action(action="open", text=a), st.sampled_from(list_apps() + ["nope"])),
    st.builds(lambda t: Action(action="wait", time=t), st.floats(0, 5)),
    st.just(Action(action="terminate", status="failure")),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(template=st.sampled_from(sorted(TASKS)), steps=st.lists(action, min_size=1, max_size=25))
def test_random_sequences_keep_invariants(template, steps):
    task = instantiate(template, 0)
    PHONE.reset_state(task)
    clock = PHONE.clock
    for step in steps:
        if isinstance(step, tuple):  # tap a real element: reaches deep screens more often
            els = [e for e in PHONE.elements() if (e.long_clickable if step[0] == "long" else e.clickable)]
            if not els:
                continue
            el = els[step[1] % len(els)]
            kind = "long_press" if step[0] == "long" else "click"
            step = Action(action=kind, coordinate=el.center, **({"time": 1.0} if kind == "long_press" else {}))
        before = PHONE.ground_truth.state()
        result = PHONE.execute(step)
        if not result.ok:
            assert result.error and PHONE.ground_truth.state() == before
        assert PHONE.clock >= clock
        clock = PHONE.clock
        assert PHONE.invariants() == []
    assert isinstance(PHONE.check(task), bool)


def test_m2_sim_fuzz(tmp_path):
    import json

    from click.testing import CliRunner

    from m2.cli import cli

    r = CliRunner().invoke(cli, ["sim", "fuzz", "--steps", "150", "--seed", "4", "--json"])
    assert r.exit_code == 0, r.output + r.stderr
    out = json.loads(r.output)
    assert out["steps"] >= 150 and out["seeds"] == [4] and out["failures"] == [] and "messages" in out["apps"]
    r = CliRunner().invoke(cli, ["sim", "fuzz", "--steps", "5", "--width", "100"])
    assert r.exit_code == 1 and r.stderr.strip() == "m2: screen must be between 320x480 and 4096x8192 pixels"
