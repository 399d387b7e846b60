"""Notes: a list with pinned notes first, a note page, an editor, long-press pin/delete."""

from __future__ import annotations

from environments.phone import catalog, ui
from environments.phone.app import App, Ctx


def world(rng, data) -> dict:
    """The notes for a seed: five catalog notes, none pinned."""
    seeds = rng.sample(catalog.NOTE_SEEDS, 5)
    return {"notes": [{"id": i, "title": t, "body": b, "pinned": False} for i, (t, b) in enumerate(seeds)],
            "next_id": 10}


def _note(ctx: Ctx, nid: int) -> dict | None:
    return next((n for n in ctx.data["notes"] if n["id"] == nid), None)


def _row(n: dict) -> ui.Row:
    return ui.Row(n["title"] or "Untitled", sub=n["body"], icon=n["title"][:1] or "N", color="yellow",
                  on=ui.push("note", id=n["id"]), long=ui.overlay("note_menu", id=n["id"]), id="note")


def note_list(ctx: Ctx) -> ui.View:
    """The list screen: pinned notes first, then the others, and New note."""
    notes = ctx.data["notes"]
    pinned = [n for n in notes if n["pinned"]]
    body: list = []
    if pinned:
        body.append(ui.Section("Pinned"))
        body.extend(_row(n) for n in pinned)
        body.append(ui.Section("Others"))
    body.extend(_row(n) for n in notes if not n["pinned"])
    return ui.View("Notes", body=tuple(body) or (ui.Text("No notes", "caption"),), back=False,
                   fab=ui.Button("New note", ui.push("editor", id=None)))


def note(ctx: Ctx) -> ui.View:
    """A note's page: its title and text, Edit note and Delete note."""
    n = _note(ctx, ctx.args["id"])
    if n is None:
        return ui.View("Note", body=(ui.Text("This note was deleted.", "caption"),))
    return ui.View(n["title"] or "Untitled", body=(ui.Text(n["title"], "title"), ui.Text(n["body"] or " ", "body")),
                   actions=(ui.IconButton("Edit note", "E", ui.call("edit", id=n["id"])),
                            ui.IconButton("Delete note", "D", ui.overlay("confirm_delete", id=n["id"]))))


def editor(ctx: Ctx) -> ui.View:
    """The new or edit note screen: Title, Note, Save."""
    return ui.View("Edit note" if ctx.args.get("id") is not None else "New note",
                   body=(ui.Field("title", "Title"), ui.Field("body", "Note")),
                   footer=(ui.Button("Save", ui.call("save"), id="save"),))


def note_menu(ctx: Ctx) -> ui.Menu:
    """A note's long-press menu: Pin or Unpin, Delete."""
    n = _note(ctx, ctx.args["id"])
    pin = "Unpin" if n and n["pinned"] else "Pin"
    return ui.Menu(((pin, ui.call("pin", id=ctx.args["id"])),
                    ("Delete", ui.overlay("confirm_delete", id=ctx.args["id"]))))


def confirm_delete(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks to confirm deleting a note."""
    n = _note(ctx, ctx.args["id"])
    return ui.Dialog("Delete note?", text=f"\"{n['title'] if n else 'This note'}\" will be deleted.",
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),
                              ui.Button("Delete", ui.call("delete", id=ctx.args["id"]), "danger", "delete")))


def edit(ctx: Ctx, id: int) -> None:
    """Open the editor on note ``id``, filled with its title and text."""
    n = _note(ctx, id)
    if n is not None:
        ctx.push("editor", fields={"title": n["title"], "body": n["body"]}, id=id)


def save(ctx: Ctx) -> None:
    """Create or update the editor's note (an empty one is discarded), record it and go back."""
    title, body = ctx.field("title").strip(), ctx.field("body").strip()
    if not title and not body:
        ctx.toast("Empty note discarded")
        ctx.pop()
        return
    nid = ctx.frame["args"].get("id")
    if nid is None:
        n = {"id": ctx.data["next_id"], "title": title, "body": body, "pinned": False}
        ctx.data["next_id"] += 1
        ctx.data["notes"].insert(0, n)
        ctx.effect("note_created", f"note {title or 'Untitled'} created", title=title, body=body)
    else:
        n = _note(ctx, nid)
        if n is None:
            return
        n.update(title=title, body=body)
        ctx.effect("note_edited", f"note {title} edited", id=nid, title=title, body=body)
    ctx.pop()


def pin(ctx: Ctx, id: int) -> None:
    """Pin note ``id``, or unpin it, and record the effect."""
    ctx.dismiss()
    n = _note(ctx, id)
    if n is not None:
        n["pinned"] = not n["pinned"]
        ctx.effect("note_pinned", f"note {n['title']} {'pinned' if n['pinned'] else 'unpinned'}", title=n["title"],
                   value=n["pinned"])


def delete(ctx: Ctx, id: int) -> None:
    """Delete note ``id``, record the effect, and leave its page if it is open."""
    ctx.dismiss()
    n = _note(ctx, id)
    if n is None:
        return
    ctx.data["notes"].remove(n)
    ctx.effect("note_deleted", f"note {n['title']} deleted", title=n["title"])
    if ctx.frame and ctx.frame["screen"] == "note":
        ctx.pop()


APP = App(
    id="notes", name="Notes", letter="N", color="yellow", start="list",
    screens={"list": note_list, "note": note, "editor": editor},
    overlays={"note_menu": note_menu, "confirm_delete": confirm_delete},
    handlers={"edit": edit, "save": save, "pin": pin, "delete": delete},
    world=world,
)
