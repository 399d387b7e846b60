"""Shop tasks: add to cart, buy now, buy with a promo code, remove, wishlist, cancel, checkout."""

from __future__ import annotations

from environments.phone import catalog
from environments.phone.tasks.base import TaskTemplate

NAMES = [p[0] for p in catalog.PRODUCTS]


def shop(state) -> dict:
    """The shop app's data in ``state``."""
    return state["data"]["shop"]


def qty_in_cart(state, item: str) -> int:
    """How many of ``item`` the cart holds."""
    return sum(i["qty"] for i in shop(state)["cart"] if i["item"] == item)


def find_product(d, query: str, item: str) -> None:
    """Search the shop for ``query`` and open ``item`` among the results."""
    d.fill("Search products", query)
    d.enter()
    d.wait_loaded()
    d.tap(item)


def _query(rng, item: str) -> str:
    words = item.split()
    return rng.choice((item, item.lower(), words[-1] if len(words) > 1 and len(words[-1]) > 3 else item))


def _item_sample(rng, world):
    item = rng.choice(NAMES)
    return {"item": item, "query": _query(rng, item), "qty": rng.choice((1, 1, 2, 3)),
            "code": rng.choice(sorted(catalog.COUPONS))}


def _add_solve(d, p):
    d.open("Shop")
    find_product(d, p["query"], p["item"])
    for _ in range(p["qty"] - 1):
        d.tap("Increase quantity")
    d.tap("Add to cart")


def _ordered(state, item: str, coupon: str | None = None) -> bool:
    return any(any(i["item"] == item for i in o["items"]) and (coupon is None or o["coupon"] == coupon)
               for o in shop(state)["orders"] if o["status"] == "Placed")


def _buy_solve(d, p):
    d.open("Shop")
    find_product(d, p["query"], p["item"])
    d.tap("Buy now")
    d.wait_loaded()
    d.tap("Place order")
    d.tap("Pay")


def _coupon_solve(d, p):
    d.open("Shop")
    find_product(d, p["query"], p["item"])
    d.tap("Add to cart")
    d.tap("Cart,", prefix=True)
    d.tap("Checkout")
    d.wait_loaded()
    d.fill("Promo code", p["code"])
    d.tap("Apply")
    d.tap("Place order")
    d.tap("Pay")


def _two_sample(rng, world):
    a, b = rng.sample(NAMES, 2)
    return {"item": a, "keep": b}


def _two_setup(data, p):
    data["shop"]["cart"] = [{"item": p["item"], "qty": 1}, {"item": p["keep"], "qty": 1}]


def _remove_solve(d, p):
    d.open("Shop")
    d.tap("Cart,", prefix=True)
    d.long_press(p["item"])
    d.tap("Remove from cart")


def _category_sample(rng, world):
    cat = rng.choice(catalog.CATEGORIES[:4])
    item = rng.choice([p[0] for p in catalog.PRODUCTS if p[1] == cat])
    return {"item": item, "category": cat}


def _wish_solve(d, p):
    d.open("Shop")
    d.tap(p["category"])
    d.tap(p["item"])
    d.tap("Save to wishlist")


def _order_sample(rng, world):
    p = _item_sample(rng, world)
    p["order"] = world["shop"]["next_order"]
    p["reason"] = rng.choice(("Ordered by mistake", "Found a better price", "Delivery is too slow"))
    return p


def _order_setup(data, p):
    s = data["shop"]
    s["orders"].append({"id": p["order"], "items": [{"item": p["item"], "qty": 1}], "total": 1000, "coupon": None,
                        "status": "Placed"})
    s["next_order"] += 1


def _cancel_solve(d, p):
    d.open("Shop")
    d.tap("Your orders")
    d.tap(f"Order #{p['order']}")
    d.tap("Cancel order")
    d.tap(p["reason"])


def _cancel_check(state, p):
    return any(o["id"] == p["order"] and o["status"] == "Cancelled" for o in shop(state)["orders"]) and \
        any(e["kind"] == "order_cancelled" and e["reason"] == p["reason"] for e in state["effects"])


def _checkout_solve(d, p):
    d.open("Shop")
    d.tap("Cart,", prefix=True)
    d.tap("Checkout")
    d.wait_loaded()
    d.tap("Place order")
    d.tap("Pay")


TEMPLATES = [
    TaskTemplate(
        id="shop.add_to_cart", app="shop",
        phrasings=("Add {qty} {item} to my cart", "Put {qty} x {item} in the shopping cart",
                   "Search the shop for {query} and add {qty} of the {item} to the cart"),
        sample=_item_sample, check=lambda s, p: qty_in_cart(s, p["item"]) == p["qty"], solve=_add_solve),
    TaskTemplate(
        id="shop.buy_now", app="shop",
        phrasings=("Buy a {item} right now", "Order a {item} with Buy now and pay for it",
                   "Purchase the {item} from the shop"),
        sample=_item_sample, check=lambda s, p: _ordered(s, p["item"]), solve=_buy_solve),
    TaskTemplate(
        id="shop.buy_with_coupon", app="shop",
        phrasings=("Buy a {item} using promo code {code}", "Order the {item} and apply the code {code} at checkout",
                   "Get me a {item}; use coupon {code} when paying"),
        sample=_item_sample, check=lambda s, p: _ordered(s, p["item"], p["code"]), solve=_coupon_solve),
    TaskTemplate(
        id="shop.remove_from_cart", app="shop",
        phrasings=("Remove the {item} from my cart", "Take {item} out of the shopping cart",
                   "I changed my mind about the {item}, remove it from the cart"),
        sample=_two_sample, setup=_two_setup,
        check=lambda s, p: qty_in_cart(s, p["item"]) == 0 and qty_in_cart(s, p["keep"]) == 1, solve=_remove_solve),
    TaskTemplate(
        id="shop.wishlist", app="shop",
        phrasings=("Browse {category} and save the {item} to my wishlist", "Add the {item} to my wishlist",
                   "Save {item} for later in the wishlist"),
        sample=_category_sample, check=lambda s, p: p["item"] in shop(s)["wishlist"], solve=_wish_solve),
    TaskTemplate(
        id="shop.cancel_order", app="shop",
        phrasings=("Cancel order #{order} because: {reason}", "Cancel my order of the {item} ({reason})",
                   "I want to cancel order {order}; reason: {reason}"),
        sample=_order_sample, setup=_order_setup, check=_cancel_check, solve=_cancel_solve),
    TaskTemplate(
        id="shop.checkout_cart", app="shop",
        phrasings=("Check out my cart and pay", "Place the order for what's in my cart",
                   "Buy everything in the shopping cart"),
        sample=_two_sample, setup=_two_setup,
        check=lambda s, p: _ordered(s, p["item"]) and _ordered(s, p["keep"]), solve=_checkout_solve),
]
