"""The widget vocabulary apps declare their screens in.

A screen builder returns a :class:`View` made of these frozen widgets; the layout turns a
view into UI elements (what agents see) and draw operations (what the renderer paints) in
one pass, so the two cannot disagree.  Behaviour is data too: ``on`` / ``long`` hold an
*act*, a small tuple the phone interprets (see the constructors at the bottom).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

Act = tuple  # ("push", screen, args) | ("call", handler, args) | ...


@dataclass(frozen=True, slots=True)
class Row:
    """A list row: title, optional subtitle, avatar letter, trailing text or a switch."""

    text: str
    sub: str = ""
    icon: str = ""
    color: str = "blue"
    on: Act | None = None
    long: Act | None = None
    trailing: str = ""
    checked: bool | None = None  # a switch on the right when not None
    id: str = "row"
    selected: bool = False  # the current choice in a list of options


@dataclass(frozen=True, slots=True)
class Button:
    text: str
    on: Act | None = None
    style: str = "filled"  # filled | outlined | danger | text
    id: str = "button"
    enabled: bool = True


@dataclass(frozen=True, slots=True)
class Buttons:
    """Buttons side by side (e.g. "Route" beside "Book a ride")."""

    items: tuple[Button, ...]


@dataclass(frozen=True, slots=True)
class Field:
    """An editable text field; its text lives in the screen's frame, keyed by ``id``."""

    id: str
    hint: str
    submit: Act | None = None  # what Enter does while the field is focused
    label: str = ""


@dataclass(frozen=True, slots=True)
class Text:
    text: str
    style: str = "body"  # body | title | caption | price


@dataclass(frozen=True, slots=True)
class Section:
    """A small grey group header ("Favourites", "A", "Today")."""

    text: str


@dataclass(frozen=True, slots=True)
class Banner:
    """A promotional card: a distractor that leads somewhere when tapped."""

    title: str
    sub: str = ""
    on: Act | None = None
    color: str = "orange"
    id: str = "promo"


@dataclass(frozen=True, slots=True)
class Chip:
    text: str
    on: Act | None = None
    selected: bool = False


@dataclass(frozen=True, slots=True)
class Chips:
    items: tuple[Chip, ...]


@dataclass(frozen=True, slots=True)
class Bubble:
    """A chat bubble; outgoing ones sit on the right."""

    text: str
    out: bool = False
    long: Act | None = None


@dataclass(frozen=True, slots=True)
class MapView:
    """A stylised map with a pin (and a route line when ``route``)."""

    label: str = ""
    route: bool = False
    seed: int = 0


@dataclass(frozen=True, slots=True)
class Tab:
    text: str
    on: Act | None = None
    selected: bool = False


@dataclass(frozen=True, slots=True)
class IconButton:
    """An app-bar action such as "Search" or "Cart", drawn as a letter in a circle."""

    desc: str
    letter: str
    on: Act | None = None


Widget = Row | Button | Buttons | Field | Text | Section | Banner | Chips | Bubble | MapView


@dataclass(frozen=True, slots=True)
class View:
    """One screen: a title bar, fixed header, scrolling body, fixed footer, optional tabs."""

    title: str
    body: tuple[Any, ...] = ()
    header: tuple[Any, ...] = ()
    footer: tuple[Any, ...] = ()
    back: bool = True
    actions: tuple[IconButton, ...] = ()
    menu: str | None = None  # overlay opened by the Menu button / "More options"
    fab: Button | None = None
    tabs: tuple[Tab, ...] = ()
    bar_color: str = ""  # app bar colour; "" = the app's colour


@dataclass(frozen=True, slots=True)
class Dialog:
    title: str
    text: str = ""
    body: tuple[Any, ...] = ()  # Fields or Rows (a choice list)
    buttons: tuple[Button, ...] = ()


@dataclass(frozen=True, slots=True)
class Menu:
    """A long-press / overflow popup menu: (label, act) pairs."""

    items: tuple[tuple[str, Act], ...]


# -- acts -------------------------------------------------------------------------
def push(screen: str, /, **args: Any) -> Act:
    """The act of opening ``screen`` with ``args`` on top of the app's stack."""
    return ("push", screen, args)


def replace(screen: str, /, **args: Any) -> Act:
    """The act of replacing the screen on top with ``screen``."""
    return ("replace", screen, args)


def call(handler: str, /, **args: Any) -> Act:
    """The act of calling the app's handler ``handler`` with ``args``."""
    return ("call", handler, args)


def overlay(name: str, /, **args: Any) -> Act:
    """The act of opening the dialog or menu ``name``."""
    return ("overlay", name, args)


def launch(app: str, screen: str | None = None, /, **args: Any) -> Act:
    """Switch to another app, optionally pushing one of its screens (a cross-app intent)."""
    return ("launch", app, screen, args)


POP: Act = ("pop",)
DISMISS: Act = ("dismiss",)


def focus(field_id: str) -> Act:
    """The act of focusing the field ``field_id``."""
    return ("focus", field_id)


def clear(field_id: str) -> Act:
    """The act of clearing the field ``field_id``."""
    return ("clear", field_id)


@dataclass(frozen=True, slots=True)
class AppIcon:
    """A launcher icon: a coloured rounded square with a letter, the app's name beneath."""

    name: str
    letter: str
    color: str
    on: Act | None = None
    long: Act | None = None


@dataclass(frozen=True, slots=True)
class Home:
    """The launcher screen: a date line, a search-style promo and the app grid."""

    date: str
    icons: tuple[AppIcon, ...]
    promo: Banner | None = None
