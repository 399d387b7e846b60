"""Calendar: a week agenda, events with date and time pickers (dialogs), guests, deletion."""

from __future__ import annotations

from environments.phone import catalog, ui
from environments.phone.app import App, Ctx


def world(rng, data) -> dict:
    """The calendar's data for a seed: a week of days from a random date and five events in it."""
    wd, month, day = rng.randrange(7), rng.randrange(12), rng.randint(1, 20)
    days = [f"{catalog.WEEKDAYS[(wd + i) % 7]}, {day + i} {catalog.MONTHS[month]}" for i in range(7)]
    titles = rng.sample(catalog.EVENT_TITLES, 5)
    events = [{"id": i, "title": t, "day": rng.randrange(7), "time": rng.choice(catalog.TIMES), "guests": [],
               "location": ""} for i, t in enumerate(titles)]
    return {"today": days[0], "days": days, "events": events, "next_id": 10}


def _event(ctx: Ctx, eid: int) -> dict | None:
    return next((e for e in ctx.data["events"] if e["id"] == eid), None)


def agenda(ctx: Ctx) -> ui.View:
    """The agenda screen: each day of the week with its events by time, and New event."""
    d = ctx.data
    body: list = []
    for i, label in enumerate(d["days"]):
        body.append(ui.Section("Today - " + label if i == 0 else label))
        for e in sorted((e for e in d["events"] if e["day"] == i), key=lambda e: e["time"]):
            body.append(ui.Row(e["title"], sub=e["time"] + (f" - {e['location']}" if e["location"] else ""),
                               icon=e["title"][:1], color="indigo", on=ui.push("event", id=e["id"]),
                               long=ui.overlay("event_menu", id=e["id"]), id="event"))
    return ui.View("Calendar", body=tuple(body), back=False, fab=ui.Button("New event", ui.call("new")))


def form(ctx: Ctx) -> ui.View:
    """The new or edit event form: title, date and time pickers, guests, location, Save."""
    a = ctx.args
    d = ctx.data
    title = "Edit event" if a.get("id") is not None else "New event"
    return ui.View(title, body=(
        ui.Field("title", "Add title"),
        ui.Row("Date", sub=d["days"][a.get("day", 0)], on=ui.overlay("pick_day"), id="date"),
        ui.Row("Time", sub=a.get("time", "09:00"), on=ui.overlay("pick_time"), id="time"),
        ui.Field("guests", "Add guests (names, comma separated)"),
        ui.Field("location", "Add location"),
    ), footer=(ui.Button("Save", ui.call("save"), id="save"),))


def event(ctx: Ctx) -> ui.View:
    """An event's page: its title, day and time, guests, location (opens Maps), Edit and Delete."""
    e = _event(ctx, ctx.args["id"])
    if e is None:
        return ui.View("Event", body=(ui.Text("This event was deleted.", "caption"),))
    body = [ui.Text(e["title"], "title"), ui.Text(f"{ctx.data['days'][e['day']]} at {e['time']}", "body")]
    if e["guests"]:
        body.append(ui.Text("Guests: " + ", ".join(e["guests"]), "caption"))
    if e["location"]:
        body.append(ui.Row(e["location"], sub="Location", on=ui.launch("maps", "results", q=e["location"]),
                           id="location"))
    body.append(ui.Buttons((ui.Button("Edit", ui.call("edit", id=e["id"]), "outlined", "edit"),
                            ui.Button("Delete", ui.overlay("confirm_delete", id=e["id"]), "danger", "delete"))))
    return ui.View(e["title"], body=tuple(body))


def pick_day(ctx: Ctx) -> ui.Dialog:
    """The date picker dialog: the week's days."""
    return ui.Dialog("Select date", body=tuple(
        ui.Row(label, on=ui.call("set_day", day=i), id="day") for i, label in enumerate(ctx.data["days"])),
        buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),))


def pick_time(ctx: Ctx) -> ui.Dialog:
    """The time picker dialog: the catalog's times."""
    return ui.Dialog("Select time", body=tuple(ui.Row(t, on=ui.call("set_time", time=t), id="time_option")
                                               for t in catalog.TIMES),
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),))


def event_menu(ctx: Ctx) -> ui.Menu:
    """An event's long-press menu: Edit, Duplicate, Delete."""
    eid = ctx.args["id"]
    return ui.Menu((("Edit", ui.call("edit", id=eid)), ("Duplicate", ui.call("duplicate", id=eid)),
                    ("Delete", ui.overlay("confirm_delete", id=eid))))


def confirm_delete(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks to confirm deleting an event."""
    e = _event(ctx, ctx.args["id"])
    return ui.Dialog("Delete event?", text=f"\"{e['title'] if e else 'This event'}\" will be removed.",
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),
                              ui.Button("Delete", ui.call("delete", id=ctx.args["id"]), "danger", "delete")))


# -- handlers ---------------------------------------------------------------------------
def new(ctx: Ctx) -> None:
    """Open an empty event form (today, 09:00)."""
    ctx.push("form", id=None, day=0, time="09:00")


def edit(ctx: Ctx, id: int) -> None:
    """Open the form of event ``id``, filled with its title, guests and location."""
    ctx.dismiss()
    e = _event(ctx, id)
    if e is not None:
        ctx.push("form", fields={"title": e["title"], "guests": ", ".join(e["guests"]), "location": e["location"]},
                 id=id, day=e["day"], time=e["time"])


def set_day(ctx: Ctx, day: int) -> None:
    """Set the form's day to ``day`` and close the picker."""
    ctx.dismiss()
    ctx.frame["args"]["day"] = day


def set_time(ctx: Ctx, time: str) -> None:
    """Set the form's time to ``time`` and close the picker."""
    ctx.dismiss()
    ctx.frame["args"]["time"] = time


def save(ctx: Ctx) -> None:
    """Create or update the form's event (a title is required), record the effect and go back."""
    a = ctx.frame["args"]
    title = ctx.field("title").strip()
    if not title:
        ctx.toast("Add a title first")
        return
    guests = [g.strip() for g in ctx.field("guests").split(",") if g.strip()]
    values = {"title": title, "day": a.get("day", 0), "time": a.get("time", "09:00"), "guests": guests,
              "location": ctx.field("location").strip()}
    d = ctx.data
    if a.get("id") is None:
        e = {"id": d["next_id"], **values}
        d["next_id"] += 1
        d["events"].append(e)
        ctx.effect("event_created", f"event {title} created on {d['days'][values['day']]} at {values['time']}",
                   **values, date=d["days"][values["day"]])
    else:
        e = _event(ctx, a["id"])
        if e is None:
            return
        e.update(values)
        ctx.effect("event_edited", f"event {title} edited", id=e["id"], **values)
    ctx.pop()
    ctx.toast("Event saved")


def delete(ctx: Ctx, id: int) -> None:
    """Delete event ``id``, record the effect, and leave its page if it is open."""
    ctx.dismiss()
    e = _event(ctx, id)
    if e is None:
        return
    ctx.data["events"].remove(e)
    ctx.effect("event_deleted", f"event {e['title']} deleted", title=e["title"])
    if ctx.frame and ctx.frame["screen"] == "event":
        ctx.pop()


def duplicate(ctx: Ctx, id: int) -> None:
    """Add a copy of event ``id`` and record it as an event created."""
    ctx.dismiss()
    e = _event(ctx, id)
    if e is not None:
        copy = {**e, "id": ctx.data["next_id"], "guests": list(e["guests"])}
        ctx.data["next_id"] += 1
        ctx.data["events"].append(copy)
        ctx.effect("event_created", f"event {e['title']} duplicated", title=e["title"], day=e["day"],
                   time=e["time"], guests=list(e["guests"]), location=e["location"])


APP = App(
    id="calendar", name="Calendar", letter="31", color="indigo", start="agenda",
    screens={"agenda": agenda, "form": form, "event": event},
    overlays={"pick_day": pick_day, "pick_time": pick_time, "event_menu": event_menu,
              "confirm_delete": confirm_delete},
    handlers={"new": new, "edit": edit, "set_day": set_day, "set_time": set_time, "save": save, "delete": delete,
              "duplicate": duplicate},
    world=world,
)
