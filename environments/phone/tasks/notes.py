"""Notes tasks: create, pin, delete."""

from __future__ import annotations

from environments.phone.tasks.base import TaskTemplate, norm

NEW = (("Call plumber", "Ask about the kitchen sink on Monday"), ("Trip ideas", "Lisbon, Porto, Madeira"),
       ("Birthday list", "Balloons, cake, candles"), ("Meeting agenda", "Budget, hiring, roadmap"),
       ("Garden", "Water the tomatoes every morning"))


def notes(state) -> list[dict]:
    """The notes in ``state``."""
    return state["data"]["notes"]["notes"]


def _new_sample(rng, world):
    title, body = rng.choice(NEW)
    return {"title": title, "body": body}


def _new_solve(d, p):
    d.open("Notes")
    d.tap("New note")
    d.fill("Title", p["title"])
    d.fill("Note", p["body"])
    d.tap("Save")


def _existing_sample(rng, world):
    n = rng.choice(world["notes"]["notes"])
    return {"title": n["title"], "id": n["id"]}


def _pin_solve(d, p):
    d.open("Notes")
    d.long_press(p["title"])
    d.tap("Pin")


def _delete_solve(d, p):
    d.open("Notes")
    d.long_press(p["title"])
    d.tap("Delete")
    d.tap("Delete")


TEMPLATES = [
    TaskTemplate(
        id="notes.create_note", app="notes",
        phrasings=("Write a note titled \"{title}\" saying {body}", "Create a note {title}: {body}",
                   "Jot down a note called {title} with the text \"{body}\""),
        sample=_new_sample,
        check=lambda s, p: any(norm(n["title"]) == norm(p["title"]) and norm(n["body"]) == norm(p["body"])
                               for n in notes(s)),
        solve=_new_solve),
    TaskTemplate(
        id="notes.pin_note", app="notes",
        phrasings=("Pin the note {title}", "Keep my {title} note at the top", "Pin \"{title}\" in Notes"),
        sample=_existing_sample, check=lambda s, p: any(n["id"] == p["id"] and n["pinned"] for n in notes(s)),
        solve=_pin_solve),
    TaskTemplate(
        id="notes.delete_note", app="notes",
        phrasings=("Delete the note {title}", "Remove my {title} note", "Throw away the \"{title}\" note"),
        sample=_existing_sample, check=lambda s, p: not any(n["id"] == p["id"] for n in notes(s)),
        solve=_delete_solve),
]
