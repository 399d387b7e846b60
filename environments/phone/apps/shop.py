"""Shop: search with a loading state, categories, product pages, cart, checkout with promo
codes and a payment confirmation, orders that can be cancelled, sponsored distractors."""

from __future__ import annotations

from environments.phone import catalog, ui
from environments.phone.app import App, Ctx

PRODUCTS = {p[0]: {"name": p[0], "category": p[1], "price": p[2], "desc": p[3]} for p in catalog.PRODUCTS}
REASONS = ("Ordered by mistake", "Found a better price", "Delivery is too slow", "Other reason")


def world(rng, data) -> dict:
    """The shop data for a seed: six recommended products, an address and a card; empty cart, no orders."""
    picks = rng.sample(sorted(PRODUCTS), 7)
    return {"cart": [], "wishlist": [], "orders": [], "coupon": None, "recommended": picks[:6],
            "address": catalog.street_address(rng.randint(2, 98), rng.choice(catalog.STREETS)),
            "card": f"Visa ending {rng.randint(1000, 9999)}", "next_order": 1000 + rng.randint(0, 8000)}


def search_products(q: str) -> list[dict]:
    """The products whose name and category hold every word of ``q``."""
    key = q.strip().casefold()
    if not key:
        return []
    words = key.split()
    return [p for p in PRODUCTS.values()
            if all(w in (p["name"] + " " + p["category"]).casefold() for w in words)]


def cart_total(data: dict) -> int:
    """The cart's total in cents."""
    return sum(PRODUCTS[i["item"]]["price"] * i["qty"] for i in data["cart"])


def discount(data: dict) -> int:
    """The promo code's discount on the cart total, in cents."""
    pct = catalog.COUPONS.get(data["coupon"] or "", 0)
    return cart_total(data) * pct // 100


def _product_row(p: dict) -> ui.Row:
    return ui.Row(p["name"], sub=p["category"], trailing=catalog.price_text(p["price"]), icon=p["name"][:1],
                  color="orange", on=ui.push("product", name=p["name"]), id="product")


def _cart_icon(ctx: Ctx) -> ui.IconButton:
    n = sum(i["qty"] for i in ctx.data["cart"])
    return ui.IconButton(f"Cart, {n} items", str(n) if n else "C", ui.push("cart"))


def home(ctx: Ctx) -> ui.View:
    """The shop's home: search, the sale banner, categories, recommendations, orders, wishlist."""
    chips = ui.Chips(tuple(ui.Chip(c, ui.push("category", name=c)) for c in catalog.CATEGORIES[:4]))
    body = (
        ui.Banner("Flash sale: earbuds 50% off", "Today only - tap to shop",
                  on=ui.push("product", name="Wireless earbuds"),
                  color="red", id="sale_banner"),
        chips,
        ui.Section("Recommended for you"),
        *(_product_row(PRODUCTS[n]) for n in ctx.data["recommended"]),
        ui.Row("Your orders", sub=f"{len(ctx.data['orders'])} orders", icon="O", color="slate", on=ui.push("orders"),
               id="orders"),
        ui.Row("Wishlist", sub=f"{len(ctx.data['wishlist'])} items", icon="W", color="pink", on=ui.push("wishlist"),
               id="wishlist"),
    )
    return ui.View("Shop", header=(ui.Field("q", "Search products", submit=ui.call("search")),), body=body,
                   back=False, actions=(_cart_icon(ctx),))


def results(ctx: Ctx) -> ui.View:
    """The search results for ``q``."""
    q = ctx.args["q"]
    rows = tuple(_product_row(p) for p in search_products(q))
    return ui.View(f"\"{q}\"", body=rows or (ui.Text(f"No products match \"{q}\"", "caption"),),
                   actions=(_cart_icon(ctx),))


def category(ctx: Ctx) -> ui.View:
    """The products of one category."""
    c = ctx.args["name"]
    return ui.View(c, body=tuple(_product_row(p) for p in PRODUCTS.values() if p["category"] == c),
                   actions=(_cart_icon(ctx),))


def product(ctx: Ctx) -> ui.View:
    """A product's page: price, quantity stepper, Add to cart, Buy now, wishlist, a sponsored pick."""
    p = PRODUCTS[ctx.args["name"]]
    qty = ctx.args.get("qty", 1)
    wished = p["name"] in ctx.data["wishlist"]
    other = next(n for n in ("Phone case", "USB-C cable", "Coffee mug") if n != p["name"])
    body = (
        ui.Text(p["name"], "title"),
        ui.Text(catalog.price_text(p["price"]), "price"),
        ui.Text(p["desc"], "body"),
        ui.Text("In stock - free delivery in 2 days", "caption"),
        ui.Row("Quantity", trailing=str(qty), id="quantity"),
        ui.Buttons((ui.Button("Decrease quantity", ui.call("qty", delta=-1), "outlined", "minus", enabled=qty > 1),
                    ui.Button("Increase quantity", ui.call("qty", delta=1), "outlined", "plus", enabled=qty < 9))),
        ui.Buttons((ui.Button("Add to cart", ui.call("add", name=p["name"]), id="add_to_cart"),
                    ui.Button("Buy now", ui.call("buy_now", name=p["name"]), "outlined", "buy_now"))),
        ui.Button("Saved to wishlist" if wished else "Save to wishlist", ui.call("wish", name=p["name"]), "text",
                  "wishlist"),
        ui.Banner(f"Customers also bought: {other}", "Sponsored pick", on=ui.push("product", name=other),
                  color="teal", id="also_bought"),
    )
    return ui.View(p["name"], body=body, actions=(_cart_icon(ctx),))


def cart(ctx: Ctx) -> ui.View:
    """The cart: each item with its quantity and price, the subtotal, Checkout."""
    d = ctx.data
    rows = tuple(ui.Row(i["item"], sub=f"Qty {i['qty']}",
                        trailing=catalog.price_text(PRODUCTS[i["item"]]["price"] * i["qty"]),
                        icon=i["item"][:1], color="orange", on=ui.push("product", name=i["item"]),
                        long=ui.overlay("cart_menu", name=i["item"]), id="cart_item") for i in d["cart"])
    body = rows + (ui.Text(f"Subtotal {catalog.price_text(cart_total(d))}", "title"),) if rows else \
        (ui.Text("Your cart is empty", "caption"),)
    return ui.View("Cart", body=body, footer=(ui.Button("Checkout", ui.push("checkout"), id="checkout",
                                                        enabled=bool(d["cart"])),))


def checkout(ctx: Ctx) -> ui.View:
    """The checkout: address, payment, the promo code field and Apply, the total, Place order."""
    d = ctx.data
    off = discount(d)
    body = (
        ui.Row("Deliver to", sub=d["address"], id="address"),
        ui.Row("Payment", sub=d["card"], id="payment"),
        ui.Field("promo", "Promo code", submit=ui.call("apply")),
        ui.Button("Apply", ui.call("apply"), "outlined", "apply"),
        ui.Text(f"Promo {d['coupon']}: -{catalog.price_text(off)}" if d["coupon"] else "No promo code applied",
                "caption"),
        ui.Text(f"Total {catalog.price_text(cart_total(d) - off)}", "title"),
    )
    return ui.View("Checkout", body=body, footer=(ui.Button("Place order", ui.overlay("confirm_pay"), id="place_order",
                                                            enabled=bool(d["cart"])),))


def order_done(ctx: Ctx) -> ui.View:
    """The thank-you page of the order just placed."""
    o = ctx.data["orders"][-1] if ctx.data["orders"] else None
    text = f"Order #{o['id']} placed - {catalog.price_text(o['total'])}" if o else "No order"
    return ui.View("Thank you!", back=False, body=(
        ui.Text(text, "title"), ui.Text(f"Arrives in 2 days at {ctx.data['address']}", "caption"),
        ui.Button("Continue shopping", ui.call("done"), id="continue")))


def orders(ctx: Ctx) -> ui.View:
    """The orders, latest first, with their items and status."""
    rows = tuple(ui.Row(f"Order #{o['id']}", sub=f"{', '.join(i['item'] for i in o['items'])} - {o['status']}",
                        trailing=catalog.price_text(o["total"]), on=ui.push("order", id=o["id"]), id="order")
                 for o in reversed(ctx.data["orders"]))
    return ui.View("Your orders", body=rows or (ui.Text("No orders yet", "caption"),))


def order(ctx: Ctx) -> ui.View:
    """An order's page: its items and total, and Cancel order while it is placed."""
    o = next((o for o in ctx.data["orders"] if o["id"] == ctx.args["id"]), None)
    if o is None:
        return ui.View("Order", body=(ui.Text("Order not found", "caption"),))
    body = (ui.Text(f"Order #{o['id']} - {o['status']}", "title"),
            *(ui.Row(i["item"], trailing=f"x{i['qty']}") for i in o["items"]),
            ui.Text(f"Total {catalog.price_text(o['total'])}", "body"))
    if o["status"] == "Placed":
        body += (ui.Button("Cancel order", ui.overlay("cancel_reason", id=o["id"]), "danger", "cancel_order"),)
    return ui.View(f"Order #{o['id']}", body=body)


def wishlist(ctx: Ctx) -> ui.View:
    """The products saved to the wishlist."""
    rows = tuple(_product_row(PRODUCTS[n]) for n in ctx.data["wishlist"])
    return ui.View("Wishlist", body=rows or (ui.Text("Nothing saved yet", "caption"),))


def confirm_pay(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks to confirm paying the total with the card."""
    d = ctx.data
    total = cart_total(d) - discount(d)
    return ui.Dialog(f"Pay {catalog.price_text(total)}?", text=f"Charged to {d['card']}. Delivery to {d['address']}.",
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),
                              ui.Button("Pay", ui.call("place_order"), id="pay")))


def cart_menu(ctx: Ctx) -> ui.Menu:
    """A cart item's long-press menu: Remove from cart, Move to wishlist."""
    n = ctx.args["name"]
    return ui.Menu((("Remove from cart", ui.call("remove", name=n)), ("Move to wishlist", ui.call("move", name=n))))


def cancel_reason(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks why the order is cancelled (or keeps it)."""
    oid = ctx.args["id"]
    return ui.Dialog("Why are you cancelling?", body=tuple(
        ui.Row(r, on=ui.call("cancel", id=oid, reason=r), id="reason") for r in REASONS),
        buttons=(ui.Button("Keep order", ui.DISMISS, id="keep"),))


# -- handlers ---------------------------------------------------------------------------
def search(ctx: Ctx) -> None:
    """Search for what the search field holds (or just close the keyboard when it is empty)."""
    q = ctx.field("q").strip()
    if q:
        ctx.set_field("q", "")
        ctx.push("results", q=q)
    else:
        ctx.frame["focus"] = None  # nothing to search for: the keyboard goes away


def qty(ctx: Ctx, delta: int) -> None:
    """Move the product page's quantity by ``delta`` within 1..9."""
    args = ctx.frame["args"]
    args["qty"] = min(9, max(1, args.get("qty", 1) + delta))


def _add(ctx: Ctx, name: str, n: int) -> None:
    for i in ctx.data["cart"]:
        if i["item"] == name:
            i["qty"] += n
            break
    else:
        ctx.data["cart"].append({"item": name, "qty": n})
    ctx.effect("cart_add", f"{n} x {name} added to cart", item=name, qty=n)


def add(ctx: Ctx, name: str) -> None:
    """Add the page's quantity of ``name`` to the cart and record it."""
    _add(ctx, name, ctx.frame["args"].get("qty", 1))
    ctx.toast("Added to cart")


def buy_now(ctx: Ctx, name: str) -> None:
    """Add the page's quantity of ``name`` to the cart and go to checkout."""
    _add(ctx, name, ctx.frame["args"].get("qty", 1))
    ctx.push("checkout")


def wish(ctx: Ctx, name: str) -> None:
    """Save ``name`` to the wishlist, or remove it, and record the effect."""
    w = ctx.data["wishlist"]
    if name in w:
        w.remove(name)
        ctx.effect("wishlist_remove", f"{name} removed from wishlist", item=name)
    else:
        w.append(name)
        ctx.effect("wishlist_add", f"{name} saved to wishlist", item=name)


def remove(ctx: Ctx, name: str) -> None:
    """Remove ``name`` from the cart and record it."""
    ctx.dismiss()
    before = len(ctx.data["cart"])
    ctx.data["cart"] = [i for i in ctx.data["cart"] if i["item"] != name]
    if len(ctx.data["cart"]) < before:
        ctx.effect("cart_remove", f"{name} removed from cart", item=name)


def move(ctx: Ctx, name: str) -> None:
    """Move ``name`` from the cart to the wishlist."""
    remove(ctx, name)
    if name not in ctx.data["wishlist"]:
        ctx.data["wishlist"].append(name)
        ctx.effect("wishlist_add", f"{name} saved to wishlist", item=name)


def apply(ctx: Ctx) -> None:
    """Apply the promo code typed, if it is valid, and record it."""
    code = ctx.field("promo").strip().upper()
    if code in catalog.COUPONS:
        ctx.data["coupon"] = code
        ctx.effect("coupon_applied", f"promo code {code} applied", code=code)
        ctx.toast(f"{code} applied")
    else:
        ctx.toast("That code is not valid")


def place_order(ctx: Ctx) -> None:
    """Place the cart as an order (with its discount), empty the cart, record it, show thanks."""
    d = ctx.data
    ctx.dismiss()
    if not d["cart"]:
        return
    total = cart_total(d) - discount(d)
    o = {"id": d["next_order"], "items": [dict(i) for i in d["cart"]], "total": total, "coupon": d["coupon"],
         "status": "Placed"}
    d["next_order"] += 1
    d["orders"].append(o)
    d["cart"], d["coupon"] = [], None
    ctx.effect("order_placed", f"order #{o['id']} placed: {', '.join(i['item'] for i in o['items'])}",
               id=o["id"], items=o["items"], total=total, coupon=o["coupon"])
    ctx.replace("order_done")


def done(ctx: Ctx) -> None:
    """Go back to the shop's home."""
    ctx.pop_to("home")


def cancel(ctx: Ctx, id: int, reason: str) -> None:
    """Cancel order ``id`` for ``reason`` while it is placed, and record it."""
    ctx.dismiss()
    for o in ctx.data["orders"]:
        if o["id"] == id and o["status"] == "Placed":
            o["status"] = "Cancelled"
            ctx.effect("order_cancelled", f"order #{id} cancelled ({reason})", id=id, reason=reason)


APP = App(
    id="shop", name="Shop", letter="S", color="orange", start="home",
    screens={"home": home, "results": results, "category": category, "product": product, "cart": cart,
             "checkout": checkout, "order_done": order_done, "orders": orders, "order": order,
             "wishlist": wishlist},
    overlays={"confirm_pay": confirm_pay, "cart_menu": cart_menu, "cancel_reason": cancel_reason},
    handlers={"search": search, "qty": qty, "add": add, "buy_now": buy_now, "wish": wish, "remove": remove,
              "move": move, "apply": apply, "place_order": place_order, "done": done, "cancel": cancel},
    loading={"results": 2.0, "checkout": 3.0},
    world=world,
)
