"""The offline agents mine on an app that is not in the repository.

A small "Greenhouse" app (plants to water, with notes) is defined here, installed on the
virtual phone for the test, and two of its tasks are mined with the default search and the
embedded offline agents.  Nothing in the agents knows this app, its screens or its words.
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from environments.phone import (  # noqa: E402
    TASKS,
    instantiate,
    reference_solution,
    ui,  # noqa: E402
)
from environments.phone.app import App, Ctx  # noqa: E402
from environments.phone.apps import APPS  # noqa: E402
from environments.phone.tasks.base import TaskTemplate, norm  # noqa: E402
from evaluation.ground_truth import confirmed  # noqa: E402
from m2store import Store  # noqa: E402
from miner import config as mconfig  # noqa: E402
from miner.search import SearchConfig  # noqa: E402
from miner.session import MiningSession  # noqa: E402

PLANTS = ("Fern", "Cactus", "Orchid", "Basil", "Monstera", "Aloe")


def _world(rng, data) -> dict:
    return {"plants": [{"name": p, "watered": False, "note": ""} for p in PLANTS]}


def _plant(ctx: Ctx) -> dict:
    return next(p for p in ctx.data["plants"] if p["name"] == ctx.args["name"])


def garden(ctx: Ctx) -> ui.View:
    rows = tuple(ui.Row(p["name"], sub="watered today" if p["watered"] else "thirsty", icon=p["name"][0],
                        color="green", on=ui.push("plant", name=p["name"]), id="plant") for p in ctx.data["plants"])
    return ui.View("Greenhouse", body=rows, back=False)


def plant(ctx: Ctx) -> ui.View:
    p = _plant(ctx)
    return ui.View(p["name"], body=(ui.Text(p["name"], "title"),
                                    ui.Text("Watered today" if p["watered"] else "Not watered yet", "body"),
                                    ui.Text(p["note"] or "No notes", "caption"),
                                    ui.Buttons((ui.Button("Water", ui.call("water", name=p["name"]), id="water"),
                                                ui.Button("Write a note", ui.push("note", name=p["name"]),
                                                          "outlined", id="write")))))


def note(ctx: Ctx) -> ui.View:
    return ui.View("Plant note", body=(ui.Field("text", "Note"),),
                   footer=(ui.Button("Save", ui.call("save", name=ctx.args["name"]), id="save"),))


def water(ctx: Ctx, name: str) -> None:
    next(p for p in ctx.data["plants"] if p["name"] == name)["watered"] = True
    ctx.effect("plant_watered", f"{name} watered", name=name)
    ctx.toast(f"{name} watered")


def save(ctx: Ctx, name: str) -> None:
    next(p for p in ctx.data["plants"] if p["name"] == name)["note"] = ctx.field("text").strip()
    ctx.effect("plant_note", f"note on {name}", name=name)
    ctx.pop()


GREENHOUSE = App(id="greenhouse", name="Greenhouse", letter="G", color="green", start="garden",
                 screens={"garden": garden, "plant": plant, "note": note},
                 handlers={"water": water, "save": save}, world=_world)


def _plants(state) -> list[dict]:
    return state["data"]["greenhouse"]["plants"]


def _water_solve(d, p):
    d.tap(p["plant"])
    d.tap("Water")


def _note_solve(d, p):
    d.tap(p["plant"])
    d.tap("Write a note")
    d.fill("Note", p["note"])
    d.tap("Save")


TEMPLATES = (
    TaskTemplate(id="greenhouse.water", app="greenhouse", start="greenhouse",
                 phrasings=("Water the {plant}", "Give the {plant} some water"),
                 sample=lambda rng, world: {"plant": rng.choice(PLANTS[2:])},
                 check=lambda s, p: any(x["name"] == p["plant"] and x["watered"] for x in _plants(s)),
                 solve=_water_solve),
    TaskTemplate(id="greenhouse.note", app="greenhouse", start="greenhouse",
                 phrasings=('Add the note "{note}" to the {plant}',),
                 sample=lambda rng, world: {"plant": rng.choice(PLANTS[2:]),
                                            "note": rng.choice(("needs more sun", "repot in spring"))},
                 check=lambda s, p: any(x["name"] == p["plant"] and norm(x["note"]) == norm(p["note"])
                                        for x in _plants(s)),
                 solve=_note_solve),
)


@pytest.fixture
def greenhouse(monkeypatch):
    """Install the app and its task templates on the virtual phone for one test."""
    monkeypatch.setitem(APPS, GREENHOUSE.id, GREENHOUSE)
    for t in TEMPLATES:
        monkeypatch.setitem(TASKS, t.id, t)
    yield


@pytest.mark.slow
@pytest.mark.parametrize("template", [t.id for t in TEMPLATES])
def test_offline_agents_mine_a_task_on_an_app_they_never_saw(greenhouse, tmp_path, template):
    task = instantiate(template, 0)
    assert reference_solution(task)  # the app and its check work
    cfg = mconfig.MiningConfig()
    env = mconfig.build_environment(cfg)
    with Store.open(tmp_path / "store", create=True) as store:
        # the search the offline agents were measured with (bench/bench_mining.py): K = 4, the
        # default c (issue 15's sweep); at K = 6 the note is not mined in 40 iterations (issue 13)
        session = MiningSession(store, env, mconfig.build_agents(cfg), SearchConfig(k=4), seed=0)
        result = session.mine(task)
        state = store.fold(result.tree_id)
    assert result.success, f"no success mined for {task.intent!r}"
    assert all(confirmed(state, nid, task) for nid in state.successes), "the judge called a wrong path a success"
