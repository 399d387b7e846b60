"""Maps: search (with a loading state), place pages with "Route" beside "Book a ride",
route modes and navigation, ride booking with a confirmation dialog, saved places."""

from __future__ import annotations

from environments.phone import catalog, ui
from environments.phone.app import App, Ctx

MODES = ("Drive", "Transit", "Walk", "Bike")
CATEGORY_CHIPS = (("Cafes", "Cafe"), ("Restaurants", "Restaurant"), ("Parks", "Park"), ("Hotels", "Hotel"))


def world(rng, data) -> dict:
    """The maps data for a seed: two saved places, a home address, the work address, Drive, no ride."""
    return {"saved": sorted(rng.sample([p[0] for p in catalog.PLACES], 2)), "recent": [],
            "home": catalog.street_address(rng.randint(2, 98), rng.choice(catalog.STREETS)), "work": "101 Oak Avenue",
            "mode": "Drive", "route": None, "ride": None, "ride_choice": None}


def place_info(name: str) -> dict:
    """A place by name, or an address treated as a place."""
    for pname, kind, addr in catalog.PLACES:
        if pname == name:
            return {"name": pname, "kind": kind, "address": addr}
    return {"name": name, "kind": "Address", "address": name}


def search_places(q: str) -> list[dict]:
    """The catalog places whose name, kind or address contains ``q`` (an address typed comes first)."""
    key = q.strip().casefold()
    if not key:
        return []
    found = [place_info(n) for n, kind, addr in catalog.PLACES
             if key in n.casefold() or key in kind.casefold() or key in addr.casefold()
             or (kind.casefold() + "s") == key]
    if key[:1].isdigit() and not any(p["address"].casefold() == key for p in found):
        found.insert(0, place_info(_title(q.strip())))
    return found


def _title(s: str) -> str:
    return " ".join(w[:1].upper() + w[1:] for w in s.split())


def _minutes(name: str, mode: str) -> int:
    base = 4 + sum(map(ord, name)) % 23
    return base * {"Drive": 1, "Transit": 2, "Walk": 5, "Bike": 3}[mode]


def _price(name: str, mult: int) -> int:
    return (600 + (sum(map(ord, name)) % 17) * 90) * mult // 10


def main(ctx: Ctx) -> ui.View:
    """The main screen: the search field, the map, category chips, saved places, the ride offer, recents."""
    d = ctx.data
    chips = ui.Chips(tuple(ui.Chip(label, ui.push("results", q=label)) for label, _ in CATEGORY_CHIPS))
    body = [ui.MapView("You are here", seed=3), chips,
            ui.Row("Saved places", sub=f"{len(d['saved'])} places, Home, Work", icon="S", color="yellow",
                   on=ui.push("saved"), id="saved"),
            ui.Banner("20% off your next ride", "Book a ride from any place page", on=ui.push("ride_promo"),
                      color="green")]
    if d["ride"]:
        body.insert(1, ui.Row("Your ride", sub=f"{d['ride']['option']} to {d['ride']['name']}", icon="R",
                              color="green", on=ui.push("ride_status"), id="your_ride"))
    if d["recent"]:
        body.append(ui.Section("Recent"))
        body.extend(ui.Row(r, icon="R", color="grey", on=ui.push("place", name=r), id="recent")
                    for r in d["recent"][:4])
    return ui.View("Maps", header=(ui.Field("q", "Search here", submit=ui.call("search")),), body=tuple(body),
                   back=False)


def results(ctx: Ctx) -> ui.View:
    """The search results for ``q`` (a place per row)."""
    q = ctx.args["q"]
    found = search_places(q)
    rows = tuple(ui.Row(p["name"], sub=f"{p['kind']} - {p['address']}", icon=p["name"][:1], color="red",
                        on=ui.push("place", name=p["name"]), id="result") for p in found)
    return ui.View(f"Results for {q}", body=rows or (ui.Text(f"No results for \"{q}\"", "caption"),))


def place(ctx: Ctx) -> ui.View:
    """A place's page: the map, its kind and address, Route, Book a ride, Save, Share."""
    p = place_info(ctx.args["name"])
    saved = p["name"] in ctx.data["saved"]
    body = (
        ui.MapView(p["name"], seed=len(p["name"])),
        ui.Text(p["name"], "title"),
        ui.Text(f"{p['kind']} - {p['address']}", "caption"),
        ui.Buttons((ui.Button("Route", ui.push("route", name=p["name"]), id="route"),
                    ui.Button("Book a ride", ui.push("ride", name=p["name"]), "outlined", "book_ride"))),
        ui.Buttons((ui.Button("Saved" if saved else "Save", ui.call("save", name=p["name"]), "outlined", "save"),
                    ui.Button("Share", ui.call("share", name=p["name"]), "outlined", "share"))),
    )
    return ui.View(p["name"], body=body)


def route(ctx: Ctx) -> ui.View:
    """The route to a place: the travel modes, the minutes by the chosen one, Start."""
    name = ctx.args["name"]
    mode = ctx.data["mode"]
    chips = ui.Chips(tuple(ui.Chip(m, ui.call("mode", mode=m), selected=m == mode) for m in MODES))
    mins = _minutes(name, mode)
    return ui.View(f"To {name}", body=(
        ui.MapView(name, route=True, seed=len(name)), chips,
        ui.Text(f"{mins} min by {mode.lower()} - fastest route", "title"),
        ui.Text(f"From your location to {place_info(name)['address']}", "caption"),
    ), footer=(ui.Button("Start", ui.call("start", name=name), id="start"),))


def navigating(ctx: Ctx) -> ui.View:
    """The navigation screen for the route started, with End navigation."""
    r = ctx.data["route"] or {"name": "?", "mode": "Drive"}
    return ui.View("Navigating", back=False, body=(
        ui.MapView(r["name"], route=True, seed=len(r["name"])),
        ui.Text(f"Head north - {r['mode']} to {r['name']}", "title"),
        ui.Text(f"Arrive in {_minutes(r['name'], r['mode'])} min", "caption"),
    ), footer=(ui.Button("End navigation", ui.call("end"), "danger", "end"),))


def ride(ctx: Ctx) -> ui.View:
    """The ride booking screen: the ride options with their prices, and Confirm once one is chosen."""
    name = ctx.args["name"]
    choice = ctx.data["ride_choice"]
    rows = tuple(ui.Row(opt, sub=desc, icon=opt[:1], color="green",
                        trailing=("Selected - " if opt == choice else "") + catalog.price_text(_price(name, mult)),
                        on=ui.call("choose", option=opt), id="ride_option", selected=opt == choice)
                 for opt, desc, mult in catalog.RIDES)
    label = f"Confirm {choice}" if choice else "Choose a ride"
    return ui.View("Book a ride", body=(ui.Text(f"Pickup: your location - Drop-off: {name}", "caption"), *rows),
                   footer=(ui.Button(label, ui.overlay("confirm_ride", name=name), id="confirm",
                                     enabled=choice is not None),))


def ride_status(ctx: Ctx) -> ui.View:
    """The booked ride's screen (driver on the way, the price) with Cancel ride."""
    r = ctx.data["ride"]
    if r is None:
        return ui.View("Your ride", body=(ui.Text("No active ride", "caption"),))
    return ui.View("Your ride", body=(
        ui.MapView(r["name"], route=True, seed=7),
        ui.Text("Driver on the way - arrives in 4 min", "title"),
        ui.Text(f"{r['option']} to {r['name']} - {catalog.price_text(r['price'])}", "caption"),
    ), footer=(ui.Button("Cancel ride", ui.overlay("confirm_cancel"), "danger", "cancel_ride"),))


def saved(ctx: Ctx) -> ui.View:
    """The saved places: Home, Work, then the places saved."""
    d = ctx.data
    rows = [ui.Row("Home", sub=d["home"], icon="H", color="blue", on=ui.push("place", name=d["home"]), id="home"),
            ui.Row("Work", sub=d["work"], icon="W", color="brown", on=ui.push("place", name=d["work"]), id="work")]
    rows += [ui.Row(n, sub=place_info(n)["address"], icon="S", color="yellow", on=ui.push("place", name=n),
                    long=ui.overlay("saved_menu", name=n), id="saved_place") for n in d["saved"]]
    return ui.View("Saved places", body=tuple(rows))


def ride_promo(ctx: Ctx) -> ui.View:
    """The ride offer's page (20% off the next ride) with Got it."""
    return ui.View("Ride offers", body=(
        ui.Text("20% off your next ride this week.", "title"),
        ui.Text("Open any place and tap Book a ride. The discount is applied at checkout.", "caption"),
        ui.Button("Got it", ui.POP, id="got_it"),
    ))


def confirm_ride(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks to confirm the chosen ride and its price."""
    name, choice = ctx.args["name"], ctx.data["ride_choice"]
    mult = next((m for o, _, m in catalog.RIDES if o == choice), 10)
    return ui.Dialog("Confirm pickup", text=f"{choice} to {name} for {catalog.price_text(_price(name, mult))}. "
                     "Your driver arrives in about 4 minutes.",
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),
                              ui.Button("Confirm", ui.call("book", name=name), id="ok")))


def confirm_cancel(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks to confirm cancelling the ride."""
    return ui.Dialog("Cancel your ride?", text="Your driver is already on the way.",
                     buttons=(ui.Button("Keep ride", ui.DISMISS, id="cancel"),
                              ui.Button("Cancel ride", ui.call("cancel_ride"), "danger", "ok")))


def saved_menu(ctx: Ctx) -> ui.Menu:
    """A saved place's long-press menu: Remove from saved, Route."""
    return ui.Menu((("Remove from saved", ui.call("save", name=ctx.args["name"])),
                    ("Route", ui.push("route", name=ctx.args["name"]))))


# -- handlers ---------------------------------------------------------------------------
def search(ctx: Ctx) -> None:
    """Search for what the search field holds (or just close the keyboard when it is empty)."""
    q = ctx.field("q").strip()
    if q:
        ctx.set_field("q", "")
        ctx.push("results", q=q)
    else:
        ctx.frame["focus"] = None  # nothing to search for: the keyboard goes away


def save(ctx: Ctx, name: str) -> None:
    """Save the place ``name``, or unsave it if saved, and record the effect."""
    ctx.dismiss()
    s = ctx.data["saved"]
    if name in s:
        s.remove(name)
        ctx.effect("place_unsaved", f"{name} removed from saved places", name=name)
    else:
        s.append(name)
        ctx.effect("place_saved", f"{name} saved", name=name)


def share(ctx: Ctx, name: str) -> None:
    """Open Messages' compose screen with the place's name and address as the text."""
    p = place_info(name)
    ctx.launch("messages", "compose", fields={"body": f"{p['name']}, {p['address']}"})


def _remember(ctx: Ctx, name: str) -> None:
    r = ctx.data["recent"]
    if name in r:
        r.remove(name)
    r.insert(0, name)
    del r[6:]


def mode(ctx: Ctx, mode: str) -> None:
    """Choose the travel mode for routes."""
    ctx.data["mode"] = mode


def start(ctx: Ctx, name: str) -> None:
    """Start the route to ``name`` by the chosen mode: remember it, record it, show navigation."""
    p = place_info(name)
    ctx.data["route"] = {"name": p["name"], "address": p["address"], "mode": ctx.data["mode"]}
    _remember(ctx, p["name"])
    ctx.effect("route_started", f"route to {p['name']} by {ctx.data['mode'].lower()} started",
               name=p["name"], address=p["address"], mode=ctx.data["mode"])
    ctx.push("navigating")


def end(ctx: Ctx) -> None:
    """End navigation, record it, and go back to the main screen."""
    r = ctx.data["route"]
    ctx.data["route"] = None
    if r:
        ctx.effect("route_ended", f"navigation to {r['name']} ended", name=r["name"])
    ctx.pop_to("main")


def choose(ctx: Ctx, option: str) -> None:
    """Choose the ride option ``option``."""
    ctx.data["ride_choice"] = option


def book(ctx: Ctx, name: str) -> None:
    """Book the chosen ride to ``name``, record it, and show its status."""
    ctx.dismiss()
    choice = ctx.data["ride_choice"]
    mult = next((m for o, _, m in catalog.RIDES if o == choice), 10)
    p = place_info(name)
    ctx.data["ride"] = {"name": p["name"], "address": p["address"], "option": choice, "price": _price(name, mult)}
    ctx.data["ride_choice"] = None
    _remember(ctx, p["name"])
    ctx.effect("ride_booked", f"{choice} ride to {p['name']} booked", name=p["name"], address=p["address"],
               option=choice, price=_price(name, mult))
    ctx.replace("ride_status")


def cancel_ride(ctx: Ctx) -> None:
    """Cancel the booked ride, record it, and go back."""
    ctx.dismiss()
    r = ctx.data["ride"]
    ctx.data["ride"] = None
    if r:
        ctx.effect("ride_cancelled", f"ride to {r['name']} cancelled", name=r["name"])
    ctx.pop()


APP = App(
    id="maps", name="Maps", letter="M", color="green", start="main",
    screens={"main": main, "results": results, "place": place, "route": route, "navigating": navigating,
             "ride": ride, "ride_status": ride_status, "saved": saved, "ride_promo": ride_promo},
    overlays={"confirm_ride": confirm_ride, "confirm_cancel": confirm_cancel, "saved_menu": saved_menu},
    handlers={"search": search, "save": save, "share": share, "mode": mode, "start": start, "end": end,
              "choose": choose, "book": book, "cancel_ride": cancel_ride},
    loading={"results": 2.5, "ride": 3.0},
    world=world,
)
