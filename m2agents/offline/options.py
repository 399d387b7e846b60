"""Options: every action a screen affords (click each clickable, type an intent value into
the focused field, scroll each list, Back, Home, wait, open an app, terminate), each with
its feature vector over :data:`~m2agents.offline.features.FEATURES`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from m2agents.offline.context import Context, step_target
from m2agents.offline.features import FEATURES, row_sums
from m2agents.offline.intent import (
    FIRST_NAME,
    LAST_NAME,
    Value,
    app_hints,
    is_recipient,
    names_word,
    norm,
    overlap,
    own_words,
    stem,
    words_of,
)
from m2agents.offline.screen import (
    CANCEL,
    CREATE,
    DESTROY,
    NAV_UP,
    SUBMIT,
    element_label,
    field_label,
    field_text,
    inside,
    tap_point,
    value_in,
)
from m2core.actions import Action, equivalent, swipe_direction
from m2core.environment import UIElement, element_at


@dataclass
class Option:
    action: Action
    description: str
    target: str  # the text the option is about (a label, a value)
    features: dict[str, float]
    why: str = ""

    def vector(self) -> np.ndarray:
        """The option's features as a float32 vector in the order of FEATURES (absent ones 0)."""
        return np.array([self.features.get(n, 0.0) for n in FEATURES], dtype=np.float32)


_STEP_UP = re.compile(r"^\+$|^(increase|increment|raise|more|plus|add one)\b|\b(increase|increment|plus)\b", re.I)
_STEP_DOWN = re.compile(r"^[-−]$|^(decrease|decrement|lower|less|fewer|minus|remove one)\b"
                        r"|\b(decrease|decrement|minus)\b", re.I)

def shorten(label: str, limit: int = 40) -> str:
    """``label`` with its whitespace collapsed, cut to ``limit`` characters with an ellipsis."""
    label = " ".join(label.split())
    return label if len(label) <= limit else label[: limit - 1] + "…"


def describe(action: Action, target: str = "", field_name: str = "") -> str:
    """The action described with what it acts on ("click 'Wi-Fi'", "type 'x' into 'To'", "swipe up …")."""
    a = action.action
    if a == "click":
        return f"click '{shorten(target)}'" if target else action.describe()
    if a == "long_press":
        return f"long press '{shorten(target)}'" if target else action.describe()
    if a == "type":
        return f"type '{action.text}' into '{shorten(field_name)}'" if field_name else f"type '{action.text}'"
    if a == "swipe":
        direction = swipe_direction(action)
        scroll = {"up": "down", "down": "up", "left": "right", "right": "left"}[direction]
        on = f" on '{shorten(target)}'" if target else ""
        return f"swipe {direction}{on} (scroll {scroll})"
    return action.describe()


def swipe(el: UIElement, direction: str) -> Action:
    """A swipe across the middle 60% of ``el`` with the finger moving ``direction``."""
    left, t, r, b = el.bounds
    cx, cy = el.center
    dx, dy = (r - left) * 0.3, (b - t) * 0.3
    a, z = {
        "up": ((cx, cy + dy), (cx, cy - dy)),
        "down": ((cx, cy - dy), (cx, cy + dy)),
        "left": ((cx + dx, cy), (cx - dx, cy)),
        "right": ((cx - dx, cy), (cx + dx, cy)),
    }[direction]
    return Action(action="swipe", coordinate=a, coordinate2=z)


# the word right before a value says which field it belongs in ("to Alice" → the To field)
_CUE_FIELDS: dict[str, str] = {
    "to": "to recipient contact name destination where address",
    "from": "from origin start pickup",
    "saying": "message text body content compose",
    "says": "message text body content compose",
    "message": "message text body content compose write",
    "text": "message text body content compose write",
    "titled": "title name subject",
    "named": "name title label",
    "called": "name title label",
    "subject": "subject title",
    "note": "note body text description",
    "for": "search query find name",
    "at": "time when location where",
    "on": "date day when",
    "by": "date day when time",
    "as": "name title label",
    "with": "note message text",
    "copy": "cc copy",
    "write": "message text body content compose",
    "about": "subject title topic",
    "cc": "cc copy",
    "find": "search query find",
    "up": "search query find",
    # the object of a verb that makes something is that thing's title or name ("Schedule Haircut")
    "schedule": "title name subject event",
    "create": "title name",
    "new": "title name",
    "add": "name title",
    "make": "title name",
    "plan": "title name subject event",
}
_VERB_CUES = frozenset(("schedule", "create", "new", "add", "make", "plan", "find", "up"))
_KIND_FIELDS: dict[str, str] = {
    "email": r"mail",
    "phone": r"phone|number|mobile|tel",
    "time": r"time|hour|when|alarm",
    "date": r"date|day|when",
    "number": r"amount|number|qty|quantity|count|price|age|min|duration|how many|value",
    "url": r"url|link|address|web",
}


def _named(label: str, intent) -> bool:
    """The intent names this label (every content word of it)."""
    words = set(words_of(label))
    return bool(words) and words <= intent.words


def _moved(a: Action, b: Action) -> bool:
    """Taps well apart: the same label elsewhere is another control (a dialog's button), the
    same label in the same place the one that stayed (a tab, a toolbar)."""
    if a.coordinate is None or b.coordinate is None:
        return False
    return abs(a.coordinate[0] - b.coordinate[0]) + abs(a.coordinate[1] - b.coordinate[1]) > 60


_FREE_TEXT = re.compile(r"\b(compose|write|body|message|text|note|comment|description)\b", re.I)


def _typed_kind(label: str) -> str | None:
    """The kind of value a field's label asks for, when it names one ("Phone" → phone)."""
    low = label.casefold()
    if re.search(r"\bname\b", low):  # "To: name or number" takes a name too
        return None
    if _FREE_TEXT.search(low):
        return None  # "Compose email", "Message text": a free text, whatever it is about
    return next((k for k in ("email", "phone", "time", "date") if re.search(_KIND_FIELDS[k], low)), None)


def _fit(value: Value, label: str, sim: float) -> float:
    """How well ``value`` fits a field labelled ``label`` (about 0..2)."""
    lab_words = set(re.findall(r"[a-z]+", label.casefold()))
    lab_words |= {stem(w) for w in lab_words}
    fit = 0.5 * sim
    pattern = _KIND_FIELDS.get(value.kind)
    free_text = bool(_FREE_TEXT.search(label))
    if pattern and re.search(pattern, label.casefold()) and not free_text:
        fit += 0.6
    elif pattern and free_text:
        fit -= 0.3  # an address or a time is no message body ("Compose email" wants the text)
    elif _typed_kind(label) is not None and (pattern or value.kind in ("name", "quoted", "phrase")):
        fit -= 0.8  # an e-mail address into the Phone field, a name or a message into the Time field
    elif pattern and (FIRST_NAME.search(label) or LAST_NAME.search(label)):
        fit -= 0.8  # an e-mail address or a time is nobody's name
    cue = re.findall(r"[a-z]+", value.cue)
    if cue:
        last = cue[-1]
        # the cue names the field ("subject Holiday photos" → Subject), or says what fields it
        # goes in ("to Alice" → To, Recipient); a verb cue ("Add X") is no field's name ("Add location")
        if (last in lab_words and last not in _VERB_CUES) or set(_CUE_FIELDS.get(last, "").split()) & lab_words:
            fit += 0.7
        if set(cue[:-1]) & lab_words:
            fit += 0.15
    if value.kind in ("quoted", "phrase") and lab_words & {"message", "text", "note", "body", "title", "subject",
                                                           "compose", "search", "name", "content", "comment",
                                                           "description"}:
        fit += 0.2
    if value.kind == "name" and lab_words & {"to", "name", "contact", "recipient", "search", "city", "place",
                                             "destination", "location", "where", "title"}:
        fit += 0.2
    if value.kind == "email" and lab_words & {"to", "recipient", "recipients", "cc", "bcc"}:
        fit += 0.6  # an e-mail address is whom an e-mail goes to
    if value.kind == "name" and _STREET.match(value.text) \
            and re.search(r"address|street|where|location|place", label, re.I):
        fit += 0.6  # "41 Queen's Walk": a house number and a street is an address
    if is_recipient(value):
        if lab_words & _PERSON_FIELDS:
            fit += 0.3
        elif lab_words & _THING_FIELDS:
            fit -= 0.6  # "Invite Carmen to Dentist": Carmen is a guest, not the event's title
    elif value.kind == "name" and (FIRST_NAME.search(label) or LAST_NAME.search(label)):
        if re.search(r"\b(at|in|on|near|from|via)$", value.cue):
            fit -= 0.8  # "works at Tailspin Toys", "lives at 41 Queen's Walk": a place is nobody's name
        elif value.part:
            fit += 0.5  # "Vogel" of "Lena Vogel" for the Last name
    return fit


_SEARCH_FIELD = re.compile(r"search|find|query", re.I)
_CLEAR = re.compile(r"clear\b", re.I)  # a field's Clear control
_STREET = re.compile(r"\d{1,5}[a-z]?\s+[A-Z]")
# the fields a person goes in, and the fields for what is made or said (not who it is for)
_PERSON_FIELDS = frozenset("to recipient recipients guest guests invite invitee invitees attendee attendees "
                           "participant participants people person contact with cc bcc".split())
_THING_FIELDS = frozenset("title subject location where place body message note description company event "
                          "compose content".split())


def _name_part(v: Value, label: str) -> Value:
    """A person's first or last name for a first- / last-name field ("Lucas" of "Lucas Reed")."""
    parts = v.text.split()
    if v.kind != "name" or len(parts) < 2:
        return v
    if FIRST_NAME.search(label):
        return Value(parts[0], "name", v.cue, v.start, part=True)
    if LAST_NAME.search(label):
        return Value(" ".join(parts[1:]), "name", v.cue, v.start + len(parts[0]) + 1, part=True)
    return v


def _raw_fits(ctx: Context, el: UIElement) -> list[tuple[Value, Value, float]]:
    """(the intent's value, the part of it this field takes, its fit here) for the values not
    yet in ``el`` or typed on this path; cached on ``ctx`` per field."""
    key = (el.bounds, field_label(el), field_text(el))
    if key in ctx._field_fits:
        return ctx._field_fits[key]
    label = field_label(el)
    current = norm(field_text(el))
    typed = {norm(t) for t in ctx.typed()}
    whole = [*ctx.intent.values, *ctx.carried()]
    pairs = [(v, _name_part(v, label)) for v in whole]
    pairs = [(v, p) for v, p in pairs if norm(p.text) != current]
    out: list[tuple[Value, Value, float]] = []
    if pairs:
        sims = ctx.embedder.encode([label, *(f"{p.cue} {p.text}" for _, p in pairs)])
        cos = row_sums(sims[1:], sims[0])  # each pair on its own, as in any batch
        carried = set(ctx.carried())
        possessed = ctx.possessed()
        # "a Sunday playlist" for "Playlist name": the value right before the noun the field is
        # the name of is that name (and the others are not: "add Wild Heart" is a song)
        of = re.match(r"\s*([a-z]+)\s+(?:name|title)\s*$", label, re.I)
        named = {(v.text, v.start) for v, _ in pairs
                 if of and v.kind == "name" and _noun_after(ctx.intent.text, v) == stem(of.group(1).casefold())}
        for (v, p), s in zip(pairs, cos):
            f = _fit(p, label, float(s))
            if named:
                f += 0.6 if (v.text, v.start) in named else -0.8
            if p in carried:
                # what the intent asks to bring along; "Alice's email address": the carried text
                # that is an e-mail address above all
                f += 0.4 if p.kind in ctx.intent.words else 0.2
            if any(norm(p.text) == norm(q.text) for q in possessed):
                f -= 0.8  # "to Rosa's address": her address goes there, not her name
            if norm(p.text) in typed or (p.kind == "name" and len(p.text.split()) > 1
                                         and all(norm(w) in typed for w in p.text.split())):
                f -= 0.8  # (a name typed in parts, into the first- and last-name fields, is typed)
            elif value_in(p, ctx.screen.text_norm):
                f -= 0.6  # shown on the form already (entered in another field, or picked)
            out.append((v, p, f))
    ctx._field_fits[key] = out
    return out


def _noun_after(text: str, v: Value) -> str:
    """The stem of the lower-case word right after ``v`` in the intent ("playlist" of "a Sunday playlist")."""
    if text[v.start:v.start + len(v.text)] != v.text:
        return ""
    m = re.match(r"\s+([a-z]+)\b", text[v.start + len(v.text):])
    return stem(m.group(1)) if m else ""


def value_fits(ctx: Context, el: UIElement) -> list[tuple[Value, float]]:
    """Intent values not yet in ``el`` or typed on this path, best fit first.  A value that fits
    another empty field of the form clearly better gives way there ("works at Tailspin Toys" is
    the Company's, not the Address's, though both take a place)."""
    own = _raw_fits(ctx, el)
    # (a search box is no slot of the form: anything may be looked for there)
    others = [] if _SEARCH_FIELD.search(field_label(el)) else [
        e for e in ctx.screen.editables
        if e is not el and not norm(field_text(e)) and not _SEARCH_FIELD.search(field_label(e))]
    best_else: dict[tuple[str, int], float] = {}
    for e in others:
        for v, _p, f in _raw_fits(ctx, e):
            k = (v.text, v.start)
            best_else[k] = max(best_else.get(k, -9.0), f)
    out = []
    for v, p, f in own:
        other = best_else.get((v.text, v.start))
        if other is not None and other > f + 0.1:
            f -= min(0.5 * (other - f), 0.6)
        out.append((p, f))
    out.sort(key=lambda q: -q[1])
    return out


def enumerate_options(ctx: Context, judge_done: float) -> list[Option]:
    """Every action this screen affords, with features, in a stable order."""
    r = _Reading(ctx)
    opts, best_sim = _click_options(ctx, r)
    opts += _long_press_options(ctx, r, best_sim)
    opts += _type_options(ctx, r)
    opts += _scroll_options(ctx, r, best_sim)
    opts += _button_options(r, best_sim)
    opts += _open_options(ctx, r)
    opts += _terminate_options(r, judge_done)
    return opts


class _Reading:
    """What :func:`enumerate_options` reads off the screen and the path before it lists the
    options: what the path did, the intent's values entered, the form and its choices, the
    counts a stepper moves toward."""

    def __init__(self, ctx: Context):
        self.scr, self.intent = ctx.screen, ctx.intent
        self.els = self.scr.elements
        self._read_path(ctx)
        self.hints = app_hints(self.intent.text) if self.scr.home else {}
        self.named_words = own_words(self.intent) if self.scr.home else set()
        self._read_form(ctx)
        self._read_counts()

    def _read_path(self, ctx: Context) -> None:
        scr, intent = self.scr, self.intent
        self.acted = acted = ctx.acted_on()
        self.loop_actions = [s.action for s in ctx.loop_steps()]
        self.last = last = ctx.last
        self.nowhere = nowhere = ctx.last_led_nowhere()
        # the values on screen or typed, and the ones picked on the way (the plant, the contact tapped)
        picked = [t for t in acted if t]
        self.entered = [v for v in intent.values
                        if value_in(v, scr.text_norm) or norm(v.text) in {norm(t) for t in ctx.typed()}
                        or (v.kind == "name" and any(value_in(v, t) for t in picked))]
        self.depth = len(ctx.history) / 10.0
        # "Wild Heart by Ruby Lane": the artist says which song; a row of hers is not that song
        self.qualifiers = {v for u, v in zip(intent.values, intent.values[1:])
                           if v.kind == "name" and u.kind == "name"
                           and re.fullmatch(r"\s+by\s+", intent.text[u.start + len(u.text):v.start])}
        # texts the path carried from an earlier page (a person's detail, what a note says)
        self.contents = [v for v in ctx.carried() if v.kind == "phrase" and len(v.text) > 2]
        # the last step tapped a label, and the screen it led to offers that label again: the app
        # asks to confirm what was just asked for ("Delete" → "Delete event?  Cancel / Delete")
        clicked = last is not None and last.action.action == "click" and not nowhere
        self.asked = norm(step_target(last)) if clicked else ""

    def _read_form(self, ctx: Context) -> None:
        scr, intent = self.scr, self.intent
        self.forms = [e for e in scr.editables if not _SEARCH_FIELD.search(field_label(e))]
        self.focused_fits = focused_fits = value_fits(ctx, scr.focused) if scr.focused is not None else []
        self.pending = float(bool(focused_fits) and focused_fits[0][1] >= 0.6 and not norm(scr.focused.text))
        self.checks = checks = [e for e in scr.elements if e.checkable and (e.text or e.content_desc)]
        self.choice_labels = choice_labels = {norm(e.text or e.content_desc) for e in checks
                                              if sum(abs(o.bounds[1] - e.bounds[1]) < 40 for o in checks) > 1}  # rows
        # what a submit would send: the intent's values entered and the choices it names selected
        self.asked_choices = asked_choices = [e for e in checks if norm(e.text or e.content_desc) in choice_labels
                                              and _named(e.text or e.content_desc, intent)]
        ready = len(self.entered) + sum(e.checked for e in asked_choices)
        self.content = [v for v in intent.values if v.kind != "name"]
        self.frac_ready = ready / (len(intent.values) + len(asked_choices)) if (intent.values or asked_choices) else 0.0

    def _read_counts(self) -> None:
        intent, els = self.intent, self.els
        # a count the intent asks for ("2 x Desk lamp", "add 3 of …"): the small numbers it gives
        self.counts = counts = [int(v.text) for v in intent.values
                                if v.kind == "number" and v.text.isdigit() and int(v.text) <= 99]
        self.numbers = [e for e in els
                        if not e.clickable and not e.editable and re.fullmatch(r"\d{1,3}", (e.text or "").strip())]
        # a stepper's count that is not the intent's yet: that number is not entered, whatever else
        # on the screen shows it ("2 days" is no quantity of 2)
        steppers = [self.stepper(el, lab) for el, lab in self.scr.clickables if el.clickable and not el.editable]
        if any(x > 0 for x in steppers):
            short = [v for v in self.entered if v.kind == "number" and v.text.isdigit() and int(v.text) == counts[0]]
            if short:
                self.entered = [v for v in self.entered if v not in short]
                ready = len(self.entered) + sum(e.checked for e in self.asked_choices)
                self.frac_ready = ready / (len(intent.values) + len(self.asked_choices))

    def path_features(self, action: Action, target: str) -> dict[str, float]:
        """The features every option has: the depth, the home screen, and what the path did
        with this target or action before (visited, a loop, led nowhere, a confirmation)."""
        last, acted, els = self.last, self.acted, self.els
        f: dict[str, float] = {"depth": self.depth, "home_screen": float(self.scr.home)}
        if self.asked and action.action == "click" and norm(target) == self.asked and _moved(action, last.action):
            f["confirm"] = 1.0  # not "visited": the same word, another question
        elif target and norm(target) in acted:
            f["visited"] = float(min(acted[norm(target)], 3))
        if any(equivalent(action, a, els) for a in self.loop_actions):
            f["loop"] = 1.0
        if self.nowhere and last is not None and equivalent(action, last.action, els):
            f["nowhere"] = 1.0
        return f

    def stepper(self, el: UIElement, label: str) -> float:
        """+1: this stepper moves the count beside it toward the intent's count; -1: away, or the
        count is reached already; 0: no stepper, no count."""
        counts, numbers = self.counts, self.numbers
        up, down = bool(_STEP_UP.search(label)), bool(_STEP_DOWN.search(label))
        if not counts or up == down or not numbers:
            return 0.0
        cy = (el.bounds[1] + el.bounds[3]) / 2
        near = min(numbers, key=lambda e: abs((e.bounds[1] + e.bounds[3]) / 2 - cy))
        if abs((near.bounds[1] + near.bounds[3]) / 2 - cy) > 400:
            return 0.0
        now, want = int(near.text.strip()), counts[0]
        return 1.0 if (up and now < want) or (down and now > want) else -1.0


# -- clicks (and focusing fields) -------------------------------------------------------
def _click_items(r: _Reading) -> list[tuple[Action, UIElement, str]]:
    """A tap for each clickable (or editable) on screen, one per distinct point."""
    scr, els = r.scr, r.els
    seen_points: list[Action] = []
    click_items: list[tuple[Action, UIElement, str]] = []
    for el, label in scr.clickables:
        want = "clickable" if el.clickable else "editable"
        p = tap_point(el, els, want)
        if p is None or not (0 <= p[0] < scr.width and 0 <= p[1] < scr.height):
            continue
        a = Action(action="click", coordinate=p)
        if any(equivalent(a, b, els) for b in seen_points):
            continue
        seen_points.append(a)
        click_items.append((a, el, label))
    return click_items


def _click_options(ctx: Context, r: _Reading) -> tuple[list[Option], float]:
    """The taps (each followed by its long press where the element takes one), and the best
    similarity of a tap's label to the intent."""
    intent = r.intent
    click_items = _click_items(r)
    labels = [lab or "unlabeled" for _, _, lab in click_items]
    sims = ctx.sims(labels) if labels else []
    best_sim = max(sims, default=0.0)
    opts: list[Option] = []
    for (a, el, label), s in zip(click_items, sims):
        f = r.path_features(a, label)
        f.update(is_click=1.0, sim=s if label else 0.0, sim_gap=(s - best_sim) if label else -1.0,
                 overlap=overlap(label, intent.words), pending=0.0 if el.focused else r.pending)
        _label_features(ctx, r, f, el, label, s, best_sim)
        _field_features(ctx, r, f, el)
        _form_features(r, f, el, label, s, best_sim)
        opts.append(Option(a, describe(a, label), label, f))
        if el.long_clickable:
            lp = Action(action="long_press", coordinate=a.coordinate, time=1.0)
            g = dict(f, is_click=0.0, is_long_press=1.0, long_press_cue=float(intent.long_press and not r.scr.home),
                     app_hint=0.0)
            g.pop("nowhere", None)
            opts.append(Option(lp, describe(lp, label), label, g))
    return opts, best_sim


def _label_features(ctx: Context, r: _Reading, f: dict[str, float], el: UIElement, label: str, s: float,
                    best_sim: float) -> None:
    """Into ``f``, what a tap's label and the texts of its element say: an intent's value, an
    item, a stepper, a control that creates, destroys, goes up, dismisses, opens an app, clears
    a field, an ad."""
    scr, intent, els = r.scr, r.intent, r.els
    # (a field's own text is what was typed into it, not what it leads to)
    full = norm(label) if el.editable else norm(" ".join([label, element_label(el, els) if el.clickable else el.text]))
    if any(value_in(v, full) for v in intent.values):
        f["value"] = 1.0
    elif any(value_in(v, full) for v in r.contents):
        # what the intent points at, read on the way ("the item on my note"): it matches the
        # intent as well as anything here does
        f.update(value=1.0, sim=max(s, best_sim), sim_gap=0.0)
    if el.clickable and not el.editable:
        # a row names what it opens with the texts inside it (sender, subject, date…)
        row = norm(" ".join(e.label for e in els if e.label and e is not el and inside(e, el)))
        hit = [v for v in intent.values if value_in(v, row) and not value_in(v, norm(label)) and v not in r.qualifiers]
        if hit:
            f["item"] = 1.0
    if el.clickable and not el.editable:
        f["step"] = r.stepper(el, label)
    # (not before the detail the new thing needs is read: "Book a ride to Leo's address"
    # makes no contact in Contacts)
    if intent.creates and not r.forms and CREATE.match(label) and (ctx.owner() is None or ctx.carried()):
        f["creates"] = 1.0  # "Send an email …" on a screen with no form yet: Compose
    if DESTROY.match(label) and not intent.destroys:
        f["destroys"] = 1.0  # "Delete" on the event the intent asks to reschedule
    if NAV_UP.match(label):
        f["nav_up"] = 1.0
        # the app's Back says where it goes, not what: its words are no match for the intent's
        # ("Navigate up" for "Navigate home")
        f.update(sim=0.0, sim_gap=-best_sim, overlap=0.0)
    elif CANCEL.match(label):
        f["dismiss"] = 1.0
    if scr.home and label:
        # the app it names ("in Settings"), else one it says ("to contacts", "by message")
        named = any(norm(a) == norm(label) for a in intent.app_names) or (
            not intent.app_names and names_word(label, r.named_words))
        f["app_hint"] = 1.5 if named else r.hints.get(norm(label), 0.0)
    if _CLEAR.match(label):
        host = next((e for e in scr.editables if inside(el, e)), None)
        # (the text in the way of a value the intent has for that field: the old number)
        fits = value_fits(ctx, host)[:1] if host is not None else []
        # (what holds one of the intent's values is no text in the way: a shared song's message)
        if host is not None and norm(host.text) and not any(value_in(v, norm(host.text)) for v in intent.values) \
                and fits and fits[0][1] >= 0.5:
            # (clearing it is the way to the value: as fitting as tapping the field)
            f.update(clear=1.0 if host.focused else 0.5, field_fit=fits[0][1])
    if re.match(r"(sponsored|ad|advertisement)\b", el.content_desc or el.text, re.I):
        f["sponsored"] = 1.0


def _field_features(ctx: Context, r: _Reading, f: dict[str, float], el: UIElement) -> None:
    """Into ``f``, for a tap on a text field: how well the intent's values fit it, whether it
    holds one already, whether it is focused already."""
    if el.editable:
        f.pop("confirm", None)  # a field that moved (the keyboard opened) asks nothing
        fits = value_fits(ctx, el)
        f["field_fit"] = max(fits[0][1], 0.0) if fits else 0.0
        held = norm(field_text(el))
        if held and any(norm(v.text) == held or value_in(v, held) for v in r.intent.values):
            f["field_done"] = 1.0  # it holds the value (whole, or in the text a share put there)
        if el.focused:
            f["nowhere"] = max(f.get("nowhere", 0.0), 0.5)  # already focused


def _form_features(r: _Reading, f: dict[str, float], el: UIElement, label: str, s: float, best_sim: float) -> None:
    """Into ``f``, what a tap does to the form: submit it (and how ready it is), pick one of a
    row of choices, open a picker for a value, flip the switch the intent names."""
    scr, intent = r.scr, r.intent
    if SUBMIT.search(label or "") and not el.editable and (intent.values or r.asked_choices):  # "Add title" is a field
        f["submit"] = r.frac_ready
        if r.content:  # sending a form the intent's texts are not all in (names are often picked, not typed)
            f["early_submit"] = sum(v not in r.entered for v in r.content) / len(r.content)
    if el.checkable and label and norm(label) in r.choice_labels:
        if _named(label, intent):
            if not el.checked:
                f["choice"] = 1.0  # one of a row of choices (a mode, a size) that the intent names
            else:
                f["toggle_ok"] = 1.0  # chosen already: tapping it again changes nothing
        elif any(_named(o.text or o.content_desc, intent) for o in r.checks
                 if o is not el and abs(o.bounds[1] - el.bounds[1]) < 40):
            f["off_choice"] = 1.0  # the intent names another choice of this row (Walk, not Drive)
    if el.clickable and not el.editable and label and len(label.split()) <= 3:
        # a control that opens a picker for a value the intent gives ("Time" for "at 10:30")
        kinds = {v.kind for v in intent.values if not value_in(v, scr.text_norm)}
        if not scr.home and any(re.search(_KIND_FIELDS[k], label.casefold()) for k in kinds if k in _KIND_FIELDS):
            f["slot_fit"] = 1.0
    # the switch the intent names: its words, or the closest label on screen (not any switch)
    if el.checkable and intent.wants_on is not None and ((s > 0.4 and s >= best_sim - 0.05) or f["overlap"] > 0.5):
        if el.checked != intent.wants_on:
            f["toggle"] = 1.0
        else:
            f["toggle_ok"] = 1.0


def _long_press_options(ctx: Context, r: _Reading, best_sim: float) -> list[Option]:
    """A long press on each element that takes one and is not clickable."""
    els, intent = r.els, r.intent
    opts: list[Option] = []
    for el in els:
        if el.long_clickable and not el.clickable:
            p = tap_point(el, els, "long_clickable")
            if p is None:
                continue
            label = element_label(el, els)
            lp = Action(action="long_press", coordinate=p, time=1.0)
            s = ctx.sims([label or "unlabeled"])[0]
            f = r.path_features(lp, label)
            f.update(is_long_press=1.0, sim=s, sim_gap=s - best_sim, overlap=overlap(label, intent.words),
                     long_press_cue=float(intent.long_press))
            opts.append(Option(lp, describe(lp, label), label, f))
    return opts


# -- typing into the focused field ------------------------------------------------------
def _type_options(ctx: Context, r: _Reading) -> list[Option]:
    """Typing each of the best-fitting intent values into the focused field, and Enter once it
    holds text."""
    scr, intent = r.scr, r.intent
    opts: list[Option] = []
    if scr.focused is not None:
        fl = field_label(scr.focused)
        held = norm(field_text(scr.focused))
        # the field holds one of the intent's values whole: it is done, more text only spoils it
        whole = bool(held) and any(norm(v.text) == held for v in [*intent.values, *ctx.carried()])
        # other text, with a control that clears it: typing would only append to what is in the way
        clearable = bool(held) and not any(value_in(v, held) for v in intent.values) and any(
            _CLEAR.match(lab) and inside(el, scr.focused) for el, lab in scr.clickables)
        for v, fit in ([] if whole or clearable else r.focused_fits[:4]):
            a = Action(action="type", text=v.text)
            f = r.path_features(a, v.text)
            f.pop("visited", None)
            f.update(is_type=1.0, field_fit=fit, append=float(bool(held)))
            opts.append(Option(a, describe(a, field_name=fl), v.text, f,
                               why=f"the intent's {v.kind} {v.text!r} fits '{fl}'"))
        if norm(scr.focused.text):
            a = Action(action="system_button", button="Enter")
            f = r.path_features(a, "Enter")
            filled = any(norm(v.text) == norm(scr.focused.text) for v in intent.values)
            f.update(is_enter=1.0, filled=float(filled))
            opts.append(Option(a, "press Enter", "Enter", f))
    return opts


# -- scrolling --------------------------------------------------------------------------
def _scroll_options(ctx: Context, r: _Reading, best_sim: float) -> list[Option]:
    """A swipe each way along each scrollable, with how much of the intent is not on screen."""
    scr, intent, els = r.scr, r.intent, r.els
    wanted = [v for v in intent.values if not value_in(v, scr.text_norm)]
    unseen = (len(wanted) / len(intent.values)) if intent.values else 0.0
    unseen = max(unseen, 1.0 - max(best_sim, 0.0) * 1.6)
    opts: list[Option] = []
    for el in scr.scrollables:
        left, t, r_, b = el.bounds
        dirs = ("up", "down") if (b - t) >= (r_ - left) * 0.5 else ("left", "right")
        label = element_label(el, els) if el.label else (el.resource_id.rsplit("/", 1)[-1] or "list")
        for d in dirs:
            a = swipe(el, d)
            f = r.path_features(a, "")
            same = sum(1 for s in ctx.history if s.action.action == "swipe" and swipe_direction(s.action) == d)
            f.update(is_scroll=1.0, unseen=max(0.0, unseen) * (1.0 if d in ("up", "left") else 0.5),
                     scrolled=float(same), pending=r.pending)
            opts.append(Option(a, describe(a, shorten(label, 20)), "", f))
    return opts


# -- system buttons, wait, open, terminate ----------------------------------------------
def _button_options(r: _Reading, best_sim: float) -> list[Option]:
    """Back and Home (inside an app), and waiting."""
    scr = r.scr
    opts: list[Option] = []
    lost = 1.0 - max(best_sim, 0.0)
    if not scr.home:
        a = Action(action="system_button", button="Back")
        f = r.path_features(a, "Back")
        f.pop("visited", None)
        f.update(is_back=1.0, lost=lost, pending=r.pending)
        opts.append(Option(a, "press Back", "Back", f))
        a = Action(action="system_button", button="Home")
        f = r.path_features(a, "Home")
        f.pop("visited", None)
        f.update(is_home=1.0, lost=lost)
        opts.append(Option(a, "press Home", "Home", f))
    a = Action(action="wait", time=2.0)
    f = r.path_features(a, "")
    f.update(is_wait=1.0, loading=float(scr.loading))
    opts.append(Option(a, "wait 2 s", "", f))
    return opts


def _open_options(ctx: Context, r: _Reading) -> list[Option]:
    """Opening each app the intent names, and (inside an app) the apps it points at that a home
    screen of this path showed."""
    scr, intent = r.scr, r.intent
    opts: list[Option] = []
    icon_labels = norm(" | ".join(lab for _, lab in scr.clickables))
    for app in intent.app_names:
        a = Action(action="open", text=app)
        f = r.path_features(a, app)
        f.update(is_open=1.0,
                 app_named=float(scr.home and norm(app) not in icon_labels) * (1.0 if not ctx.history else 0.6))
        opts.append(Option(a, f"open app {app}", app, f))
    if not scr.home:
        # inside an app: the other apps the intent's kind of task belongs in, among those the
        # launcher showed on this path ("… to Morty by message" from Alice's contact card)
        for app, hint in _next_apps(ctx, hints=app_hints(intent.text)):
            if any(norm(app) == norm(n) for n in intent.app_names):
                continue
            a = Action(action="open", text=app)
            f = r.path_features(a, app)
            # (a launcher icon's hint counts in full; here, once the path holds what the intent
            # carries to the next app: Carmen's address read off her card)
            f.update(is_open=1.0, app_hint=hint if ctx.holds_detail() else 0.5 * hint)
            opts.append(Option(a, f"open app {app}", app, f))
    return opts


def _terminate_options(r: _Reading, judge_done: float) -> list[Option]:
    """Ending the episode: success (with the judge's belief that it is done), or failure."""
    a = Action(action="terminate", status="success")
    success = Option(a, "terminate: success", "", {"is_done": 1.0, "done": judge_done, "depth": r.depth})
    a = Action(action="terminate", status="failure")
    return [success, Option(a, "terminate: failure", "", {"is_give_up": 1.0, "depth": r.depth})]


def _next_apps(ctx: Context, *, hints: dict[str, float]) -> list[tuple[str, float]]:
    """(the launcher label, its hint) of the apps the intent points at (hint >= 0.5) that a home
    screen of this path showed and the path has not been in (launched from there, or opened)."""
    if not hints:
        return []
    icons: dict[str, str] = {}
    visited: set[str] = set()
    for page, step in zip(ctx.path, ctx.history):
        if page is not None and page.home:
            for _el, lab in page.clickables:
                if lab and norm(lab) in hints:
                    icons.setdefault(norm(lab), lab)
            visited.add(norm(step_target(step)))
        if step.action.action == "open" and step.action.text:
            visited.add(norm(step.action.text))
    # (an app the intent speaks of as a thing is no place to go: "Disable Notes notifications")
    spoken = {w for v in ctx.intent.values for w in norm(v.text).split()}
    return [(lab, hints[k]) for k, lab in icons.items() if k not in visited and k not in spoken and hints[k] >= 0.5]


def option_for_action(action: Action, ctx: Context, options: Sequence[Option]) -> Option:
    """The enumerated option equivalent to ``action``, else one built for it (a dead tap, odd text…)."""
    els = ctx.screen.elements
    for o in options:
        if equivalent(action, o.action, els):
            return o
    kind = action.action
    f: dict[str, float] = {}
    target = ""
    if kind in ("click", "long_press"):
        el = None
        if action.coordinate:
            el = element_at(els, *action.coordinate, want="enabled")
        target = element_label(el, els) if el else ""
        s = ctx.sims([target])[0] if target else 0.0
        f = {"is_click" if kind == "click" else "is_long_press": 1.0, "sim": s * 0.5, "sim_gap": -1.0}
    elif kind == "type":
        target = action.text or ""
        f = {"is_type": 1.0, "sim": ctx.sims([target])[0], "field_fit": -0.5 if ctx.screen.focused is None else 0.0}
    elif kind == "swipe":
        f = {"is_scroll": 1.0, "nowhere": 0.5}
    elif kind == "system_button":
        f = {"is_enter" if action.button == "Enter" else "is_back" if action.button == "Back" else "is_home": 1.0}
    elif kind == "open":
        target = action.text or ""
        f = {"is_open": 1.0}
    elif kind == "key":
        f = {"is_enter": 1.0}
    elif kind == "wait":
        f = {"is_wait": 1.0}
    return Option(action, describe(action, target), target, f)
