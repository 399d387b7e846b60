"""One pass from a :class:`~environments.phone.ui.View` to UI elements, acts and draw operations.

Every element's bounds are the box its draw operations paint into, so the UI tree matches
the pixels by construction.  Body rows scroll by whole items: ``off`` is the index of the
first visible body widget, and a widget that does not fit entirely is neither drawn nor in
the tree (as on a phone, where off-screen list items are absent from the dump).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from dataclasses import fields as dataclass_fields
from functools import lru_cache
from typing import Any

from environments.phone import theme, ui
from environments.phone.fonts import line_height, text_width
from m2core.environment import UIElement

SYSTEM_PKG = "com.android.systemui"
KEYBOARD_PKG = "com.m2.keyboard"
KEY_ROWS = ("qwertyuiop", "asdfghjkl", "zxcvbnm")


@dataclass(frozen=True)
class Chrome:
    """What the system draws around an app: status bar contents, keyboard, toast."""

    clock: str = "09:41"
    battery: int = 87
    wifi: bool = True
    keyboard: bool = False
    toast: str = ""


@dataclass(frozen=True)
class Scroll:
    bounds: tuple[int, int, int, int]
    off: int
    max_off: int
    mean_h: float


@dataclass
class Layout:
    elements: tuple[UIElement, ...]
    acts: tuple[tuple[Any, Any], ...]  # (click act, long-press act) per element
    ops: tuple
    scroll: Scroll | None
    fields: dict[str, ui.Field]  # every field the screen declares, visible or not
    visible_fields: frozenset[str]
    outside: Any = None  # act for a tap that hits nothing (dismissing a menu)
    body_field_index: dict[str, int] = field(default_factory=dict)


def color(name: str) -> tuple[int, int, int]:
    """The RGB of a theme colour name (blue for an unknown one)."""
    return _COLORS(name) or theme.COLORS["blue"]


_COLORS = theme.COLORS.get


class _PxTable(dict):
    """Design units -> pixels at one scale, each value computed once (a layout asks ~100 times)."""

    def __init__(self, u: float):
        super().__init__()
        self.u = u

    def __missing__(self, v: float) -> int:
        px = self[v] = int(v * self.u + 0.5)
        return px


@lru_cache(maxsize=64)
def _px_table(u: float) -> _PxTable:
    return _PxTable(u)


# UIElement's fields and defaults, in declaration order (its __dict__ order, hence to_dict's)
_ELEMENT_DEFAULTS = {f.name: f.default for f in dataclass_fields(UIElement)}
_FAST_ELEMENTS = not hasattr(UIElement, "__post_init__")


def _new_element(kw: dict) -> UIElement:
    """``UIElement(**kw)`` without the frozen dataclass's per-field ``object.__setattr__``
    (a layout makes a dozen elements); the same object: fields in order, defaults filled."""
    if not _FAST_ELEMENTS:  # pragma: no cover - UIElement grew a check: go through it
        return UIElement(**kw)
    el = object.__new__(UIElement)
    d = el.__dict__
    d.update(_ELEMENT_DEFAULTS, **kw)
    if len(d) != len(_ELEMENT_DEFAULTS):
        raise TypeError(f"UIElement has no field {sorted(d.keys() - _ELEMENT_DEFAULTS.keys())[0]!r}")
    return el


class _Builder:
    def __init__(self, width: int, height: int, package: str):
        self.w, self.h, self.package = width, height, package
        self.u = width / 1080.0
        self.px = _px_table(self.u).__getitem__  # px(v) = int(v * u + 0.5)
        self.ops: list[tuple] = []
        self.elements: list[UIElement] = []
        self.acts: list[tuple[Any, Any]] = []

    def font(self, style: str) -> int:
        return self.px(theme.FONT[style])

    # -- primitives ------------------------------------------------------------------
    def rect(self, box, fill, radius=0, outline=None, width=0) -> None:
        self.ops.append(("rect", tuple(box), fill, radius, outline, width))

    def text(self, x: int, y: int, s: str, style: str, fill, anchor: str = "lm",
             max_w: int | None = None) -> tuple[int, int, int, int]:
        """Draw one line with its vertical centre at ``y``; return the ink box."""
        size = self.font(style)
        if max_w is not None:
            s = _fit(s, size, max_w)
        w, lh = text_width(s, size), line_height(size)
        if anchor == "mm":
            x -= w // 2
        elif anchor == "rm":
            x -= w
        top = y - lh // 2
        self.ops.append(("text", x, top, s, size, fill))
        return (x, top, x + max(w, 1), top + lh)

    def extend(self, part: tuple[tuple, tuple, tuple]) -> None:
        ops, elements, acts = part
        self.ops.extend(ops)
        self.elements.extend(elements)
        self.acts.extend(acts)

    def element(self, bounds, click=None, long=None, **kw) -> None:
        left, t, r, b = bounds
        left, t = (left if left > 0 else 0), (t if t > 0 else 0)
        r, b = min(self.w, max(r, left + 1)), min(self.h, max(b, t + 1))
        kw.setdefault("package", self.package)
        rid = kw.get("resource_id", "")
        if rid and "/" not in rid:
            kw["resource_id"] = f"{kw['package']}:id/{rid}"
        kw["bounds"], kw["clickable"], kw["long_clickable"] = (left, t, r, b), click is not None, long is not None
        self.elements.append(_new_element(kw))
        self.acts.append((click, long))


@lru_cache(maxsize=256)
def _static(part, width: int, height: int, *args) -> tuple[tuple, tuple, tuple]:
    """System chrome (status bar, keyboard, navigation bar) built once per distinct input."""
    b = _Builder(width, height, SYSTEM_PKG)
    part(b, *args)
    return tuple(b.ops), tuple(b.elements), tuple(b.acts)


@lru_cache(maxsize=8192)
def _fit(s: str, size: int, max_w: int) -> str:
    if text_width(s, size) <= max_w:
        return s
    while s and text_width(s + "…", size) > max_w:
        s = s[:-1]
    return s + "…"


@lru_cache(maxsize=4096)
def wrap(s: str, size: int, max_w: int) -> tuple[str, ...]:
    """``s`` in lines (broken at spaces and newlines) no wider than ``max_w`` px at font ``size``, each cut to fit."""
    lines: list[str] = []
    for para in s.split("\n"):
        cur = ""
        for word in para.split(" "):
            cand = word if not cur else f"{cur} {word}"
            if text_width(cand, size) <= max_w or not cur:
                cur = cand
            else:
                lines.append(cur)
                cur = word
        lines.append(cur)
    return tuple(_fit(line, size, max_w) for line in lines) or ("",)


# -- widget heights (design units -> px) -------------------------------------------
def widget_height(b: _Builder, w: Any, inner_w: int) -> int:
    """The height in pixels a widget takes at inner width ``inner_w``."""
    if isinstance(w, ui.Row):
        return b.px(theme.ROW_SUB_H if w.sub else theme.ROW_H)
    if isinstance(w, (ui.Button, ui.Buttons)):
        return b.px(theme.BUTTON_H)
    if isinstance(w, ui.Field):
        return b.px(theme.FIELD_H + (56 if w.label else 0))
    if isinstance(w, ui.Text):
        size = b.font(w.style if w.style in theme.FONT else "body")
        n = len(wrap(w.text, size, inner_w))
        return n * int(line_height(size) * 1.25) + b.px(28)
    if isinstance(w, ui.Section):
        return b.px(theme.SECTION_H)
    if isinstance(w, ui.Banner):
        return b.px(theme.BANNER_H)
    if isinstance(w, ui.Chips):
        return b.px(theme.CHIPS_H)
    if isinstance(w, ui.Bubble):
        size = b.font("body")
        n = len(wrap(w.text, size, int(inner_w * 0.7)))
        return n * int(line_height(size) * 1.2) + b.px(72)
    if isinstance(w, ui.MapView):
        return b.px(theme.MAP_H)
    raise TypeError(f"not a widget: {w!r}")


# -- widget drawing -------------------------------------------------------------------
def draw_widget(b: _Builder, w: Any, left: int, t: int, r: int, bt: int, ctx: dict) -> None:
    """Draw widget ``w`` into the box (left, t, r, bt), with its UI elements and their actions."""
    m = b.px(theme.MARGIN)
    if isinstance(w, ui.Row):
        _row(b, w, left, t, r, bt)
    elif isinstance(w, ui.Button):
        _button(b, w, left + m, t + b.px(14), r - m, bt - b.px(14))
    elif isinstance(w, ui.Buttons):
        n = len(w.items)
        gap = b.px(24)
        span = (r - left - 2 * m - gap * (n - 1)) / max(n, 1)
        for i, item in enumerate(w.items):
            x0 = int(left + m + i * (span + gap))
            _button(b, item, x0, t + b.px(14), int(x0 + span), bt - b.px(14))
    elif isinstance(w, ui.Field):
        _field(b, w, left + m, t, r - m, bt, ctx)
    elif isinstance(w, ui.Text):
        style = w.style if w.style in theme.FONT else "body"
        size = b.font(style)
        lines = wrap(w.text, size, r - left - 2 * m)
        lh = int(line_height(size) * 1.25)
        fill = color("grey") if style == "caption" else color("ink")
        y = t + b.px(14) + lh // 2
        x1 = left + m
        boxes = [b.text(x1, y + i * lh, s, style, fill) for i, s in enumerate(lines)]
        b.element((x1, boxes[0][1], max(bx[2] for bx in boxes), boxes[-1][3]), text=w.text,
                  class_name="android.widget.TextView", resource_id="text")
    elif isinstance(w, ui.Section):
        box = b.text(left + m, (t + bt) // 2 + b.px(8), w.text, "caption", color("accent"))
        b.element(box, text=w.text, class_name="android.widget.TextView", resource_id="section")
    elif isinstance(w, ui.Banner):
        _banner(b, w, left + m, t + b.px(16), r - m, bt - b.px(16))
    elif isinstance(w, ui.Chips):
        x = left + m
        for chip in w.items:
            cw = text_width(chip.text, b.font("sub")) + b.px(72)
            box = (x, t + b.px(18), min(x + cw, r - m), bt - b.px(18))
            fill = color("accent") if chip.selected else color("white")
            b.rect(box, fill, radius=b.px(47), outline=color("accent"), width=max(1, b.px(3)))
            b.text((box[0] + box[2]) // 2, (box[1] + box[3]) // 2, chip.text, "sub",
                   color("white") if chip.selected else color("accent"), anchor="mm",
                   max_w=box[2] - box[0] - b.px(20))
            b.element(box, click=chip.on, text=chip.text, checkable=True, checked=chip.selected,
                      selected=chip.selected, class_name="com.google.android.material.chip.Chip",
                      resource_id="chip")
            x += cw + b.px(24)
    elif isinstance(w, ui.Bubble):
        _bubble(b, w, left + m, t, r - m, bt)
    elif isinstance(w, ui.MapView):
        _map(b, w, left, t, r, bt)
    else:
        raise TypeError(f"not a widget: {w!r}")


def _row(b: _Builder, w: ui.Row, left, t, r, bt) -> None:
    m = b.px(theme.MARGIN)
    x = left + m
    cy = (t + bt) // 2
    if w.icon:
        rad = b.px(48)
        b.ops.append(("circle", x + rad, cy, rad, color(w.color)))
        b.text(x + rad, cy, w.icon[:2], "icon", color("white"), anchor="mm")
        x += 2 * rad + b.px(36)
    right = r - m
    if w.checked is not None:
        sw, sh = b.px(112), b.px(60)
        sbox = (right - sw, cy - sh // 2, right, cy + sh // 2)
        right = sbox[0] - b.px(24)
    elif w.trailing:
        tw = min(text_width(w.trailing, b.font("sub")), (r - left) // 3)
        tbox = b.text(r - m, cy, w.trailing, "sub", color("grey"), anchor="rm", max_w=tw)
        right = tbox[0] - b.px(24)
    # the row itself first (the parent), then its parts
    b.element((left, t, r, bt), click=w.on, long=w.long, text=w.text, resource_id=w.id,
              class_name="android.widget.LinearLayout" if w.sub else "android.widget.TextView",
              checkable=w.checked is not None, checked=bool(w.checked), selected=w.selected)
    if w.sub:
        b.text(x, cy - b.px(28), w.text, "body", color("ink"), max_w=right - x)
        sub_box = b.text(x, cy + b.px(36), w.sub, "sub", color("grey"), max_w=right - x)
        b.element(sub_box, text=_fit(w.sub, b.font("sub"), right - x),
                  class_name="android.widget.TextView", resource_id="summary")
    else:
        b.text(x, cy, w.text, "body", color("ink"), max_w=right - x)
    if w.checked is not None:
        on = bool(w.checked)
        b.rect(sbox, color("accent") if on else color("light"), radius=sh // 2)
        kr = sh // 2 - b.px(6)
        kx = sbox[2] - sh // 2 if on else sbox[0] + sh // 2
        b.ops.append(("circle", kx, cy, kr, color("white")))
        b.element(sbox, click=w.on, checkable=True, checked=on, class_name="android.widget.Switch",
                  resource_id="switch_widget", content_desc=w.text)
    elif w.trailing:
        b.element(tbox, text=w.trailing, class_name="android.widget.TextView", resource_id="trailing")
    b.rect((left + m, bt - max(1, b.px(2)), r, bt), color("divider"))


def _button(b: _Builder, w: ui.Button, left, t, r, bt) -> None:
    style = w.style
    fill, ink, outline = {
        "filled": (color("accent"), color("white"), None),
        "danger": (color("danger"), color("white"), None),
        "outlined": (color("white"), color("accent"), color("accent")),
        "text": (color("bg"), color("accent"), None),
    }.get(style, (color("accent"), color("white"), None))
    if not w.enabled:
        fill, ink = color("light"), color("grey")
    b.rect((left, t, r, bt), fill, radius=(bt - t) // 2, outline=outline, width=max(1, b.px(3)))
    b.text((left + r) // 2, (t + bt) // 2, w.text, "button", ink, anchor="mm", max_w=r - left - b.px(30))
    b.element((left, t, r, bt), click=w.on if w.enabled else None, text=w.text, resource_id=w.id,
              class_name="android.widget.Button", enabled=w.enabled)


def _field(b: _Builder, w: ui.Field, left, t, r, bt, ctx) -> None:
    value = ctx["fields"].get(w.id, "")
    focused = ctx["focus"] == w.id
    top = t + b.px(18)
    if w.label:
        b.text(left, top + b.px(22), w.label, "caption", color("grey"))
        top += b.px(56)
    box = (left, top, r, bt - b.px(18))
    b.rect(box, color("white"), radius=b.px(24), outline=color("accent") if focused else color("divider"),
           width=b.px(5) if focused else max(1, b.px(3)))
    cy = (box[1] + box[3]) // 2
    inner_r = box[2] - b.px(28)
    if value:
        inner_r -= b.px(90)
    shown = value if value else w.hint
    size = b.font("body")
    if value and text_width(value, size) > inner_r - box[0] - b.px(36):
        shown = "…" + _tail(value, size, inner_r - box[0] - b.px(36))
    tb = b.text(box[0] + b.px(36), cy, shown, "body", color("ink") if value else color("grey"),
                max_w=inner_r - box[0] - b.px(36))
    if focused:  # the caret
        cx = tb[2] + b.px(4) if value else box[0] + b.px(36)
        b.rect((cx, cy - b.px(30), cx + max(2, b.px(4)), cy + b.px(30)), color("accent"))
    b.element(box, click=ui.focus(w.id), text=value, content_desc=w.hint, resource_id=w.id,
              class_name="android.widget.EditText", editable=True, focused=focused)
    if value:
        cb = (box[2] - b.px(100), cy - b.px(40), box[2] - b.px(20), cy + b.px(40))
        b.ops.append(("circle", (cb[0] + cb[2]) // 2, cy, b.px(30), color("light")))
        b.ops.append(("cross", (cb[0] + cb[2]) // 2, cy, b.px(13), color("grey"), max(2, b.px(5))))
        b.element(cb, click=ui.clear(w.id), content_desc="Clear text", resource_id=f"{w.id}_clear",
                  class_name="android.widget.ImageButton")


def _tail(s: str, size: int, max_w: int) -> str:
    while s and text_width(s, size) > max_w - text_width("…", size):
        s = s[1:]
    return s


def _banner(b: _Builder, w: ui.Banner, left, t, r, bt) -> None:
    b.rect((left, t, r, bt), color(w.color), radius=b.px(36))
    pad = b.px(44)
    b.text(left + pad, t + b.px(48), "Sponsored", "caption", color("white"))
    b.text(left + pad, t + b.px(112), w.title, "title", color("white"), max_w=r - left - 2 * pad)
    if w.sub:
        b.text(left + pad, t + b.px(176), w.sub, "sub", color("white"), max_w=r - left - 2 * pad)
    b.element((left, t, r, bt), click=w.on, text=w.title, content_desc=f"Sponsored: {w.title}",
              resource_id=w.id, class_name="android.widget.FrameLayout")


def _bubble(b: _Builder, w: ui.Bubble, left, t, r, bt) -> None:
    size = b.font("body")
    lines = wrap(w.text, size, int((r - left) * 0.7))
    lh = int(line_height(size) * 1.2)
    bw = max(text_width(s, size) for s in lines) + b.px(72)
    box = (r - bw, t + b.px(12), r, bt - b.px(12)) if w.out else (left, t + b.px(12), left + bw, bt - b.px(12))
    b.rect(box, color("bubble_out") if w.out else color("bubble_in"), radius=b.px(40))
    ink = color("white") if w.out else color("ink")
    y = box[1] + b.px(24) + lh // 2
    for i, s in enumerate(lines):
        b.text(box[0] + b.px(36), y + i * lh, s, "body", ink)
    b.element(box, long=w.long, text=w.text, resource_id="message_text",
              class_name="android.widget.TextView")


def _map(b: _Builder, w: ui.MapView, left, t, r, bt) -> None:
    b.rect((left, t, r, bt), color("map"))
    s = w.seed
    b.rect((left, t + (bt - t) * (3 + s % 3) // 10, r, t + (bt - t) * (4 + s % 3) // 10), color("water"))
    for i in range(5):
        x = left + (r - left) * (1 + 2 * i + s % 2) // 11
        b.ops.append(("line", x, t, x + b.px(60), bt, color("road"), b.px(22)))
        y = t + (bt - t) * (1 + 2 * i) // 10
        b.ops.append(("line", left, y, r, y - b.px(40), color("road"), b.px(18)))
    px_, py_ = left + (r - left) * (5 + s % 3) // 10, t + (bt - t) * (4 + s % 4) // 10
    if w.route:
        sx, sy = left + (r - left) // 6, bt - (bt - t) // 8
        b.ops.append(("line", sx, sy, sx, py_, color("accent"), b.px(16)))
        b.ops.append(("line", sx, py_, px_, py_, color("accent"), b.px(16)))
        b.ops.append(("circle", sx, sy, b.px(24), color("accent")))
    b.ops.append(("circle", px_, py_ - b.px(40), b.px(36), color("red")))
    b.ops.append(("circle", px_, py_ - b.px(40), b.px(12), color("white")))
    desc = f"Map: route to {w.label}" if w.route else f"Map: {w.label}" if w.label else "Map"
    b.element((left, t, r, bt), content_desc=desc, resource_id="map", class_name="android.view.View")


# -- screen ----------------------------------------------------------------------------
def layout_screen(
    *,
    width: int,
    height: int,
    package: str,
    app_color: str,
    view: ui.View | None,
    loading: bool,
    off: int,
    fields: dict[str, str],
    focus: str | None,
    overlay: ui.Dialog | ui.Menu | None,
    chrome: Chrome,
    home: ui.Home | None = None,
) -> Layout:
    """Lays out one screen (the home screen, or an app's view scrolled by ``off``, under its
    overlay) with the system chrome: what it draws, its UI elements and what tapping each does."""
    b = _Builder(width, height, package)
    px = b.px
    ctx = {"fields": fields, "focus": focus}
    b.rect((0, 0, width, height), color("bg"))
    sb_h, nav_h = px(theme.STATUS_H), px(theme.NAV_H)
    bottom = height - nav_h
    all_fields: dict[str, ui.Field] = {}
    scroll: Scroll | None = None
    body_index: dict[str, int] = {}
    keyboard = chrome.keyboard

    if home is not None:
        _home(b, home, sb_h, bottom, ctx)
    elif view is not None:
        top = _app_bar(b, view, app_color, sb_h)
        for w in (*view.header, *view.body, *view.footer):
            if isinstance(w, ui.Field):
                all_fields[w.id] = w
        if loading:
            _loading(b, app_color, top, bottom)
        else:
            scroll = _view(b, view, app_color, top, bottom, off, keyboard, ctx, body_index)
    outside = None
    if overlay is not None:
        outside = _overlaid(b, overlay, bottom, keyboard, all_fields, ctx)
        scroll = None
    visible_fields = frozenset(e.resource_id.rsplit("/", 1)[-1] for e in b.elements if e.editable)
    _system_chrome(b, chrome, sb_h, bottom, nav_h)
    return Layout(tuple(b.elements), tuple(b.acts), tuple(b.ops), scroll, all_fields,
                  visible_fields, outside, body_index)


def _app_bar(b: _Builder, view: ui.View, app_color: str, top: int) -> int:
    """Draws the view's app bar below ``top`` (Navigate up, the title, the action icons, More
    options); returns where the bar ends."""
    px, width = b.px, b.w
    bar = color(view.bar_color or app_color)
    ab_h = px(theme.APPBAR_H)
    b.rect((0, top, width, top + ab_h), bar)
    x = px(40)
    if view.back:
        bb = (px(16), top + px(24), px(136), top + ab_h - px(24))
        b.ops.append(("arrow", (bb[0] + bb[2]) // 2, (bb[1] + bb[3]) // 2, px(34), color("white")))
        b.element(bb, click=ui.POP, content_desc="Navigate up", resource_id="navigate_up",
                  class_name="android.widget.ImageButton")
        x = px(160)
    rx = width - px(24)
    icon_boxes = []
    icons = list(view.actions)
    if view.menu:
        icons.append(ui.IconButton("More options", "@dots", ui.overlay(view.menu)))
    for ib in reversed(icons):
        box = (rx - px(120), top + px(24), rx, top + ab_h - px(24))
        icon_boxes.append((box, ib))
        rx -= px(128)
    tb = b.text(x, top + ab_h // 2, view.title, "appbar", color("white"), max_w=rx - x - px(16))
    b.element(tb, text=view.title, resource_id="title", class_name="android.widget.TextView")
    for box, ib in reversed(icon_boxes):
        cx, cy = (box[0] + box[2]) // 2, (box[1] + box[3]) // 2
        if ib.letter == "@dots":
            for dy in (-px(20), 0, px(20)):
                b.ops.append(("circle", cx, cy + dy, px(7), color("white")))
        else:
            b.ops.append(("circle", cx, cy, px(46), _shade(bar, 0.82)))
            b.text(cx, cy, ib.letter, "icon", color("white"), anchor="mm")
        b.element(box, click=ib.on, content_desc=ib.desc, resource_id=_rid(ib.desc),
                  class_name="android.widget.ImageButton")
    return top + ab_h


def _loading(b: _Builder, app_color: str, top: int, bottom: int) -> None:
    """Draws the spinner and "Loading…" between ``top`` and ``bottom``."""
    px, width = b.px, b.w
    cy = (top + bottom) // 2
    b.ops.append(("ring", width // 2, cy - px(110), px(56), color(app_color), px(12)))
    tb = b.text(width // 2, cy + px(20), "Loading…", "body", color("grey"), anchor="mm")
    b.element(tb, text="Loading…", resource_id="loading", class_name="android.widget.TextView")


def _view(b: _Builder, view: ui.View, app_color: str, top: int, bottom: int, off: int, keyboard: bool, ctx,
          body_index: dict[str, int]) -> Scroll | None:
    """Draws the view below its app bar: the header, the footer (above the keyboard or the
    tabs), the body scrolled by ``off`` between them, the floating button, the tabs; returns the
    body's scroll where it scrolls."""
    px, width = b.px, b.w
    inner = width - 2 * px(theme.MARGIN)
    for w in view.header:
        h = widget_height(b, w, inner)
        draw_widget(b, w, 0, top, width, top + h, ctx)
        top += h
    low = bottom
    if keyboard:
        low -= px(theme.KEYBOARD_H)
    elif view.tabs:
        low -= px(theme.TABS_H)
    for w in reversed(view.footer):
        h = widget_height(b, w, inner)
        draw_widget(b, w, 0, low - h, width, low, ctx)
        low -= h
    scroll = _body(b, view, top, low, off, inner, ctx, body_index)
    if view.fab is not None and not keyboard:
        _fab(b, view.fab, app_color, low)
    if view.tabs and not keyboard:
        _tabs(b, view.tabs, app_color, bottom)
    return scroll


def _body(b: _Builder, view: ui.View, top: int, low: int, off: int, inner: int, ctx,
          body_index: dict[str, int]) -> Scroll | None:
    """Draws the rows of the view's body that fit between ``top`` and ``low`` from row ``off``
    (clamped), with a scrollbar; fills ``body_index`` (a field's row); returns the scroll."""
    px, width = b.px, b.w
    scroll: Scroll | None = None
    heights = [widget_height(b, w, inner) for w in view.body]
    view_h = max(low - top, 0)
    max_off = _max_off(heights, view_h)
    off = min(max(off, 0), max_off)
    for i, w in enumerate(view.body):
        if isinstance(w, ui.Field):
            body_index[w.id] = i
    if max_off > 0:
        scroll = Scroll((0, top, width, low), off, max_off, sum(heights) / len(heights))
        b.element(scroll.bounds, scrollable=True, resource_id="list",
                  class_name="androidx.recyclerview.widget.RecyclerView")
    y = top
    for w, h in zip(view.body[off:], heights[off:]):
        if y + h > low:
            break
        draw_widget(b, w, 0, y, width, y + h, ctx)
        y += h
    if scroll is not None:  # a scrollbar thumb
        frac = view_h / max(sum(heights), 1)
        th = max(int(view_h * frac), px(60))
        ty = top + int((view_h - th) * off / max_off)
        b.rect((width - px(14), ty, width - px(4), ty + th), color("light"), radius=px(5))
    return scroll


def _fab(b: _Builder, fab: ui.Button, app_color: str, low: int) -> None:
    """Draws the floating action button above ``low``, at the right."""
    px, width = b.px, b.w
    fw = text_width(fab.text, b.font("button")) + px(120)
    fb = (width - px(48) - fw, low - px(200), width - px(48), low - px(48))
    b.rect(fb, color(app_color), radius=px(44))
    b.text((fb[0] + fb[2]) // 2, (fb[1] + fb[3]) // 2, fab.text, "button",
           color("white"), anchor="mm")
    b.element(fb, click=fab.on, text=fab.text, resource_id="fab",
              class_name="android.widget.Button")


def _tabs(b: _Builder, tabs: tuple[ui.Tab, ...], app_color: str, bottom: int) -> None:
    """Draws the tab bar above ``bottom``, the selected tab highlighted."""
    px, width = b.px, b.w
    tt = bottom - px(theme.TABS_H)
    b.rect((0, tt, width, bottom), color("white"))
    b.rect((0, tt, width, tt + max(1, px(2))), color("divider"))
    n = len(tabs)
    for i, tab in enumerate(tabs):
        box = (width * i // n, tt, width * (i + 1) // n, bottom)
        ink = color(app_color) if tab.selected else color("grey")
        if tab.selected:
            b.rect((box[0] + px(40), tt + px(20), box[2] - px(40), tt + px(110)),
                   _tint(color(app_color)), radius=px(45))
        b.text((box[0] + box[2]) // 2, tt + px(65), tab.text, "sub", ink, anchor="mm",
               max_w=box[2] - box[0] - px(16))
        b.element(box, click=tab.on, text=tab.text, selected=tab.selected,
                  resource_id="tab", class_name="android.widget.FrameLayout")


def _overlaid(b: _Builder, overlay: ui.Dialog | ui.Menu, bottom: int, keyboard: bool, all_fields: dict[str, ui.Field],
              ctx):
    """Dims what is drawn, drops its elements and draws ``overlay`` in their place (its fields
    into ``all_fields``); returns what a tap outside it does (a menu's: dismiss it)."""
    px = b.px
    outside = None
    b.ops.append(("dim",))
    b.elements.clear()
    b.acts.clear()
    if isinstance(overlay, ui.Menu):
        outside = ui.DISMISS
    for w in getattr(overlay, "body", ()):
        if isinstance(w, ui.Field):
            all_fields[w.id] = w
    _overlay(b, overlay, bottom - (px(theme.KEYBOARD_H) if keyboard else 0), ctx)
    return outside


def _system_chrome(b: _Builder, chrome: Chrome, sb_h: int, bottom: int, nav_h: int) -> None:
    """Draws the system's parts over the app: the status bar, the keyboard, a toast, the
    navigation bar."""
    px, width, height, keyboard = b.px, b.w, b.h, chrome.keyboard
    b.extend(_static(_status_bar, width, height, sb_h, chrome.clock, chrome.battery, chrome.wifi))
    if keyboard:
        b.extend(_static(_keyboard, width, height, bottom))
    if chrome.toast:
        tw = text_width(chrome.toast, b.font("sub")) + px(96)
        ty = bottom - (px(theme.KEYBOARD_H) if keyboard else px(theme.TABS_H)) - px(150)
        box = ((width - tw) // 2, ty, (width + tw) // 2, ty + px(100))
        b.rect(box, (60, 60, 66), radius=px(50))
        b.text(width // 2, ty + px(50), chrome.toast, "sub", color("white"), anchor="mm")
        b.element(box, text=chrome.toast, package=SYSTEM_PKG, class_name="android.widget.Toast",
                  resource_id="android:id/message")
    b.extend(_static(_nav_bar, width, height, bottom, nav_h))


def _home(b: _Builder, home: ui.Home, top: int, bottom: int, ctx) -> None:
    px, w = b.px, b.w
    b.rect((0, top, w, bottom), (52, 74, 110))
    b.rect((0, top + (bottom - top) * 2 // 3, w, bottom), (70, 96, 140))
    tb = b.text(px(72), top + px(130), home.date, "title", color("white"))
    b.element(tb, text=home.date, resource_id="date", class_name="android.widget.TextView")
    y = top + px(230)
    if home.promo is not None:
        draw_widget(b, home.promo, 0, y, w, y + px(theme.BANNER_H), ctx)
        y += px(theme.BANNER_H) + px(30)
    cols, cell_h = 4, px(300)
    cell_w = w // cols
    for i, icon in enumerate(home.icons):
        cx = cell_w * (i % cols) + cell_w // 2
        cy = y + cell_h * (i // cols) + px(110)
        box = (cx - px(80), cy - px(80), cx + px(80), cy + px(80))
        b.rect(box, color(icon.color), radius=px(40))
        b.text(cx, cy, icon.letter, "big", color("white"), anchor="mm")
        lb = b.text(cx, cy + px(125), icon.name, "sub", color("white"), anchor="mm", max_w=cell_w - px(10))
        b.element((box[0] - px(30), box[1] - px(10), box[2] + px(30), lb[3] + px(6)), click=icon.on,
                  long=icon.long, text=icon.name, content_desc=icon.name, resource_id="icon",
                  class_name="android.widget.TextView")


def _max_off(heights: list[int], view_h: int) -> int:
    total = 0
    for i in range(len(heights) - 1, -1, -1):
        total += heights[i]
        if total > view_h:
            return i + 1 if i + 1 < len(heights) else len(heights) - 1
    return 0


def _rid(desc: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in desc.lower()).strip("_")


def _shade(c, f):
    return tuple(int(v * f) for v in c)


def _tint(c):
    return tuple(int(v * 0.18 + 255 * 0.82) for v in c)


def _overlay(b: _Builder, ov, low: int, ctx) -> None:
    px, w = b.px, b.w
    left, r = px(72), w - px(72)
    inner = r - left - 2 * px(theme.MARGIN)
    if isinstance(ov, ui.Menu):
        ih = px(140)
        h = ih * len(ov.items) + px(32)
        t = max(px(theme.STATUS_H) + px(40), (low - h) // 2)
        left = px(180)
        r = w - px(180)
        b.rect((left, t, r, t + h), color("white"), radius=px(24))
        y = t + px(16)
        for label, act in ov.items:
            b.text(left + px(56), y + ih // 2, label, "body", color("ink"), max_w=r - left - px(80))
            b.element((left, y, r, y + ih), click=act, text=label, resource_id="menu_item",
                      class_name="android.widget.TextView")
            y += ih
        return
    heights = [widget_height(b, x, inner) for x in ov.body]
    title_size = b.font("title")
    text_lines = wrap(ov.text, b.font("body"), r - left - px(112)) if ov.text else ()
    tlh = int(line_height(b.font("body")) * 1.25)
    h = px(150) + len(text_lines) * tlh + sum(heights) + (px(170) if ov.buttons else px(40))
    t = max(px(theme.STATUS_H) + px(20), (low - h) // 2)
    b.rect((left, t, r, t + h), color("white"), radius=px(40))
    tb = b.text(left + px(56), t + px(90), ov.title, "title", color("ink"), max_w=r - left - px(112))
    b.element(tb, text=ov.title, resource_id="alertTitle", class_name="android.widget.TextView")
    del title_size
    y = t + px(150)
    if text_lines:
        boxes = [b.text(left + px(56), y + i * tlh + tlh // 2, s, "body", color("grey"))
                 for i, s in enumerate(text_lines)]
        b.element((left + px(56), boxes[0][1], max(x[2] for x in boxes), boxes[-1][3]), text=ov.text,
                  resource_id="message", class_name="android.widget.TextView")
        y += len(text_lines) * tlh
    for x, hh in zip(ov.body, heights):
        draw_widget(b, x, left, y, r, y + hh, ctx)
        y += hh
    if ov.buttons:
        bx = r - px(40)
        for btn in reversed(ov.buttons):
            bw = text_width(btn.text, b.font("button")) + px(80)
            box = (bx - bw, y + px(30), bx, y + px(150))
            ink = color("danger") if btn.style == "danger" else color("accent")
            b.rect(box, _tint(ink), radius=px(60))
            b.text((box[0] + box[2]) // 2, (box[1] + box[3]) // 2, btn.text, "button", ink, anchor="mm")
            b.element(box, click=btn.on, text=btn.text, resource_id=btn.id,
                      class_name="android.widget.Button")
            bx = box[0] - px(24)


def _status_bar(b: _Builder, sb_h: int, clock: str, battery: int, wifi: bool) -> None:
    px, w = b.px, b.w
    b.rect((0, 0, w, sb_h), color("statusbar"))
    box = b.text(px(48), sb_h // 2, clock, "status", color("ink"))
    b.element(box, text=clock, package=SYSTEM_PKG, resource_id="clock",
              class_name="android.widget.TextView")
    bx = b.text(w - px(48), sb_h // 2, f"{battery}%", "status", color("ink"), anchor="rm")
    b.element(bx, content_desc=f"Battery {battery} percent", package=SYSTEM_PKG,
              resource_id="battery", class_name="android.widget.TextView")
    if wifi:
        cx = bx[0] - px(50)
        b.ops.append(("wedge", cx, sb_h // 2 + px(16), px(30), color("ink")))
        b.element((cx - px(30), sb_h // 2 - px(14), cx + px(30), sb_h // 2 + px(16)),
                  content_desc="Wi-Fi connected", package=SYSTEM_PKG, resource_id="wifi",
                  class_name="android.widget.ImageView")


def _keyboard(b: _Builder, bottom: int) -> None:
    px, w = b.px, b.w
    top = bottom - px(theme.KEYBOARD_H)
    kh, pad = px(theme.KEY_H), px(10)
    kw = (w - px(24)) / 10
    keys: list[tuple[tuple[int, int, int, int], str, str]] = []  # box, label, key
    y = top + px(20)
    for r_i, row in enumerate(KEY_ROWS):
        x0 = px(12) + (10 - len(row)) * kw / 2 if r_i < 2 else px(12) + kw * 1.5
        if r_i == 2:
            x0 = px(12) + kw * 0.5
        for i, ch in enumerate(row):
            x = x0 + i * kw
            keys.append(((int(x + pad / 2), y, int(x + kw - pad / 2), y + kh - pad), ch, ch))
        if r_i == 2:
            x = x0 + len(row) * kw
            keys.append(((int(x + pad / 2), y, int(x + 2 * kw - pad / 2), y + kh - pad), "DEL", "del"))
        y += kh
    spec = ((",", ",", 1.5), ("space", " ", 5.0), (".", ".", 1.5), ("enter", "enter", 2.0))
    x = px(12)
    for label, key, span in spec:
        keys.append(((int(x + pad / 2), y, int(x + span * kw - pad / 2), y + kh - pad), label, key))
        x += span * kw
    sub: list[tuple] = [("rect", (0, top, w, bottom), color("kbd"), 0, None, 0)]
    for box, label, key in keys:
        fill = color("accent") if key == "enter" else color("key")
        sub.append(("rect", box, fill, px(14), None, 0))
        size = b.font("key") if len(label) == 1 else b.font("sub")
        tw, lh = text_width(label, size), line_height(size)
        ink = color("white") if key == "enter" else color("keyink")
        sub.append(("text", (box[0] + box[2] - tw) // 2, (box[1] + box[3] - lh) // 2, label, size, ink))
        desc = {"del": "Delete", " ": "Space", "enter": "Enter"}.get(key, "")
        b.element(box, click=("key", key), text=label if len(label) == 1 else "", content_desc=desc,
                  package=KEYBOARD_PKG, resource_id=f"key_{_rid(desc or label) or 'punct'}",
                  class_name="android.inputmethodservice.Keyboard$Key")
    b.ops.append(("group", ("keyboard", w, top, bottom), (0, top, w, bottom), tuple(sub)))


def _nav_bar(b: _Builder, bottom: int, nav_h: int) -> None:
    px, w = b.px, b.w
    b.rect((0, bottom, w, bottom + nav_h), color("navbar"))
    cy = bottom + nav_h // 2
    back = (w // 4 - px(80), bottom + px(16), w // 4 + px(80), bottom + nav_h - px(16))
    home = (w // 2 - px(80), bottom + px(16), w // 2 + px(80), bottom + nav_h - px(16))
    b.ops.append(("tri", w // 4, cy, px(26), color("white")))
    b.ops.append(("ring", w // 2, cy, px(28), color("white"), px(6)))
    b.element(back, click=("sys", "Back"), content_desc="Back", package=SYSTEM_PKG, resource_id="back",
              class_name="android.widget.ImageView")
    b.element(home, click=("sys", "Home"), content_desc="Home", package=SYSTEM_PKG, resource_id="home",
              class_name="android.widget.ImageView")


__all__ = ["Chrome", "Layout", "Scroll", "layout_screen", "wrap", "color"]
