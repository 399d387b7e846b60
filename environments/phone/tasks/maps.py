"""Maps tasks: save a place, route by a mode, book a ride, go home, cancel a ride."""

from __future__ import annotations

from environments.phone import catalog
from environments.phone.tasks.base import TaskTemplate, norm

MODES = ("Transit", "Walk", "Bike")


def maps(state) -> dict:
    """The maps app's data in ``state``."""
    return state["data"]["maps"]


def find_place(d, query: str, result: str) -> None:
    """Search Maps for ``query`` and open the result titled ``result``."""
    d.fill("Search here", query)
    d.enter()
    d.wait_loaded()
    d.tap(result)


def _place_sample(rng, world):
    name, kind, addr = rng.choice(catalog.PLACES)
    return {"place": name, "query": rng.choice((name, name.split()[0] if len(name.split()[0]) > 3 else name)),
            "mode": rng.choice(MODES), "mode_lower": "", "option": rng.choice([r[0] for r in catalog.RIDES])}


def _with_mode(rng, world):
    p = _place_sample(rng, world)
    p["mode_lower"] = p["mode"].lower()
    return p


def _save_sample(rng, world):
    p = _place_sample(rng, world)
    while p["place"] in world["maps"]["saved"]:
        p = _place_sample(rng, world)
    return p


def _save_solve(d, p):
    d.open("Maps")
    find_place(d, p["query"], p["place"])
    d.tap("Save")


def _route_solve(d, p):
    d.open("Maps")
    find_place(d, p["query"], p["place"])
    d.tap("Route")
    d.tap(p["mode"])
    d.tap("Start")


def _route_check(state, p):
    r = maps(state)["route"]
    return bool(r) and r["name"] == p["place"] and r["mode"] == p["mode"]


def _ride_solve(d, p):
    d.open("Maps")
    find_place(d, p["query"], p["place"])
    d.tap("Book a ride")
    d.wait_loaded()
    d.tap(p["option"])
    d.tap(f"Confirm {p['option']}")
    d.tap("Confirm")


def _ride_check(state, p):
    r = maps(state)["ride"]
    return bool(r) and r["name"] == p["place"] and r["option"] == p["option"]


def _home_sample(rng, world):
    mode = rng.choice(MODES)
    return {"mode": mode, "mode_lower": mode.lower()}


def _home_solve(d, p):
    d.open("Maps")
    d.tap("Saved places")
    d.tap("Home")
    d.tap("Route")
    d.tap(p["mode"])
    d.tap("Start")


def _home_check(state, p):
    r = maps(state)["route"]
    return bool(r) and norm(r["address"]) == norm(maps(state)["home"]) and r["mode"] == p["mode"]


def _cancel_setup(data, p):
    data["maps"]["ride"] = {"name": p["place"], "address": "", "option": p["option"], "price": 1250}


def _cancel_solve(d, p):
    d.open("Maps")
    d.tap("Your ride")
    d.tap("Cancel ride")
    d.tap("Cancel ride")


TEMPLATES = [
    TaskTemplate(
        id="maps.save_place", app="maps",
        phrasings=("Save {place} in Maps", "Add {place} to my saved places", "Find {place} on the map and save it"),
        sample=_save_sample, check=lambda s, p: p["place"] in maps(s)["saved"], solve=_save_solve),
    TaskTemplate(
        id="maps.route", app="maps",
        phrasings=("Start {mode_lower} directions to {place}", "Navigate to {place} by {mode_lower}",
                   "Get me a {mode_lower} route to {place} and start it",
                   "How do I get to {place}? I'll go by {mode_lower} - start navigation"),
        sample=_with_mode, check=_route_check, solve=_route_solve),
    TaskTemplate(
        id="maps.book_ride", app="maps",
        phrasings=("Book a ride to {place}, {option} class", "I need a ride to {place}, {option} class",
                   "Order a {option} ride to {place} in Maps"),
        sample=_place_sample, check=_ride_check, solve=_ride_solve),
    TaskTemplate(
        id="maps.route_home", app="maps",
        phrasings=("Take me home - {mode_lower} route", "Start {mode_lower} navigation to my home address",
                   "Navigate home; mode: {mode_lower}"),
        sample=_home_sample, check=_home_check, solve=_home_solve),
    TaskTemplate(
        id="maps.cancel_ride", app="maps",
        phrasings=("Cancel my ride to {place}", "I don't need the car to {place} anymore, cancel it",
                   "Cancel the ride I booked"),
        sample=_place_sample, setup=_cancel_setup,
        check=lambda s, p: maps(s)["ride"] is None and any(e["kind"] == "ride_cancelled" for e in s["effects"]),
        solve=_cancel_solve),
]
