"""Reading a screen: the one reader of a UI element tree, shared by the offline agents, the
recycler and intent generation.

:func:`read_screen` digests an observation once (cached per observation): what can be
tapped, typed into, scrolled; every visible text; toasts, dialogs, switches, rows of
choices; the positions of texts and buttons, so that two screens of one page can be
compared ("the value in this slot changed", "this button became another").  It reads the
UI tree only, never pixels and never ground truth.  The word lists here (loading, success,
error, submit) are the only ones: every reader of a screen uses these.
"""

from __future__ import annotations

import re
import weakref
from dataclasses import dataclass
from typing import Sequence

from m2agents.offline.intent import Value, norm
from m2core.environment import Observation, UIElement, element_at

LOADING = re.compile(r"\b(loading|please wait|connecting|processing|refreshing|syncing)\b", re.I)
SUCCESS = re.compile(
    r"\b(sent|saved|added|created|booked|confirmed|scheduled|completed|done|success|successful|"
    r"successfully|placed|updated|deleted|removed|enabled|disabled|turned on|turned off|paid|"
    r"submitted|posted|shared|archived|reserved|purchased|ordered|thank you|all set|is set|"
    r"alarm set|reminder set|renamed|cancelled|canceled|installed|uninstalled|subscribed|"
    r"calling|copied|marked as read|stopped|muted|unmuted|forwarded)\b",
    re.I,
)
ERROR = re.compile(
    r"\b(error|failed|failure|invalid|not valid|not found|unable to|can't|cannot|denied|went wrong|"
    r"incorrect|declined|unavailable|no results|try again|no network|nothing to|choose a|not in your)\b"
    r"|\S+ first\b(?! name)",  # "Add a title first"
    re.I,
)
# a control that commits what a form holds
SUBMIT = re.compile(
    r"^(save|send|ok|done|confirm|submit|apply|create|add|book|post|search|go|next|continue|"
    r"set|finish|place order|pay|reserve|update|yes|allow|start|schedule|reply|buy now)\b",
    re.I,
)
# a control that destroys something (not "Clear text", which empties a field)
DESTROY = re.compile(r"^(delete|remove|discard|erase|uninstall|reset|wipe|empty trash|clear (?:all|history|data))\b",
                     re.I)
CANCEL = re.compile(r"^(cancel|no|not now|dismiss|close|keep\b.*)$", re.I)
NAV_UP = re.compile(r"^(navigate up|back)$", re.I)
# a control that starts something new (a floating action button, a "New …" entry)
CREATE = re.compile(r"^(compose|new\b|create|add\b|\+|start (?:a |new )?(?:chat|conversation|message)|write|draft)",
                    re.I)
_LAUNCHER = re.compile(r"launcher|home", re.I)
_KEYBOARD = re.compile(r"keyboard|inputmethod", re.I)
_SYSTEM_UI = "com.android.systemui"


@dataclass(frozen=True, eq=False)
class Screen:
    """An observation digested: what a person reads on it and what it affords."""

    elements: tuple[UIElement, ...]
    width: int
    height: int
    app: str  # the foreground package
    hash: str  # the observation's UI hash: the screen's identity
    home: bool  # the launcher is in front
    clickables: tuple[tuple[UIElement, str], ...]  # (element, label incl. the texts inside it)
    editables: tuple[UIElement, ...]
    focused: UIElement | None
    scrollables: tuple[UIElement, ...]
    text: str  # all visible content text, one line per element
    text_norm: str
    loading: bool
    lines: frozenset[str]  # every visible content label, normalised
    static: tuple[str, ...]  # normalised texts of elements that are neither editable nor toasts
    fields: tuple[str, ...]  # normalised texts inside editable fields
    toasts: tuple[str, ...]
    dialog: str  # a dialog's title and message, normalised
    switches: tuple[tuple[str, bool], ...]  # (label, checked) of on/off switches
    choices: tuple[tuple[str, bool], ...]  # (label, checked) of options in a row of choices
    slots: tuple[tuple[str, str], ...]  # (where, text) of non-clickable texts, to see a value change
    buttons: tuple[tuple[str, str], ...]  # (where, label) of clickables
    title: str  # the top-most text of the page, normalised

    @property
    def shown(self) -> str:
        """The screen's static texts, field contents and toasts, one per line."""
        return "\n".join(self.static + self.fields + self.toasts)

    @property
    def static_text(self) -> str:
        """The screen's static texts and toasts, one per line."""
        return "\n".join(self.static + self.toasts)

    def similar(self, other: "Screen") -> float:
        """Jaccard overlap of the two screens' static texts (same page, other state: >= 0.5)."""
        a, b = set(self.static), set(other.static)
        return len(a & b) / max(len(a | b), 1)

    def shows(self, text: str) -> bool:
        """Whether ``text`` (normalised) is one of the screen's lines."""
        t = norm(text)
        return bool(t) and t in self.lines


def element_label(el: UIElement, elements: Sequence[UIElement]) -> str:
    """The element's own label, else the texts of the non-clickable elements inside it."""
    if el.label:
        return el.label
    left, t, r, b = el.bounds
    inner = [
        e.label
        for e in elements
        if e is not el and e.label and not e.clickable
        and left <= e.bounds[0] and t <= e.bounds[1] and e.bounds[2] <= r and e.bounds[3] <= b
    ]
    return " ".join(dict.fromkeys(inner))


def inside(a: UIElement, b: UIElement) -> bool:
    """Whether ``a``'s box lies within ``b``'s."""
    return (b.bounds[0] <= a.bounds[0] and b.bounds[1] <= a.bounds[1]
            and a.bounds[2] <= b.bounds[2] and a.bounds[3] <= b.bounds[3])


def field_label(el: UIElement) -> str:
    """What goes in an editable field: its description / id, else its (hint) text."""
    rid = el.resource_id.rsplit("/", 1)[-1].replace("_", " ")
    return el.content_desc or rid or el.text or "text field"


def field_text(el: UIElement) -> str:
    """What a field holds (its hint is not content)."""
    return el.text if el.text != el.content_desc else ""


def is_key(el: UIElement) -> bool:
    """A soft-keyboard key: text is entered with ``type``, not key by key."""
    return bool(_KEYBOARD.search(el.package) or _KEYBOARD.search(el.class_name))


def is_chrome(el: UIElement) -> bool:
    """Status bar and navigation bar (clock, battery, Back / Home): not the app's content.
    A toast is kept: it is often the only confirmation an app gives."""
    return el.package == _SYSTEM_UI and "toast" not in el.class_name.casefold()


def is_toast(el: UIElement) -> bool:
    """Whether the element is a toast (by its class name)."""
    return "toast" in el.class_name.casefold()


def app_name_of(package: str) -> str:
    """"com.example.settings" -> "Settings"; the launcher is the home screen ("")."""
    last = (package or "").rsplit(".", 1)[-1]
    if not last or _LAUNCHER.search(last):
        return ""
    return last[:1].upper() + last[1:]


def _where(el: UIElement) -> str:
    left, t, r, b = el.bounds
    return f"{el.resource_id.rsplit('/', 1)[-1]}@{left // 24},{t // 24}"


# one digest per observation object, dropped with it (observations are immutable)
_SCREENS: dict[int, Screen] = {}


def read_screen(obs: Observation) -> Screen:
    """The observation digested (computed once per observation object)."""
    key = id(obs)
    got = _SCREENS.get(key)
    if got is None:
        got = _SCREENS[key] = _read(obs)
        weakref.finalize(obs, _SCREENS.pop, key, None)
    return got


def _read(obs: Observation) -> Screen:
    els = obs.elements
    content = [e for e in els if not is_key(e) and not is_chrome(e)]
    clickables = tuple((el, element_label(el, els) if not el.editable else field_label(el))
                       for el in content if (el.clickable or el.editable) and el.enabled)
    editables = tuple(e for e in content if e.editable and e.enabled)
    text = "\n".join(e.label for e in content if e.label)
    static, fields, toasts, dialog, slots, buttons = [], [], [], [], [], []
    for e in content:
        texts = [t for t in dict.fromkeys((e.text, e.content_desc)) if t]
        if is_toast(e):
            toasts += [norm(t) for t in texts]
            continue
        if e.editable:
            if field_text(e):
                fields.append(norm(e.text))
            continue
        static += [norm(t) for t in texts]
        if e.resource_id.endswith(("alertTitle", "id/message")):
            dialog += [norm(t) for t in texts]
        if e.text and not e.clickable:
            slots.append((_where(e), norm(e.text)))
        if e.clickable:
            lab = element_label(e, els)
            if lab:
                buttons.append((_where(e), norm(lab)))
    # on/off switches: checkable elements that are not one option of a row of choices (chips, tabs)
    checks = [e for e in content if e.checkable]
    switches: dict[str, bool] = {}
    choices: dict[str, bool] = {}
    for e in checks:
        lab = norm(e.text or e.content_desc)
        if not lab:
            continue
        row = {norm(o.text or o.content_desc) for o in checks if abs(o.bounds[1] - e.bounds[1]) < 40} - {""}
        if len(row) <= 1:
            switches[lab] = e.checked
        else:
            choices[lab] = e.checked or choices.get(lab, False)
    tops = sorted((e for e in content if e.text and not e.clickable and not e.editable and not is_toast(e)),
                  key=lambda e: (e.bounds[1], e.bounds[0]))
    return Screen(
        elements=els, width=obs.width, height=obs.height, app=obs.foreground_app or "", hash=obs.ui_hash(),
        home=bool(_LAUNCHER.search(obs.foreground_app or "")),
        clickables=clickables, editables=editables, focused=next((e for e in editables if e.focused), None),
        scrollables=tuple(e for e in content if e.scrollable), text=text, text_norm=norm(text),
        loading=bool(LOADING.search(text)),
        lines=frozenset(norm(e.label) for e in content if e.label), static=tuple(dict.fromkeys(static)),
        fields=tuple(fields), toasts=tuple(toasts), dialog="\n".join(dialog), switches=tuple(switches.items()),
        choices=tuple(choices.items()), slots=tuple(slots), buttons=tuple(buttons),
        title=norm(tops[0].text) if tops else "",
    )


def tap_point(el: UIElement, elements: Sequence[UIElement], want: str = "clickable") -> tuple[int, int] | None:
    """A point inside ``el`` that hits ``el`` itself (not a smaller clickable inside it)."""
    left, t, r, b = el.bounds
    if r - left < 1 or b - t < 1:
        return None
    cx, cy = el.center
    for fx, fy in ((0.5, 0.5), (0.15, 0.5), (0.85, 0.5), (0.5, 0.2), (0.5, 0.8), (0.1, 0.15), (0.9, 0.85)):
        x, y = int(left + (r - left) * fx), int(t + (b - t) * fy)
        x, y = min(max(x, left), r - 1), min(max(y, t), b - 1)
        if element_at(elements, x, y, want) is el:
            return (x, y)
    return None if element_at(elements, cx, cy, want) is not el else (cx, cy)


def value_in(value: Value, text_norm: str) -> bool:
    """Whether an intent value shows in a normalised text (digits alone for numbers and phones)."""
    v = norm(value.text)
    if not v:
        return False
    if value.kind == "number":
        exact = rf"(?<![\w])(?<!\d[.,]){re.escape(v)}(?![\w]|[.,]\d)"  # not a part of "1,000" or "17.99"
    else:
        exact = rf"(?<![\w]){re.escape(v)}(?![\w])" if len(v) <= 4 else re.escape(v)
    if re.search(exact, text_norm):
        return True
    if value.kind == "phone":  # formatted another way: "+1 555-0417" as "(555) 0417"
        digits = re.sub(r"\D", "", v)
        return len(digits) >= 4 and digits in re.sub(r"\D", "", text_norm)
    if value.kind == "number":  # "1,000" for "1000": the same number, not a digit inside another ("1" in "$17.99")
        digits = re.sub(r"\D", "", v)
        return bool(digits) and any(re.sub(r"\D", "", t) == digits
                                    for t in re.findall(r"(?<![\w.,])\d[\d,.]*\d(?![\w])|(?<![\w.,])\d(?![\w])",
                                                        text_norm))
    return False


def in_text(v: Value, text: str) -> bool:
    """Whether the value appears in ``text`` (normalised first; :func:`value_in`)."""
    return value_in(v, norm(text))
