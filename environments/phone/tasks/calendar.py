"""Calendar tasks: create events (with date and time pickers, guests, a place), delete, reschedule."""

from __future__ import annotations

from environments.phone import catalog
from environments.phone.tasks.base import TaskTemplate, norm

TITLES = ("Dentist", "Team sync", "Gym session", "Call with Mum", "Haircut", "Pick up parcel", "Budget review",
          "Movie night")


def events(state) -> list[dict]:
    """The calendar's events in ``state``."""
    return state["data"]["calendar"]["events"]


def _new_sample(rng, world):
    days = world["calendar"]["days"]
    day = rng.randrange(1, 7)
    people = world["contacts"]["people"]
    guest = rng.choice(people)["first"]
    return {"title": rng.choice(TITLES), "day": day, "date": days[day], "time": rng.choice(catalog.TIMES[1:]),
            "guest": guest, "place": rng.choice(catalog.PLACES)[0]}


def _match(e, p) -> bool:
    return norm(e["title"]) == norm(p["title"]) and e["day"] == p["day"] and e["time"] == p["time"]


def _create_solve(d, p, extra: bool):
    d.open("Calendar")
    d.tap("New event")
    d.fill("Add title", p["title"])
    d.tap("Date")
    d.tap(p["date"])
    d.tap("Time")
    d.tap(p["time"])
    if extra:
        d.fill("Add guests (names, comma separated)", p["guest"])
        d.fill("Add location", p["place"])
    d.tap("Save")


def _extra_check(state, p) -> bool:
    return any(_match(e, p) and norm(p["guest"]) in [norm(g) for g in e["guests"]] and
               norm(e["location"]) == norm(p["place"]) for e in events(state))


def _existing_sample(rng, world):
    e = rng.choice(world["calendar"]["events"])
    new_time = rng.choice([t for t in catalog.TIMES if t != e["time"]])
    return {"title": e["title"], "id": e["id"], "time": new_time, "date": world["calendar"]["days"][e["day"]]}


def _delete_solve(d, p):
    d.open("Calendar")
    d.tap(p["title"])
    d.tap("Delete")
    d.tap("Delete")


def _move_solve(d, p):
    d.open("Calendar")
    d.tap(p["title"])
    d.tap("Edit")
    d.tap("Time")
    d.tap(p["time"])
    d.tap("Save")


TEMPLATES = [
    TaskTemplate(
        id="calendar.create_event", app="calendar",
        phrasings=("Add \"{title}\" to my calendar on {date} at {time}", "Create an event {title} for {date}, {time}",
                   "Schedule {title} on {date} at {time}", "Put {title} in the calendar: {date}, {time}"),
        sample=_new_sample, check=lambda s, p: any(_match(e, p) for e in events(s)),
        solve=lambda d, p: _create_solve(d, p, False)),
    TaskTemplate(
        id="calendar.create_event_with_guest", app="calendar",
        phrasings=("Schedule {title} on {date} at {time} at {place} and invite {guest}",
                   "Create a calendar event {title} ({date}, {time}) with {guest} as a guest, location {place}",
                   "Invite {guest} to {title} at {place} on {date} at {time}"),
        sample=_new_sample, check=_extra_check, solve=lambda d, p: _create_solve(d, p, True)),
    TaskTemplate(
        id="calendar.delete_event", app="calendar",
        phrasings=("Delete the event {title} from my calendar", "Cancel {title} on {date}",
                   "Remove \"{title}\" from the calendar"),
        sample=_existing_sample, check=lambda s, p: not any(e["id"] == p["id"] for e in events(s)),
        solve=_delete_solve),
    TaskTemplate(
        id="calendar.reschedule_event", app="calendar",
        phrasings=("Move {title} to {time}", "Reschedule {title} on {date} to {time}",
                   "Change the time of {title} to {time}"),
        sample=_existing_sample,
        check=lambda s, p: any(e["id"] == p["id"] and e["time"] == p["time"] for e in events(s)),
        solve=_move_solve),
]
