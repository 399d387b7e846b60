"""Contacts tasks: create (short and full forms), favourite, delete, edit a number."""

from __future__ import annotations

from environments.phone.tasks.base import TaskTemplate, digits, norm, tap_id

NEW_PEOPLE = (("Ava", "Brooks"), ("Noah", "Price"), ("Mia", "Chen"), ("Lucas", "Reed"), ("Isla", "Ward"),
              ("Ethan", "Cole"), ("Lena", "Vogel"), ("Arjun", "Mehta"))
COMPANIES = ("Northwind", "Contoso", "Fabrikam", "Tailspin Toys", "Wide World Importers")
STREETS = ("Linden Road", "Bay Street", "Queen's Walk", "Orchard Way")


def people(state) -> list[dict]:
    """The contacts in ``state``."""
    return state["data"]["contacts"]["people"]


def by_name(state, first: str, last: str) -> dict | None:
    """The contact with this first and last name (case and spacing aside), or None."""
    return next((p for p in people(state) if norm(p["first"]) == norm(first) and norm(p["last"]) == norm(last)), None)


def pick_person(rng, world, **where) -> dict:
    """A random contact of ``world`` whose fields equal ``where``."""
    ps = [p for p in world["contacts"]["people"] if all(p[k] == v for k, v in where.items())]
    return rng.choice(ps)


def _new_sample(rng, world, full: bool):
    first, last = rng.choice(NEW_PEOPLE)
    p = {"first": first, "last": last, "name": f"{first} {last}", "phone": f"+1 555-0{rng.randint(200, 999)}",
         "email": f"{first.lower()}.{last.lower()}@mail.com"}
    if full:
        p["company"] = rng.choice(COMPANIES)
        p["address"] = f"{rng.randint(2, 90)} {rng.choice(STREETS)}"
    return p


def _new_check(state, p, full: bool):
    c = by_name(state, p["first"], p["last"])
    if c is None or digits(c["phone"]) != digits(p["phone"]) or norm(c["email"]) != norm(p["email"]):
        return False
    return not full or (norm(c["company"]) == norm(p["company"]) and norm(c["address"]) == norm(p["address"]))


def _new_solve(d, p, full: bool):
    d.open("Contacts")
    d.tap("Create contact")
    d.fill("First name", p["first"])
    d.fill("Last name", p["last"])
    d.fill("Phone", p["phone"])
    d.fill("Email", p["email"])
    if full:
        d.fill("Company", p["company"])
        d.fill("Address", p["address"])
    d.tap("Save")


def _fav_sample(rng, world):
    c = pick_person(rng, world, fav=False)
    return {"name": f"{c['first']} {c['last']}", "first": c["first"], "last": c["last"]}


def _fav_solve(d, p):
    d.open("Contacts")
    d.tap(p["name"])
    d.tap("Favourite")


def _delete_solve(d, p):
    d.open("Contacts")
    d.long_press(p["name"])
    d.tap("Delete")
    d.tap("Delete")


def _edit_sample(rng, world):
    c = pick_person(rng, world)
    return {"name": f"{c['first']} {c['last']}", "first": c["first"], "last": c["last"],
            "phone": f"+1 555-0{rng.randint(200, 999)}"}


def _edit_solve(d, p):
    d.open("Contacts")
    d.tap(p["name"])
    d.tap("Edit contact")
    tap_id(d, "phone_clear")
    d.type(p["phone"])
    d.tap("Save")


TEMPLATES = [
    TaskTemplate(
        id="contacts.add_contact", app="contacts",
        phrasings=("Add a contact {name} with phone {phone} and email {email}",
                   "Save {name} as a new contact: number {phone}, email {email}",
                   "Create a contact for {name} ({phone}, {email})"),
        sample=lambda rng, w: _new_sample(rng, w, False), check=lambda s, p: _new_check(s, p, False),
        solve=lambda d, p: _new_solve(d, p, False)),
    TaskTemplate(
        id="contacts.add_full_contact", app="contacts",
        phrasings=("Add {name} to contacts: phone {phone}, email {email}, works at {company}, lives at {address}",
                   "Create a contact {name} with number {phone}, email {email}, company {company} and address "
                   "{address}",
                   "New contact please - {name}, {phone}, {email}, {company}, {address}"),
        sample=lambda rng, w: _new_sample(rng, w, True), check=lambda s, p: _new_check(s, p, True),
        solve=lambda d, p: _new_solve(d, p, True)),
    TaskTemplate(
        id="contacts.favourite", app="contacts",
        phrasings=("Add {name} to my favourite contacts", "Mark {name} as a favourite",
                   "Make {first} a favourite contact"),
        sample=_fav_sample, check=lambda s, p: bool((by_name(s, p["first"], p["last"]) or {}).get("fav")),
        solve=_fav_solve),
    TaskTemplate(
        id="contacts.delete_contact", app="contacts",
        phrasings=("Delete the contact {name}", "Remove {name} from my contacts", "Get rid of {first}'s contact card"),
        sample=_fav_sample, check=lambda s, p: by_name(s, p["first"], p["last"]) is None, solve=_delete_solve),
    TaskTemplate(
        id="contacts.edit_phone", app="contacts",
        phrasings=("Change {name}'s phone number to {phone}", "Update {first}'s number to {phone}",
                   "{name} has a new number, {phone}: update the contact"),
        sample=_edit_sample,
        check=lambda s, p: digits((by_name(s, p["first"], p["last"]) or {}).get("phone", "")) == digits(p["phone"]),
        solve=_edit_solve),
]
