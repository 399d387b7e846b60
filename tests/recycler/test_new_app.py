"""Recycling on an app that is not in the repository.

A small "Library" app (shelves of books; a book can be borrowed after a confirmation) is
defined here and installed on the virtual phone for the test; a task on it is mined with the
default search and the embedded offline agents, and the tree is recycled with the offline
filter, describer and judge.  Nothing in the recycler knows this app, its screens or its words:
what it keeps must still be multi-step, and correct by the ground-truth rule.
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from environments.phone import TASKS, instantiate, reference_solution, ui  # noqa: E402
from environments.phone.app import App, Ctx  # noqa: E402
from environments.phone.apps import APPS  # noqa: E402
from environments.phone.tasks.base import TaskTemplate  # noqa: E402
from evaluation.recycling import check  # noqa: E402
from m2store import Store  # noqa: E402
from miner import config as mconfig  # noqa: E402
from miner.search import SearchConfig  # noqa: E402
from miner.session import MiningSession  # noqa: E402
from recycler import events as recycling  # noqa: E402
from recycler.recycle import Recycler, TreeReader  # noqa: E402

SHELVES = {"Novels": ("The Quiet Harbour", "Northern Lights", "A Year of Rain"),
           "Science": ("Tiny Machines", "The Deep Ocean", "Star Maps"),
           "Cooking": ("Bread at Home", "Spice Routes")}


def _world(rng, data) -> dict:
    return {"borrowed": []}


def shelves(ctx: Ctx) -> ui.View:
    rows = tuple(ui.Row(name, sub=f"{len(books)} books", icon=name[0], on=ui.push("shelf", name=name), id="shelf")
                 for name, books in SHELVES.items())
    return ui.View("Library", body=rows, back=False)


def shelf(ctx: Ctx) -> ui.View:
    name = ctx.args["name"]
    rows = tuple(ui.Row(b, sub="on loan" if b in ctx.data["borrowed"] else "available", icon=b[0],
                        on=ui.push("book", title=b), id="book") for b in SHELVES[name])
    return ui.View(name, body=rows)


def book(ctx: Ctx) -> ui.View:
    title = ctx.args["title"]
    out = title in ctx.data["borrowed"]
    return ui.View(title, body=(ui.Text(title, "title"), ui.Text("On loan to you" if out else "Available", "body"),
                                ui.Button("Borrow", ui.overlay("confirm", title=title), id="borrow",
                                          enabled=not out)))


def confirm(ctx: Ctx) -> ui.Dialog:
    title = ctx.args["title"]
    return ui.Dialog("Borrow this book?", f"\u201c{title}\u201d is due back in 3 weeks.",
                     buttons=(ui.Button("Cancel", ui.DISMISS, "text", id="cancel"),
                              ui.Button("Borrow", ui.call("borrow", title=title), id="ok")))


def borrow(ctx: Ctx, title: str) -> None:
    ctx.data["borrowed"].append(title)
    ctx.effect("borrow", f"{title} borrowed", title=title)
    ctx.toast("Borrowed")


LIBRARY = App(id="library", name="Library", letter="L", color="blue", start="shelves",
              screens={"shelves": shelves, "shelf": shelf, "book": book},
              overlays={"confirm": confirm}, handlers={"borrow": borrow}, world=_world)


def _borrow_solve(d, p):
    d.open("Library")
    d.tap(p["shelf"])
    d.tap(p["title"])
    d.tap("Borrow")
    d.tap("Borrow")


TEMPLATE = TaskTemplate(
    id="library.borrow", app="library", phrasings=("Borrow {title} from the {shelf} shelf",),
    sample=lambda rng, world: (lambda s: {"shelf": s, "title": rng.choice(SHELVES[s])})(rng.choice(sorted(SHELVES))),
    check=lambda s, p: p["title"] in s["data"]["library"]["borrowed"], solve=_borrow_solve)


@pytest.fixture
def library(monkeypatch):
    """Install the app and its task template on the virtual phone for one test."""
    monkeypatch.setitem(APPS, LIBRARY.id, LIBRARY)
    monkeypatch.setitem(TASKS, TEMPLATE.id, TEMPLATE)
    yield


@pytest.mark.slow
def test_recycling_on_an_app_it_never_saw_keeps_correct_multi_step_paths(library, tmp_path):
    task = instantiate(TEMPLATE.id, 0)
    assert reference_solution(task)  # the app and its check work
    cfg = mconfig.MiningConfig()
    env = mconfig.build_environment(cfg)
    with Store.open(tmp_path / "store", create=True) as store:
        # the bench's search (bench/bench_recycle.py): K = 4, 40 iterations, depth 15
        result = MiningSession(store, env, mconfig.build_agents(cfg), SearchConfig(k=4), seed=0).mine(task)
        summary = Recycler(store).run()
        tree = store.fold(result.tree_id)
        state = recycling.fold(store.events(result.tree_id))
        reader = TreeReader(store, tree)
        rows = [(nid, intent, check(tree, nid, intent)) for nid, intent in sorted(state.recycled.items())]
    env.close()
    assert rows, f"nothing recycled: {summary.to_dict()}"
    wrong = [(nid, intent, v.why) for nid, intent, v in rows if not v.correct]
    assert not wrong, wrong
    assert any(tree.nodes[nid].depth >= 2 for nid, _, _ in rows), rows
    assert any(v.effects for _, _, v in rows), rows  # a borrowing, described from its toast
    # no one-step app opening is kept when a longer kept trajectory starts with it
    kept = [*tree.successes, *state.recycled]
    for nid, intent, _ in rows:
        if tree.nodes[nid].depth == 1 and reader.opening(nid):
            assert not any(len(tree.path_to(k)) > 2 and tree.path_to(k)[1] == nid for k in kept), intent
