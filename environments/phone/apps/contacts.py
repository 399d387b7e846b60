"""Contacts: an alphabetical, filterable list; details that lead to Messages, Mail and Maps."""

from __future__ import annotations

from environments.phone import catalog, ui
from environments.phone.app import App, Ctx

FORM = (("first", "First name"), ("last", "Last name"), ("phone", "Phone"), ("email", "Email"),
        ("company", "Company"), ("address", "Address"))
COLORS = ("blue", "green", "orange", "purple", "teal", "pink", "red", "indigo", "brown")
COMPANIES = ("Acme Corp", "Globex", "Initech", "Umbrella Ltd", "Stark Industries", "")


def world(rng, data) -> dict:
    """The contacts for a seed: 18 catalog people with phone, e-mail, address and company, two favourites."""
    picks = rng.sample(range(len(catalog.PEOPLE)), 18)
    people = []
    for i in picks:
        first, last = catalog.PEOPLE[i]
        people.append({"id": i, "first": first, "last": last, "phone": catalog.person_phone(i),
                       "email": catalog.person_email(first, last),
                       "address": catalog.street_address(rng.randint(2, 98), rng.choice(catalog.STREETS)),
                       "company": rng.choice(COMPANIES), "fav": False})
    for p in rng.sample(people, 2):
        p["fav"] = True
    people.sort(key=lambda p: (p["first"], p["last"]))
    return {"people": people, "next_id": 100}


def full_name(p: dict) -> str:
    """The contact's first and last name."""
    return f"{p['first']} {p['last']}".strip()


def find(data: dict, name: str) -> dict | None:
    """A contact by first name or full name (case-insensitive)."""
    key = name.strip().casefold()
    for p in data["people"]:
        if key in (p["first"].casefold(), full_name(p).casefold()):
            return p
    return None


def _by_id(ctx: Ctx, cid: int) -> dict | None:
    return next((p for p in ctx.data["people"] if p["id"] == cid), None)


def _row(p: dict) -> ui.Row:
    name = full_name(p)
    return ui.Row(name, icon=p["first"][:1], color=COLORS[p["id"] % len(COLORS)],
                  on=ui.push("detail", id=p["id"]), long=ui.overlay("contact_menu", id=p["id"]), id="contact")


def contact_list(ctx: Ctx) -> ui.View:
    """The list screen: favourites, then contacts by initial, filtered by the search field."""
    q = ctx.field("q").strip().casefold()
    people = [p for p in ctx.data["people"] if not q or q in full_name(p).casefold()]
    body: list = []
    favs = [p for p in people if p["fav"]]
    if favs and not q:
        body.append(ui.Section("Favourites"))
        body.extend(_row(p) for p in favs)
    letter = None
    for p in people:
        if p["first"][:1].upper() != letter:
            letter = p["first"][:1].upper()
            body.append(ui.Section(letter))
        body.append(_row(p))
    if not people:
        body.append(ui.Text(f"No contacts match \"{ctx.field('q')}\"", "caption"))
    return ui.View("Contacts", header=(ui.Field("q", "Search contacts"),), body=tuple(body), back=False,
                   fab=ui.Button("Create contact", ui.call("new")), menu="list_menu")


def detail(ctx: Ctx) -> ui.View:
    """A contact's page: name and company, Message, Email, Share, phone, e-mail, address, Favourite."""
    p = _by_id(ctx, ctx.args["id"])
    if p is None:
        return ui.View("Contact", body=(ui.Text("This contact was deleted.", "caption"),))
    cid = p["id"]
    body = (
        ui.Row(full_name(p), sub=p["company"] or "No company", icon=p["first"][:1],
               color=COLORS[cid % len(COLORS)], id="name"),
        ui.Buttons((ui.Button("Message", ui.launch("messages", "chat", name=p["first"]), id="message"),
                    ui.Button("Email", ui.call("email", id=cid), "outlined", "email_button"),
                    ui.Button("Share", ui.call("share", id=cid), "outlined", "share"))),
        ui.Row(p["phone"], sub="Mobile", on=ui.launch("messages", "chat", name=p["first"]), id="phone"),
        ui.Row(p["email"] or "No email", sub="Email", on=ui.call("email", id=cid) if p["email"] else None,
               id="email"),
        ui.Row(p["address"] or "No address", sub="Home address",
               on=ui.launch("maps", "results", q=p["address"]) if p["address"] else None, id="address"),
        ui.Row("Favourite", sub="Shown at the top of your contacts", checked=p["fav"],
               on=ui.call("fav", id=cid), id="favourite"),
    )
    return ui.View(full_name(p), body=body, actions=(ui.IconButton("Edit contact", "E", ui.call("edit", id=cid)),),
                   menu="detail_menu")


def form(ctx: Ctx) -> ui.View:
    """The create or edit contact form: name, phone, e-mail, company, address, Save."""
    title = "Edit contact" if ctx.args.get("id") is not None else "Create contact"
    fields = tuple(ui.Field(fid, hint) for fid, hint in FORM)
    return ui.View(title, body=fields, footer=(ui.Button("Save", ui.call("save", id=ctx.args.get("id")), id="save"),))


def contact_menu(ctx: Ctx) -> ui.Menu:
    """A contact's long-press menu: Call, (un)favourite, Share, Delete."""
    cid = ctx.args["id"]
    p = _by_id(ctx, cid)
    fav = "Remove from favourites" if p and p["fav"] else "Add to favourites"
    return ui.Menu((("Call", ui.call("dial", id=cid)), (fav, ui.call("fav", id=cid)),
                    ("Share", ui.call("share", id=cid)), ("Delete", ui.overlay("confirm_delete", id=cid))))


def detail_menu(ctx: Ctx) -> ui.Menu:
    """The contact page's overflow menu: Share, Delete."""
    cid = ctx.frame_args["id"]
    return ui.Menu((("Share", ui.call("share", id=cid)), ("Delete", ui.overlay("confirm_delete", id=cid))))


def list_menu(ctx: Ctx) -> ui.Menu:
    """The list's overflow menu: Create contact, Settings (the app's info page)."""
    return ui.Menu((("Create contact", ui.call("new")),
                    ("Settings", ui.launch("settings", "app_info", app="contacts"))))


def confirm_delete(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks to confirm deleting a contact."""
    p = _by_id(ctx, ctx.args["id"])
    name = full_name(p) if p else "This contact"
    return ui.Dialog("Delete contact?", text=f"{name} will be removed from your contacts.",
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),
                              ui.Button("Delete", ui.call("delete", id=ctx.args["id"]), "danger", "delete")))


# -- handlers ---------------------------------------------------------------------------
def new(ctx: Ctx) -> None:
    """Open an empty contact form."""
    ctx.push("form", id=None)


def edit(ctx: Ctx, id: int) -> None:
    """Open the form of contact ``id``, filled with its fields."""
    p = _by_id(ctx, id)
    if p is not None:
        ctx.push("form", fields={fid: p[fid] for fid, _ in FORM}, id=id)


def save(ctx: Ctx, id: int | None) -> None:
    """Add or update the form's contact (a name is required), record the effect and show it."""
    values = {fid: ctx.field(fid).strip() for fid, _ in FORM}
    if not values["first"] and not values["last"]:
        ctx.toast("Add a name first")
        return
    if id is None:
        p = {"id": ctx.data["next_id"], "fav": False, **values}
        ctx.data["next_id"] += 1
        ctx.data["people"].append(p)
        ctx.effect("contact_added", f"contact {full_name(p)} added", **values)
    else:
        p = _by_id(ctx, id)
        if p is None:
            return
        p.update(values)
        ctx.effect("contact_edited", f"contact {full_name(p)} edited", id=id, **values)
    ctx.data["people"].sort(key=lambda x: (x["first"], x["last"]))
    ctx.pop()
    if id is None:
        ctx.push("detail", id=p["id"])
    ctx.toast("Contact saved")


def delete(ctx: Ctx, id: int) -> None:
    """Delete contact ``id``, record the effect, and leave its page if it is open."""
    p = _by_id(ctx, id)
    ctx.dismiss()
    if p is None:
        return
    ctx.data["people"].remove(p)
    ctx.effect("contact_deleted", f"contact {full_name(p)} deleted", name=full_name(p))
    if ctx.frame and ctx.frame["screen"] == "detail":
        ctx.pop()
    ctx.toast("Contact deleted")


def fav(ctx: Ctx, id: int) -> None:
    """Toggle whether contact ``id`` is a favourite and record the effect."""
    p = _by_id(ctx, id)
    ctx.dismiss()
    if p is not None:
        p["fav"] = not p["fav"]
        ctx.effect("contact_favourite", f"{full_name(p)} {'added to' if p['fav'] else 'removed from'} favourites",
                   name=full_name(p), value=p["fav"])


def dial(ctx: Ctx, id: int) -> None:
    """Call contact ``id``: record the call and show "Calling …"."""
    p = _by_id(ctx, id)
    ctx.dismiss()
    if p is not None:
        ctx.effect("call_started", f"called {full_name(p)}", name=full_name(p))
        ctx.toast(f"Calling {p['first']}…")


def email(ctx: Ctx, id: int) -> None:
    """Open Mail's compose screen addressed to contact ``id``."""
    p = _by_id(ctx, id)
    if p is not None:
        ctx.launch("mail", "compose", fields={"to": p["email"]})


def share(ctx: Ctx, id: int) -> None:
    """Open Messages' compose screen with contact ``id``'s name and phone as the text."""
    p = _by_id(ctx, id)
    ctx.dismiss()
    if p is not None:
        ctx.launch("messages", "compose", fields={"body": f"{full_name(p)}: {p['phone']}"})


APP = App(
    id="contacts", name="Contacts", letter="C", color="teal", start="list",
    screens={"list": contact_list, "detail": detail, "form": form},
    overlays={"contact_menu": contact_menu, "detail_menu": detail_menu, "list_menu": list_menu,
              "confirm_delete": confirm_delete},
    handlers={"new": new, "edit": edit, "save": save, "delete": delete, "fav": fav, "dial": dial,
              "email": email, "share": share},
    world=world,
)
