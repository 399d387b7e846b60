"""Tasks that span two apps: the information is in one, the action in another."""

from __future__ import annotations

from environments.phone import catalog
from environments.phone.tasks import maps as maps_tasks
from environments.phone.tasks import shop as shop_tasks
from environments.phone.tasks.base import SolutionError, TaskTemplate, norm
from environments.phone.tasks.messages import sent


def _person(rng, world, **kw):
    p = rng.choice(world["contacts"]["people"])
    return {"first": p["first"], "name": f"{p['first']} {p['last']}", "address": p["address"], "email": p["email"],
            **kw}


def _read_address(d, name: str) -> str:
    """Open the contact and read its address off the screen, as a person would."""
    d.open("Contacts")
    d.tap(name)
    for el in d.elements():
        if el.resource_id.endswith("/address"):
            return el.text
    raise SolutionError(f"no address on {name}'s contact page")


def _route_sample(rng, world):
    mode = rng.choice(maps_tasks.MODES)
    return _person(rng, world, mode=mode, mode_lower=mode.lower())


def _route_solve(d, p):
    address = _read_address(d, p["name"])
    d.open("Maps")
    maps_tasks.find_place(d, address, address)
    d.tap("Route")
    d.tap(p["mode"])
    d.tap("Start")


def _route_check(state, p):
    r = state["data"]["maps"]["route"]
    return bool(r) and norm(r["address"]) == norm(p["address"]) and r["mode"] == p["mode"]


def _ride_sample(rng, world):
    return _person(rng, world, option=rng.choice([r[0] for r in catalog.RIDES]))


def _ride_solve(d, p):
    address = _read_address(d, p["name"])
    d.open("Maps")
    maps_tasks.find_place(d, address, address)
    d.tap("Book a ride")
    d.wait_loaded()
    d.tap(p["option"])
    d.tap(f"Confirm {p['option']}")
    d.tap("Confirm")


def _ride_check(state, p):
    r = state["data"]["maps"]["ride"]
    return bool(r) and norm(r["address"]) == norm(p["address"]) and r["option"] == p["option"]


def _share_email_sample(rng, world):
    p = _person(rng, world)
    threads = sorted(n for n in world["messages"]["threads"] if n != p["first"])
    p["to"] = rng.choice(threads)
    return p


def _share_email_solve(d, p):
    d.open("Contacts")
    d.tap(p["name"])
    email = d.find(p["email"], want="")
    if email is None:
        raise SolutionError("the contact page shows no email")
    d.open("Messages")
    d.tap(p["to"])
    d.fill("Text message", email.text)
    d.tap("Send")


def _note_sample(rng, world):
    item = rng.choice(shop_tasks.NAMES)
    return {"item": item, "title": "Shopping"}


def _note_setup(data, p):
    data["notes"]["notes"].insert(0, {"id": 99, "title": "Shopping", "body": f"Buy: {p['item']}", "pinned": False})


def _note_solve(d, p):
    d.open("Notes")
    d.tap("Shopping")
    body = next((e.text for e in d.elements() if e.text.startswith("Buy: ")), None)
    if body is None:
        raise SolutionError("the note shows no item")
    item = body[len("Buy: "):]
    d.open("Shop")
    shop_tasks.find_product(d, item, item)
    d.tap("Add to cart")


def _email_contact_sample(rng, world):
    p = _person(rng, world)
    p["subject"], p["body"] = rng.choice((("Dinner", "Are you free on Friday?"), ("Keys", "I left my keys at yours."),
                                          ("Book", "Can I borrow that book?")))
    return p


def _email_contact_solve(d, p):
    d.open("Contacts")
    d.tap(p["name"])
    d.tap("Email")
    d.fill("Subject", p["subject"])
    d.fill("Compose email", p["body"])
    d.tap("Send")


def _share_place_sample(rng, world):
    name, _, addr = rng.choice(catalog.PLACES)
    to = rng.choice([x["first"] for x in world["contacts"]["people"]])
    last = next(x["last"] for x in world["contacts"]["people"] if x["first"] == to)
    return {"place": name, "address": addr, "to": to, "full": f"{to} {last}"}


def _share_place_solve(d, p):
    d.open("Maps")
    maps_tasks.find_place(d, p["place"], p["place"])
    d.tap("Share")
    d.fill("To: name or number", p["to"])
    d.tap(p["full"])
    d.tap("Send")


def _share_song_sample(rng, world):
    title, artist, _ = rng.choice(catalog.SONGS)
    to = rng.choice([x["first"] for x in world["contacts"]["people"]])
    last = next(x["last"] for x in world["contacts"]["people"] if x["first"] == to)
    return {"song": title, "artist": artist, "to": to, "full": f"{to} {last}", "query": title}


def _share_song_solve(d, p):
    d.open("Music")
    d.tap("Search")
    d.fill("Search songs or artists", p["query"])
    d.tap(p["song"])
    d.tap("Share")
    d.tap("Messages")
    d.fill("To: name or number", p["to"])
    d.tap(p["full"])
    d.tap("Send")


def _sent_containing(state, to: str, needle: str) -> bool:
    return any(m["out"] and norm(needle) in norm(m["text"])
               for m in state["data"]["messages"]["threads"].get(to, []))


TEMPLATES = [
    TaskTemplate(
        id="cross.route_to_contact", app="maps", apps=("contacts", "maps"),
        phrasings=("Look up {name}'s address in Contacts and start {mode_lower} directions there",
                   "Navigate by {mode_lower} to where {first} lives",
                   "Take me to {name}'s home address by {mode_lower}"),
        sample=_route_sample, check=_route_check, solve=_route_solve),
    TaskTemplate(
        id="cross.ride_to_contact", app="maps", apps=("contacts", "maps"),
        phrasings=("Book a ride to {name}'s address, {option} class", "Get me a {option} car to {first}'s place",
                   "Find {first}'s address in my contacts and order a {option} ride there"),
        sample=_ride_sample, check=_ride_check, solve=_ride_solve),
    TaskTemplate(
        id="cross.text_contact_email", app="messages", apps=("contacts", "messages"),
        phrasings=("Text {to} the email address of {name}", "Send {name}'s email address to {to} by message",
                   "{to} needs {first}'s email: message it to them"),
        sample=_share_email_sample, check=lambda s, p: sent(s, p["to"], p["email"]), solve=_share_email_solve),
    TaskTemplate(
        id="cross.note_to_cart", app="shop", apps=("notes", "shop"),
        phrasings=("Add the item on my Shopping note to the cart",
                   "Check my Shopping note and put that item in the cart",
                   "Buy list: open the Shopping note and add what it says to my Shop cart"),
        sample=_note_sample, setup=_note_setup,
        check=lambda s, p: shop_tasks.qty_in_cart(s, p["item"]) >= 1, solve=_note_solve),
    TaskTemplate(
        id="cross.email_contact", app="mail", apps=("contacts", "mail"),
        phrasings=("Email {name} from their contact card: subject \"{subject}\", text \"{body}\"",
                   "Send {first} an email about {subject} saying {body}",
                   "Open {name} in Contacts and email them: {subject} - {body}"),
        sample=_email_contact_sample,
        check=lambda s, p: any(norm(m["to"]) == norm(p["email"]) and norm(m["subject"]) == norm(p["subject"])
                               and norm(m["body"]) == norm(p["body"]) for m in s["data"]["mail"]["sent"]),
        solve=_email_contact_solve),
    TaskTemplate(
        id="cross.share_place", app="maps", apps=("maps", "messages"),
        phrasings=("Share {place} from Maps with {full}", "Send {to} the location of {place}",
                   "Find {place} in Maps and share it with {to} by message"),
        sample=_share_place_sample, check=lambda s, p: _sent_containing(s, p["to"], p["address"]),
        solve=_share_place_solve),
    TaskTemplate(
        id="cross.share_song", app="music", apps=("music", "messages"),
        phrasings=("Share the song {song} with {full} by message", "Send {to} the song {song} by {artist}",
                   "Recommend {song} to {to} through Messages"),
        sample=_share_song_sample, check=lambda s, p: _sent_containing(s, p["to"], p["song"]),
        solve=_share_song_solve),
]
