"""Reading a candidate path the way the offline backends do: from its action descriptions
and the text of its screens (the UI elements of each observation) — never ground truth.

:func:`read_path` turns a :class:`CandidatePath` (steps + the screen after each) into a
:class:`PathReading`: the *signs* each step left on the screen (a switch flipped, a
confirmation toast, a control that changed its label, typed text shown as content after a
submit, a dialog confirmed, a value that changed, a result page), the screen it ends on,
and what was wasted on the way (steps that changed nothing, Back, loops).  The offline
filter scores that reading and the offline describer writes it as an intent.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from m2agents.offline import screen as screen_words
from m2agents.offline.screen import app_name_of, is_chrome, is_key
from m2core.actions import Action
from m2core.environment import Observation, UIElement, element_at

_SWITCH = re.compile(r"switch|checkbox|toggle", re.I)
# the word lists are the one screen reader's (m2agents.offline.screen), shared by every reader
_SUBMIT, _CANCEL, _ERROR, _LOADING, _NAV_UP, _CREATE = screen_words.SUBMIT, screen_words.CANCEL, screen_words.ERROR, \
    screen_words.LOADING, screen_words.NAV_UP, screen_words.CREATE
# a control that names a price commits to paying it ("Upgrade for $1.99/month"), whatever its verb
_PRICE = re.compile(r"[$€£¥]\s?\d|\b\d+(?:[.,]\d{2})?\s?(?:usd|eur|gbp)\b", re.I)
_GENERIC_OBJECT = re.compile(r"^(list|map|artwork|text|title|summary|more options|navigate up|search|clear text)$",
                             re.I)


# -- one screen -------------------------------------------------------------------------
@dataclass(frozen=True)
class ScreenReading:
    """An observation digested: what a person reads on it."""

    hash: str
    app: str  # package of the foreground app
    app_name: str  # its name as a person says it ("Settings"); "" on the home screen
    home: bool
    title: str
    texts: tuple[str, ...]  # every content label, top to bottom
    static: tuple[str, ...]  # labels of elements that are neither clickable nor editable
    toasts: tuple[str, ...]
    dialog_title: str
    dialog_message: str
    switches: dict[str, bool]  # label -> checked, on/off switches only
    choices: dict[str, bool]  # label -> checked, chips / options
    buttons: dict[str, str]  # resource id -> label of a clickable
    fields: dict[str, str]  # resource id (or hint) -> text of an editable field
    slots: dict[str, str]  # position key -> text of a non-clickable text
    loading: bool

    def shows(self, text: str) -> bool:
        """Whether ``text`` (normalised) is one of the screen's texts."""
        t = norm(text)
        return bool(t) and any(t == norm(x) for x in self.texts)

    def main_text(self, label: str) -> str:
        """The text of a row as the screen shows it: the label itself, or the longest text
        the label starts with (a row's label joins the texts inside it)."""
        if self.shows(label):
            return label
        best = ""
        for x in self.texts:
            if len(x) > len(best) and len(x) >= 3 and norm(label).startswith(norm(x)):
                best = x
        return best


def norm(text: str) -> str:
    """``text`` lower-case, with runs of other characters than word ones and @.+'#&$- as one space."""
    return " ".join(re.sub(r"[^\w@.+'#&$-]+", " ", str(text).casefold()).split())


def _content(obs: Observation) -> list[UIElement]:
    return [e for e in obs.elements if not is_key(e) and not is_chrome(e)]


def _rid(e: UIElement) -> str:
    return e.resource_id.rsplit("/", 1)[-1]


def read_screen(obs: Observation) -> ScreenReading:
    """The recycler's view of the one screen reader's digest: labels as the screen shows them
    (not normalised), keyed by resource id, for writing intents in the app's own words."""
    shared = screen_words.read_screen(obs)
    els = [e for e in shared.elements if not is_key(e) and not is_chrome(e)]
    toasts = tuple(e.label for e in els if "toast" in e.class_name.casefold() and e.label)
    dialog_title = next((e.label for e in els if _rid(e) == "alertTitle" and e.label), "")
    dialog_message = next((e.label for e in els if _rid(e) == "message" and e.label
                           and "toast" not in e.class_name.casefold()), "")
    title = next((e.label for e in els if _rid(e) == "title" and e.label and not e.editable), "")
    if not title:
        title = next((e.label for e in els if e.label and not e.clickable and not e.editable
                      and "toast" not in e.class_name.casefold() and _rid(e) not in ("list", "map")), "")
    switches: dict[str, bool] = {}
    choices: dict[str, bool] = {}
    for e in els:
        if e.checkable and e.label:
            (switches if _SWITCH.search(e.class_name) else choices)[e.label] = e.checked
    buttons: dict[str, str] = {}
    fields: dict[str, str] = {}
    slots: dict[str, str] = {}
    seen: dict[str, int] = {}
    for e in els:
        key = _rid(e) or e.class_name
        k = seen.get(key, 0)
        seen[key] = k + 1
        pos = f"{key}#{k}"
        if e.editable:
            fields[_rid(e) or e.content_desc or pos] = e.text
        elif e.clickable and e.label:
            buttons[pos] = e.label
        elif e.label and "toast" not in e.class_name.casefold():
            slots[pos] = e.label
    texts = tuple(e.label for e in els if e.label and _rid(e) not in ("list",))
    static = tuple(e.label for e in els if e.label and not e.clickable and not e.editable
                   and "toast" not in e.class_name.casefold() and _rid(e) not in ("list",))
    return ScreenReading(hash=shared.hash, app=shared.app, app_name=app_name_of(shared.app), home=shared.home,
                  title=title, texts=texts, static=static, toasts=toasts, dialog_title=dialog_title,
                  dialog_message=dialog_message, switches=switches, choices=choices, buttons=buttons, fields=fields,
                  slots=slots, loading=shared.loading)


# -- a path ------------------------------------------------------------------------------
@dataclass(frozen=True)
class PathStep:
    action: Action
    description: str


@dataclass(frozen=True)
class CandidatePath:
    """A candidate: the steps from the root, and the observation before the first step and
    after each one (``len(observations) == len(steps) + 1``)."""

    steps: tuple[PathStep, ...]
    observations: tuple[Observation, ...]

    def __post_init__(self) -> None:
        if len(self.observations) != len(self.steps) + 1:
            raise ValueError("a trajectory needs one observation more than it has steps")


@dataclass(frozen=True)
class Sign:
    """What one step visibly did.  ``kind``: switched, toast, flipped, delivered, confirmed,
    changed, result, searched, opened, navigated."""

    kind: str
    step: int  # index into the steps
    phrase: str  # the imperative this sign describes ("Turn on Wi-Fi")
    effect: bool  # a change of the phone's state (not only of what is shown)
    objects: tuple[str, ...] = ()  # the names / values it is about


@dataclass
class PathReading:
    screens: list[ScreenReading]
    signs: list[Sign] = field(default_factory=list)
    wasted: list[tuple[int, str]] = field(default_factory=list)  # (step, why)
    typed: list[str] = field(default_factory=list)
    error: str = ""  # an error the last screen shows
    unsent: bool = False  # the last screen still holds typed text in a field
    loop: bool = False  # the last screen is one the path was already on
    awaiting: str = ""  # the last screen is a dialog or pop-up menu waiting for a choice (its title)
    moved: bool = False  # the last step reached another page (another app or title; waits looked through)
    returned: bool = False  # the last step went back to a page (app and title) the path had left
    # (step, label) of taps on a committing control ("Buy now", "Save", "Confirm") after the last
    # effect that left no sign of what they did: the phone may have changed unseen
    silent: list[tuple[int, str]] = field(default_factory=list)
    # (step, label) of taps that changed what a page shows in place (same page, same controls,
    # other texts: a player's "Next") with no sign of what they did: what the path acts on after
    # them is not known
    unseen: list[tuple[int, str]] = field(default_factory=list)

    @property
    def final(self) -> ScreenReading:
        """The reading of the path's last screen."""
        return self.screens[-1]

    @property
    def effects(self) -> list[Sign]:
        """The signs that changed the phone's state (not only what is shown)."""
        return [s for s in self.signs if s.effect]


def step_target(step: PathStep) -> str:
    """The label an action was aimed at, from its description ("click 'Wi-Fi'" -> "Wi-Fi")."""
    m = re.search(r"'(.+)'", step.description or "")
    if m:
        text = m.group(1)
        return text.split("' into '")[0] if step.action.action == "type" else text
    return step.action.text or step.action.button or ""


def _is_back(step: PathStep) -> bool:
    a = step.action
    if a.action == "system_button" and a.button in ("Back", "Home"):
        return True
    if a.action == "key" and (a.text or "").casefold() in ("back", "home"):
        return True
    return a.action == "click" and bool(_NAV_UP.match(step_target(step)))


def _imperative(verb: str) -> str:
    """"Added" -> "Add", "Saved" -> "Save", "Calling" -> "Call", "Sent" -> "Send"."""
    v = verb.casefold()
    irregular = {"sent": "send", "calling": "call", "copied": "copy", "stopped": "stop", "applied": "apply",
                 "marked": "mark", "pinned": "pin", "unpinned": "unpin", "liked": "like", "muted": "mute",
                 "unmuted": "unmute", "renamed": "rename", "moved": "move", "shared": "share"}
    if v in irregular:
        out = irregular[v]
    elif v.endswith("ied"):
        out = v[:-3] + "y"
    elif v.endswith("ed") and v[:-1].endswith(("ave", "ete", "ive", "are", "ore", "ose", "ure", "ame", "ite")):
        out = v[:-1]
    elif v.endswith("ed"):
        out = v[:-2]
    elif v.endswith("ing"):
        out = v[:-3]
    else:
        out = v
    return out[:1].upper() + out[1:]


def _quoted(text: str) -> str:
    m = re.search(r"[\"“](.+?)[\"”]", text)
    return m.group(1) if m else ""


def _lead_name(text: str) -> str:
    """"Laura Bennett will be removed…" -> "Laura Bennett"; "All messages with Priya will…" -> "Priya"."""
    m = re.search(r"\bwith ([A-Z][\w'.-]*(?: [A-Z][\w'.-]*)*)", text)
    if m:
        return m.group(1)
    m = re.match(r"([A-Z][\w'.-]*(?: [A-Z][\w'.-]*)*) will\b", text)
    # ("It will be moved to the bin…": a pronoun names nothing; the page it was asked on does)
    return m.group(1) if m and m.group(1).casefold() not in _PRONOUNS else ""


_PRONOUNS = frozenset("it this that they he she you we i these those everything all".split())


class _PathReader:
    def __init__(self, traj: CandidatePath) -> None:
        self.traj = traj
        self.steps = traj.steps
        self.screens = [read_screen(o) for o in traj.observations]
        self.reading = PathReading(self.screens)

    def clicked(self, j: int) -> UIElement | None:
        """The element step j clicked (on the screen it was taken on)."""
        a = self.steps[j].action
        if a.action not in ("click", "long_press") or not a.coordinate:
            return None
        els = self.traj.observations[j].elements
        if a.action == "long_press":
            return element_at(els, *a.coordinate, want="long_clickable") or element_at(els, *a.coordinate)
        return element_at(els, *a.coordinate)

    def dismissed(self, j: int, target: str) -> bool:
        el = self.clicked(j)
        return (el is not None and _rid(el) == "cancel") or bool(_CANCEL.match(target))

    # the thing the path chose last before step i: a list item (song, product, contact, event,
    # conversation) it clicked in this app — not a button, a field, a switch or a dialog's option
    def object_at(self, i: int, prefer_title: bool = False) -> str:
        after, before = self.screens[i + 1], self.screens[i]
        titles = [s.title for s in (before, after) if s.title and s.title != s.app_name and not s.dialog_title
                  and not _GENERIC_OBJECT.match(s.title) and not s.title.endswith("!")]
        if prefer_title and titles:
            return titles[0]
        for j in range(i, -1, -1):
            if self.screens[j].app != after.app:
                break
            el = self.clicked(j)
            if el is None or self.screens[j].dialog_title or _rid(el) in ("menu_item", "icon", "navigate_up"):
                continue
            if el.editable or el.checkable or re.search(r"button|edittext|switch|chip", el.class_name, re.I):
                continue
            lab = self.screens[j].main_text(step_target(self.steps[j]) or el.label)
            if not lab or _GENERIC_OBJECT.match(lab) or _SUBMIT.match(lab) or lab == self.screens[j].app_name:
                continue
            return lab
        return titles[0] if titles else ""

    def run(self) -> PathReading:
        r = self.reading
        for i, st in enumerate(self.steps):
            if st.action.action == "type" and st.action.text:
                r.typed.append(st.action.text)
            before, after = self.screens[i], self.screens[i + 1]
            if after.hash == before.hash:
                r.wasted.append((i, "did not change the screen"))
                continue
            if _is_back(st):
                r.wasted.append((i, "went back"))
                continue
            if any(after.hash == s.hash for s in self.screens[:i]):
                r.wasted.append((i, "came back to a screen the path had left"))
            sign = self.sign(i)
            if sign is not None:
                r.signs.append(sign)
            if sign is not None and sign.effect:
                r.silent.clear()
            elif st.action.action == "click" and (_SUBMIT.match(step_target(st)) or _PRICE.search(step_target(st))) \
                    and (sign is None or sign.kind != "searched") \
                    and not (_CREATE.match(step_target(st)) and after.fields):  # "Create contact" opened its form
                r.silent.append((i, step_target(st)))
            if sign is not None and sign.kind == "navigated" and _in_place(st, before, after):
                r.unseen.append((i, step_target(st)))
        final = self.screens[-1]
        r.loop = len(self.screens) > 1 and any(final.hash == s.hash for s in self.screens[:-1])
        bad = next((t for t in final.toasts if _ERROR.search(t)), "")
        if not bad and final.dialog_title and _ERROR.search(final.dialog_title + " " + final.dialog_message):
            bad = final.dialog_title
        r.error = bad
        typed = {norm(t) for t in r.typed}
        r.unsent = any(norm(v) in typed for v in final.fields.values() if v)
        r.awaiting = final.dialog_title or (final.buttons and not final.title and not final.static and "a menu") or ""
        # the page the last step left: the one before the loading screens it waited through
        before = next((s for s in reversed(self.screens[:-1]) if not s.loading), self.screens[0])
        r.moved = len(self.screens) > 1 and (final.app != before.app or norm(final.title) != norm(before.title))
        r.returned = r.moved and any((s.app, norm(s.title)) == (final.app, norm(final.title))
                                     for s in self.screens[:-2])
        return r

    # -- what step i did --------------------------------------------------------------------
    def sign(self, i: int) -> Sign | None:
        st = self.steps[i]
        before, after = self.screens[i], self.screens[i + 1]
        a = st.action
        target = step_target(st)
        for fn in (self._switched, self._dialog, self._menu, self._toast, self._delivered, self._flipped,
                   self._changed, self._result):
            s = fn(i, st, before, after, target)
            if s is not None:
                return s
        if a.action == "open" or (before.home and not after.home) or (after.app != before.app and not after.home):
            return self._opened(i, after)
        return self._navigated(i, before, after)

    def _opened(self, i: int, after: ScreenReading) -> Sign:
        """An app brought to the front: on the page it shows ("Open Cloud+ in Settings" from a
        banner that leads into an app; "Open Inbox in Mail"), else by its name."""
        title = after.title
        if title and norm(title) != norm(after.app_name) and not after.dialog_title \
                and not _GENERIC_OBJECT.match(title):
            return Sign("opened", i, f"Open {title} in {after.app_name}", False, (title, after.app_name))
        return Sign("opened", i, f"Open {after.app_name}", False, (after.app_name,))

    def _switched(self, i, st, before, after, target) -> Sign | None:
        if st.action.action not in ("click", "long_press") or after.app != before.app:
            return None
        for lab, on in after.switches.items():
            if before.switches.get(lab, on) != on:
                where = self.object_at(i) if after.title in (after.app_name, "") else after.title
                if where and (norm(where) == norm(lab) or where in (after.app_name,)):
                    where = ""
                where = _shown_subject(after, where)
                phrase = f"Turn {'on' if on else 'off'} {lab}" + (f" for {where}" if where else "")
                return Sign("switched", i, phrase, True, tuple(x for x in (lab, where) if x))
        return None

    def _toast(self, i, st, before, after, target) -> Sign | None:
        new = [t for t in after.toasts if t not in before.toasts]
        if not new:
            return None
        t = new[0].rstrip(".!…")
        if _ERROR.search(t):
            return None
        filled = [v for v in self._fields_before_submit(i).values() if v]
        obj = _shown_subject(after, self.object_at(i))
        if filled:  # a form was saved: what it is called is the title after, or its first value
            obj = after.title if after.title and any(norm(v) in norm(after.title) for v in filled) else filled[0]
        m = re.match(r"(?i)calling (.+?)\W*$", t)
        if m:
            return Sign("toast", i, f"Call {m.group(1)}", True, (m.group(1),))
        m = re.match(r"(?i)(\w+ed) to (.+)$", t)  # "Added to cart", "Added to Chill", "Saved to wishlist"
        if m:
            dest = m.group(2)
            dest = f"the {dest}" if dest.islower() else dest
            return Sign("toast", i, f"{_imperative(m.group(1))} {obj or 'it'} to {dest}", True,
                        tuple(x for x in (obj, m.group(2)) if x))
        m = re.match(r"(?i)(.+?) (applied|saved|deleted|renamed|stopped|sent|archived|created|removed)$", t)
        if m:  # "WELCOME5 applied", "Contact saved", "Event saved", "Email sent", "Device renamed"
            thing, verb = m.group(1), _imperative(m.group(2))
            if thing[:1].isupper() and thing.isupper():  # a code
                return Sign("toast", i, f"{verb} the code {thing}", True, (thing,))
            if norm(thing) == "email":
                return self._email(i, verb)
            if norm(thing) == "device":
                name = next((v for v in self.screens[i].fields.values() if v), "") or obj
                return Sign("toast", i, f"Rename the device to {name}", True, (name,))
            what = f"the {thing.casefold()}" + (f" {obj}" if obj and norm(obj) != norm(thing) else "")
            return Sign("toast", i, f"{verb} {what}", True, tuple(x for x in (obj,) if x))
        m = re.match(r"(?i)(archived|marked as unread|copied to clipboard)$", t)
        if m:
            verb = {"archived": "Archive", "marked as unread": "Mark as unread", "copied to clipboard": "Copy"}[
                m.group(1).casefold()]
            what = (before.title if before.title and before.title != before.app_name else obj) or "it"
            phrase = f"Mark {what} as unread" if verb.startswith("Mark") else (
                f"Copy {what}" if verb == "Copy" else f"Archive the email {what}")
            return Sign("toast", i, phrase, True, (obj,) if obj else ())
        m = re.fullmatch(r"(?i)(\w+ed)", t)  # one past participle ("Borrowed", "Watered"): do it to the object
        if m and obj:
            return Sign("toast", i, f"{_imperative(m.group(1))} {obj}", True, (obj,))
        return Sign("toast", i, f"{t} ({obj})" if obj else t, True, (obj,) if obj else ())

    def _email(self, i: int, verb: str) -> Sign:
        fields = self._fields_before_submit(i)
        to = fields.get("to", "")
        subject = fields.get("subject", "")
        body = fields.get("body", "")
        cc = fields.get("cc", "")
        parts = [f"{'Send' if verb == 'Send' else verb} an email to {to or 'the recipient'}"]
        if cc:
            parts.append(f"copying {cc}")
        if subject:
            parts.append(f"with the subject {subject}")
        if body:
            parts.append(f"saying \"{body}\"")
        return Sign("toast", i, ", ".join(parts[:2]) + (" " + " ".join(parts[2:]) if parts[2:] else ""), True,
                    tuple(x for x in (to, cc, subject, body) if x))

    def _cart_items(self, i: int) -> list[str]:
        """The rows of the cart page the path checked out from (none if it bought from a product page)."""
        for j in range(i, -1, -1):
            scr, obs = self.screens[j], self.traj.observations[j]
            if scr.app != self.screens[i].app:
                return []
            if scr.dialog_title or not re.search(r"(?i)\bcart\b", scr.title):
                continue
            return [scr.main_text(e.label) or e.label for e in _content(obs)
                    if e.clickable and e.label and not re.search(r"button|edittext|chip", e.class_name, re.I)
                    and _rid(e) not in ("navigate_up", "menu_item")]
        return []

    def _fields_before_submit(self, i: int) -> dict[str, str]:
        """The filled-in fields of the form the submit at step i sent (hints are not values)."""
        typed = {norm(t) for t in self.reading.typed}
        out: dict[str, str] = {}
        for key, value in self.screens[i].fields.items():
            if value and (norm(value) in typed or not re.fullmatch(r"(?i)(to|cc|bcc|subject|body|message|"
                                                                     r"text message|search.*|title|note)", value)):
                out[key.casefold()] = value
        return out

    def _dialog(self, i, st, before, after, target) -> Sign | None:
        if not before.dialog_title or after.dialog_title == before.dialog_title or self.dismissed(i, target):
            return None
        title, msg = before.dialog_title.rstrip(), before.dialog_message
        if st.action.action != "click":
            return None
        if title.endswith("?"):
            q = title[:-1]
            m = re.match(r"(?i)(pay) (\$[\d.,]+)$", q)
            if m:
                items = self._cart_items(i)
                item = " and ".join(items) if items else self.object_at(i)
                return Sign("confirmed", i, f"Buy {item}" if item else f"Pay {m.group(2)}", True,
                            tuple(items) or ((item,) if item else ()))
            q = re.sub(r"(?i)\bthis\b", "the", q)
            # what the dialog asks about: named in it, else the page it was raised over (the e-mail
            # "Library books due", not its sender's row tapped before it), else the step's object
            obj = _quoted(msg) or _lead_name(msg) or (self.object_at(i - 1, prefer_title=True) if i > 0 else "") \
                or self.object_at(i)
            if obj and norm(obj) in norm(q):
                obj = ""
            if not obj and i > 0:  # "Cancel your ride?" over a page that says "… to Pine Hotel"
                dest = next((m.group(1) for x in self.screens[i - 1].static
                             for m in [re.search(r"\bto ([A-Z][\w' ]+?)(?: - |$)", x)] if m), "")
                if dest:
                    return Sign("confirmed", i, f"{q} to {dest}", True, (dest,))
            verb = q.split(" ", 1)[0]
            rest = q[len(verb):].strip()
            if obj and rest.casefold() in ("conversation", "the conversation"):
                phrase = f"{verb} the conversation with {obj}"
            elif obj and re.match(r"(?i)(your|my|all|the)\b", rest):
                phrase = f"{q} {obj}"
            elif obj:
                phrase = f"{verb} the {rest} {obj}".replace("  ", " ")
            else:
                phrase = q
            return Sign("confirmed", i, phrase[:1].upper() + phrase[1:], True, (obj,) if obj else ())
        if re.match(r"(?i)confirm", target) and msg:  # "Confirm pickup": "XL to Riverside Mall for $15.66. …"
            m = re.match(r"(\w+) to (.+?) for \$", msg)
            if m:
                return Sign("confirmed", i, f"Book a {m.group(1)} ride to {m.group(2)}", True, (m.group(1), m.group(2)))
            return Sign("confirmed", i, f"{title}: {msg.split('.')[0]}", True, ())
        field_values = [v for k, v in before.fields.items() if v]
        if field_values and _SUBMIT.match(target):  # a dialog with a field: "Device name", "New playlist"
            value = field_values[0]
            if re.search(r"(?i)playlist", title):
                return Sign("confirmed", i, f"Create a playlist called {value}", True, (value,))
            return Sign("confirmed", i, f"Set the {title.casefold()} to {value}", True, (value,))
        if target and not _SUBMIT.match(target) and target in before.buttons.values():  # a choice in a dialog
            if re.search(r"(?i)add to playlist", title):
                return None  # the toast says it
            form = bool(after.fields) or any(_SUBMIT.match(b) for b in after.buttons.values())
            return Sign("confirmed", i, f"Set the {title.casefold()} to {target}", not form, (target,))
        return None

    def _menu(self, i, st, before, after, target) -> Sign | None:
        """An item of a pop-up menu (Pin, Remove from cart, Mute notifications) that changed the page
        beneath it."""
        el = self.clicked(i)
        if el is None or _rid(el) != "menu_item" or i == 0 or after.dialog_title:
            return None
        page = self.screens[i - 1]
        if after.title != page.title or after.hash == page.hash or after.app != page.app:
            return None
        obj = self.object_at(i - 1)
        words = target.split()
        if obj and len(words) > 1 and words[1].casefold() in ("to", "from", "in", "into", "as"):
            phrase = f"{words[0]} {obj} {' '.join(words[1:])}"
        elif obj:
            phrase = f"{target} {'for ' if len(words) > 1 else ''}{obj}"
        else:
            phrase = target
        return Sign("menu", i, phrase, True, (obj,) if obj else ())

    def _delivered(self, i, st, before, after, target) -> Sign | None:
        a = st.action
        submitted = (a.action == "click" and _SUBMIT.match(target)) or (
            a.action in ("key", "system_button") and re.match(r"(?i)enter", a.text or a.button or ""))
        if not submitted:
            return None
        typed = [t for t in self.reading.typed if t]
        in_field = [t for t in typed if any(norm(t) == norm(v) for v in before.fields.values())]
        if not in_field:
            return None
        if re.match(r"(?i)search", target) or after.loading or (after.title and _quoted(after.title)) or \
                any(re.search(r"(?i)search|query|^q$", k) for k, v in before.fields.items()
                    if norm(v) in {norm(t) for t in in_field}):
            q = in_field[-1]
            return Sign("searched", i, f"Search for {q} in {after.app_name}", False, (q, after.app_name))
        shown = [t for t in in_field if after.shows(t) and not any(norm(t) == norm(v) for v in after.fields.values())]
        if not shown:
            return None
        if after.app_name.casefold() == "notes" or re.search(r"(?i)note", before.title):
            title = shown[0]
            body = shown[1] if len(shown) > 1 else ""
            phrase = f"Create a note called {title}" + (f" with the text \"{body}\"" if body else "")
            return Sign("delivered", i, phrase, True, tuple(shown))
        to = after.title if after.title and after.title != after.app_name else ""
        text = shown[-1]
        return Sign("delivered", i, f"Send \"{text}\"" + (f" to {to}" if to else ""), True,
                    tuple(x for x in (text, to) if x))

    def _flipped(self, i, st, before, after, target) -> Sign | None:
        if st.action.action != "click" or after.app != before.app or not target:
            return None
        spots = [k for k, lab in before.buttons.items() if lab == target]
        for k in spots:
            now = after.buttons.get(k)
            if now is not None and now != target and before.title == after.title:
                obj = self.object_at(i)
                undo = self._undone(target, now, obj)
                if undo:
                    return Sign("flipped", i, undo, True, (obj,))
                verb = target
                if re.fullmatch(r"(?i)play|resume", verb):
                    verb = "Resume"
                words = verb.split()
                if obj and len(words) > 1 and words[1].casefold() in ("to", "from", "in", "into", "as", "for"):
                    phrase = f"{words[0]} {obj} {' '.join(words[1:])}"
                else:
                    phrase = f"{verb} {obj}" if obj and norm(obj) not in norm(verb) else verb
                return Sign("flipped", i, phrase, True, (obj,) if obj else ())
        return None

    @staticmethod
    def _undone(target: str, now: str, obj: str) -> str:
        """A control that showed a done state ("Saved to wishlist", "Liked") and now offers it
        again ("Save to wishlist", "Like"): the tap undid it ("Remove X from wishlist", "Unlike X")."""
        words = target.split()
        if not obj or not words or not re.fullmatch(r"(?i)\w+ed", words[0]):
            return ""
        verb = _imperative(words[0])
        if not norm(now).startswith(norm(verb)):
            return ""
        if len(words) > 2 and words[1].casefold() in ("to", "in", "into", "as"):
            return f"Remove {obj} from {' '.join(words[2:])}"
        return f"Un{verb.casefold()} {obj}"

    def _changed(self, i, st, before, after, target) -> Sign | None:
        if st.action.action != "click" or after.app != before.app or before.title != after.title or before.dialog_title:
            return None
        changed = [(k, before.slots[k], v) for k, v in after.slots.items()
                   if k in before.slots and before.slots[k] != v]
        if len(changed) != 1 or after.fields or any(_SUBMIT.match(b) for b in after.buttons.values()):
            return None
        key, old, new = changed[0]
        row = self._row_label(after, key)
        if not row:
            return None
        value = re.match(r"(\d+) of \d+$", new)
        return Sign("changed", i, f"Set the {row.casefold()} to {value.group(1) if value else new}", True,
                    (value.group(1) if value else new,))

    @staticmethod
    def _row_label(screen: ScreenReading, key: str) -> str:
        """The label just before a changed text (its row: "Ring volume" for "3 of 10")."""
        order = list(screen.slots.items())
        for n, (k, _) in enumerate(order):
            if k == key and n > 0:
                lab = order[n - 1][1]
                return lab if lab != screen.title else ""
        return ""

    def _result(self, i, st, before, after, target) -> Sign | None:
        if after.app != before.app or after.title == before.title:
            return None
        t = after.title.casefold()
        if re.search(r"(?i)playing|navigating", target):  # "Playing: X" opens the page of what already plays
            return None
        if t.startswith("now playing"):
            song = next((x for x in after.static if x not in (after.title,) and not re.search(r" - \d", x)), "")
            return Sign("result", i, f"Play {song}" if song else "Play music", True, (song,) if song else ())
        if t.startswith("navigating"):
            head = next((x for x in after.static if re.search(r" - \w+ to ", x)), "")
            m = re.search(r" - (\w+) to (.+)$", head)
            if m:
                return Sign("result", i, f"Start {m.group(1).casefold()} directions to {m.group(2)}", True,
                            (m.group(1), m.group(2)))
            return Sign("result", i, "Start navigation", True, ())
        if re.match(r"thank you|order (placed|confirmed)", t):
            line = next((x for x in after.static if re.search(r"(?i)order", x)), "")
            item = self.object_at(i)
            return Sign("result", i, f"Buy {item}" if item else f"Place the order ({line})", True,
                        (item,) if item else ())
        return None

    def _navigated(self, i, before, after) -> Sign:
        app = after.app_name
        if after.home:
            return Sign("navigated", i, "Go to the home screen", False, ())
        title = after.title
        if _quoted(title):
            q = _quoted(title)
            return Sign("searched", i, f"Search for {q} in {app}", False, (q, app))
        if not title or norm(title) == norm(app):
            return Sign("navigated", i, f"Open {app}", False, (app,))
        return Sign("navigated", i, f"Open {title} in {app}", False, (title, app))


def _in_place(step: PathStep, before: ScreenReading, after: ScreenReading) -> bool:
    """A tap that left the page and its controls as they were but changed its texts."""
    return step.action.action == "click" and after.app == before.app and norm(after.title) == norm(before.title) \
        and not before.dialog_title and not after.dialog_title \
        and set(before.buttons.values()) == set(after.buttons.values()) and set(before.static) != set(after.static)


def _shown_subject(screen: ScreenReading, obj: str) -> str:
    """The thing a details page is about: "App info" is about the app it shows below its title."""
    if obj and re.search(r"\binfo\b", obj, re.I):
        return next((x for x in screen.static if x != screen.title and app_like(x)), "")
    return obj


def app_like(text: str) -> bool:
    """Whether ``text`` looks like an app's name: capitalised, 2–21 characters, no digits."""
    return bool(re.fullmatch(r"[A-Z][\w+ ]{1,20}", text or "")) and not re.search(r"\d", text)


def read_path(traj: CandidatePath) -> PathReading:
    """Read a candidate path: its screens, the signs its steps left, what was wasted."""
    return _PathReader(traj).run()


__all__ = ["PathReading", "PathStep", "ScreenReading", "Sign", "CandidatePath", "app_name_of", "norm", "read_path",
           "read_screen", "step_target"]
