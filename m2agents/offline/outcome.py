"""The JudgeAgent's reading of a path: the outcome model (has the path made the intent's
effect appear, or ruined it?) and the process model's features.

The outcome is a success only on evidence on the path's own screens: a confirmation the
last step made appear that confirms what the intent asks, a switch flipped into the asked
state, a value that changed into the intent's, a control that flipped, something deleted
that is gone, typed text delivered as content — and every intent value accounted for,
each typed value in a field that takes it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from m2agents.offline.context import Context, step_target
from m2agents.offline.intent import (
    _APP_WORDS,
    _VALUE_PATTERNS,
    FIRST_NAME,
    LAST_NAME,
    STOP,
    Intent,
    Value,
    app_hints,
    kept_places,
    norm,
    overlap,
    own_words,
    stem,
    words_of,
)
from m2agents.offline.options import _FREE_TEXT, _KIND_FIELDS, _fit, value_fits
from m2agents.offline.screen import ERROR, SUBMIT, SUCCESS, Screen, field_label, field_text, in_text, inside, value_in
from m2agents.offline.screen import read_screen as read_screen_of
from m2core.agents import Step
from m2core.environment import element_at

# confirmation word → the intent words it confirms (a confirmation not listed confirms anything)
_CONFIRMS: tuple[tuple[str, str], ...] = (
    (r"thank you|all set|completed|success\w*", r"buy|order|purchase|pay|check ?out|get me|book|reserve|rent"),
    (r"sent|forwarded", r"send|sent|text|message|e-?mail|mail|compose|reply|respond|forward|tell|share|recommend|"
                        r"say|chat|ask"),
    (r"saved", r"save|add|create|new|jot|write|note|store|keep|update|edit|change|set|schedule|reschedule|invite|"
               r"plan|remind|move|rename|put"),
    (r"added", r"add|put|save|create|new|include|invite"),
    (r"calling", r"call|ring|phone|dial"),
    (r"muted|unmuted", r"mute|unmute|silence|notification"),
    (r"booked|reserved|confirmed", r"book|reserve|ride|order|table"),
    (r"deleted|removed|cancell?ed|canceled", r"delete|remove|cancel|get rid|throw|discard|clear|"
                                             r"take\b.{1,40}?\b(?:out of|off)\b"),
    (r"renamed", r"rename|name"),
    (r"ordered|placed|paid|purchased", r"buy|order|purchase|pay|check ?out|get me"),
    (r"copied", r"copy"),
    (r"archived", r"archive"),
    (r"marked as read", r"read"),
    (r"stopped", r"stop|force"),
    (r"enabled|disabled|turned on|turned off", r"turn|enable|disable|switch|set|on|off"),
    (r"scheduled|created|updated", r"schedule|create|new|add|update|change|reschedule|set|move|put"),
)


def _confirms(cue: str, intent: str) -> bool:
    for cues, wanted in _CONFIRMS:
        if re.fullmatch(cues, cue, re.I):
            return bool(re.search(rf"\b({wanted})", intent, re.I))
    return True




@dataclass(frozen=True)
class Assessment:
    status: str  # success | failure | intermediate
    done: float  # confidence the intent is achieved (0..1)
    coverage: float
    rationale: str
    features: dict[str, float]


def assess(ctx: Context) -> Assessment:
    """The outcome model's reading of the path so far (success, failure or intermediate, with
    the confidence it is done and why) and the process model's features."""
    intent, screen, history, embedder = ctx.intent, ctx.screen, ctx.history, ctx.embedder
    text_norm = screen.text_norm
    typed = ctx.typed()
    vals = intent.values
    typed_norm = {norm(t) for t in typed}
    entered = [v for v in vals if value_in(v, text_norm) or norm(v.text) in typed_norm]
    intent_norm = norm(intent.text)
    carried = {norm(v.text) for v in ctx.carried()}
    wrong = [t for t in typed if norm(t) and norm(t) not in intent_norm and norm(t) not in carried]
    labels = [line for line in screen.text.splitlines() if line]
    if labels:
        sims = embedder.similarity(intent.text, labels + [screen.text[:2000]])
        relevance, screen_sim = float(np.max(sims[:-1])), float(sims[-1])
    else:
        relevance = screen_sim = 0.0
    if vals:
        coverage = len(entered) / len(vals)
    else:
        ws = set(words_of(screen.text))
        coverage = (len(intent.words & ws) / len(intent.words)) if intent.words else 0.0
    progress = 0.0
    if history:
        descs = " ; ".join(s.description for s in history if s.description)
        if descs:
            progress = float(embedder.similarity(intent.text, [descs])[0])
    error_cue = ERROR.search(_fresh_text(ctx))
    path_screens = ctx.path_screens
    loop = any(h == screen.hash for h in path_screens)
    nowhere = ctx.last_led_nowhere()
    feats = {
        "bias": 1.0,
        "relevance": relevance,
        "screen_sim": screen_sim,
        "coverage": coverage,
        "progress": progress,
        "wrong_typed": float(len(wrong) > 0),
        "error": float(bool(error_cue)),
        "loop": float(loop),
        "nowhere": float(nowhere),
        "depth": len(history) / 10.0,
    }
    feats.update(_progress_features(ctx))
    feats.update(_change_features(ctx, relevance))
    if any(s.action.action == "type" for s in history):
        seen_text = norm("\n".join(x for p in ctx.path if p is not None for x in p.static))
        feats["misfit"] = float(bool(_form_misfit(ctx, seen_text)))  # a field holds what no form asks
    status, done, why = _outcome(ctx, _opened(ctx), error_cue)
    return Assessment(status, done, coverage, why, feats)


def _fresh_text(ctx: Context) -> str:
    """What the last step made appear, one line each: new lines (when the parent screen is
    remembered) and toasts, without questions and promises."""
    screen = ctx.screen
    # (a whole new page is mostly "new": only its toasts and dialog titles count then)
    notes = [e.label for e in screen.elements if e.label and (
        "toast" in e.class_name.casefold() or e.resource_id.endswith(("alertTitle", "id/message")))]
    new = ctx.new_lines()
    lines = [x for x in screen.text.splitlines() if x]
    if new is None:  # parent unknown: only toasts and dialogs
        changed: list[str] = []
    else:
        changed = new if len(new) <= max(3, len(lines) // 4) else []
    return "\n".join(x for x in dict.fromkeys(changed + notes)
                     if not re.search(r"\?|\b(will|would|can|may|if)\b", x, re.I))


def _opened(ctx: Context) -> str:
    """The app an intent that asks only to open it names, when that app is in front ("" otherwise):
    "Open Music" / "Go to the Music app" / "I want to use Mail, open it"."""
    intent, screen, history = ctx.intent, ctx.screen, ctx.history
    opened = ""
    if history and not screen.home and re.search(r"\b(open|launch|go to|switch to|use|start)\b", intent.text, re.I):
        app = norm(screen.app.rsplit(".", 1)[-1])
        rest = set(intent.words) - {"want", "open", "use", "launch", "go", "switch", "start", "please", "app", "it",
                                    "i"}
        names = [n for n in intent.app_names + tuple(v.text for v in intent.values) if norm(n).replace(" ", "") == app]
        if names and rest <= set(words_of(names[0])):
            opened = names[0]
    m = re.fullmatch(r"\W*(?:please\s+)?(?:open|launch|start|go to|switch to|show)\s+(?:the\s+|my\s+)?"
                     r"([\w+ -]+?)(?:\s+app)?\W*", intent.text, re.I)
    if m and history and not screen.home:
        name = norm(m.group(1))
        app = norm(screen.app.rsplit(".", 1)[-1])
        if name == app or name.replace(" ", "") == app:
            opened = m.group(1)
    return opened


def _outcome(ctx: Context, opened: str, error_cue: re.Match[str] | None) -> tuple[str, float, str]:
    """(status, done, why): the path's effect judged, else the app asked for opened, the page
    asked for in front, an error with nothing left to do, or still on the way."""
    screen, history = ctx.screen, ctx.history
    status, done, why = "intermediate", 0.0, "the screen does not show the intent achieved yet"
    judged = _judge_outcome(ctx)
    viewed = _viewed(ctx) if judged is None and not opened else ""
    if judged is not None:
        status, done, why = judged
        if status == "success" and not _carried_over(ctx):
            status, done, why = "intermediate", 0.3, (
                "the intent asks for something an earlier screen shows (its owner's detail), and no step used it")
    elif opened:
        status, done, why = "success", 0.9, f"the intent asks to open {opened}, and {opened} is on screen"
    elif viewed:
        status, done, why = "success", 0.85, f"the intent asks to see {viewed}, and the page in front is {viewed}"
    elif history and error_cue and not screen.editables and not screen.clickables:
        status, done, why = "failure", 0.0, (
            f"the screen shows an error ({error_cue.group(0)!r}) and offers nothing to do")
    return status, done, why


# "Open Display in Settings", "Show the Cookbook in Shop", "Search for yoga mat in Shop": an intent
# that asks only to reach a page of an app (what recycled navigation paths are described as)
_VIEW_INTENT = re.compile(r"\W*(?:please\s+)?(?:open|show(?: me)?|go to|view|see)\s+(?:the\s+|my\s+)?(.+?)"
                          r"\s+(?:in|on)\s+(?:the\s+)?([\w+ -]+?)(?:\s+app)?\W*", re.I)
_SEARCH_INTENT = re.compile(r"\W*(?:please\s+)?(?:search|look up|find)\s+(?:for\s+)?(.+?)"
                            r"\s+(?:in|on)\s+(?:the\s+)?([\w+ -]+?)(?:\s+app)?\W*", re.I)


def _viewed(ctx: Context) -> str:
    """The page a navigation intent asks for, when it is the page in front ("" otherwise): the
    app named is in front, no dialog, menu or loading screen covers the page, and the page's
    title is the place named (for a search: the path typed the query and submitted it, and the
    screen shows it)."""
    scr = ctx.screen
    if not ctx.history or scr.home or scr.loading or scr.dialog:
        return ""
    m = _VIEW_INTENT.fullmatch(ctx.intent.text) or _SEARCH_INTENT.fullmatch(ctx.intent.text)
    if m is None or re.search(r"\b(and|then)\b", ctx.intent.text, re.I):
        return ""
    place, app = norm(m.group(1)), norm(m.group(2)).replace(" ", "")
    if app != norm(scr.app.rsplit(".", 1)[-1]):
        return ""
    if m.re is _SEARCH_INTENT:
        hist = list(ctx.history)
        typed_at = [i for i, s in enumerate(hist) if s.action.action == "type" and norm(s.action.text or "") == place]
        submitted = bool(typed_at) and any(_submits(s) for s in hist[typed_at[-1] + 1:])
        return m.group(1) if submitted and (place in scr.title or place in scr.lines) else ""
    return m.group(1) if scr.title in (place, f"the {place}", f"my {place}") else ""  # "Open The Deep Ocean in …"


def _submits(step: Step) -> bool:
    a = step.action
    return (a.action == "click" and bool(SUBMIT.search(step_target(step)))) or (
        a.action in ("key", "system_button") and (a.button or a.text or "").casefold() == "enter")


def _change_features(ctx: Context, relevance: float) -> dict[str, float]:
    """What the last step changed, against the intent: whether the screen as a whole got closer
    to it, how relevant what appeared is, intent values that vanished, a step back."""
    out: dict[str, float] = {}
    parent = ctx.parent
    if parent is None:
        return out
    was = [x for x in parent.text.splitlines() if x]
    before = float(np.max(ctx.embedder.similarity(ctx.intent.text, was))) if was else 0.0
    out["gain"] = relevance - before
    new = ctx.new_lines() or []
    if new:
        out["new_sim"] = float(np.max(ctx.embedder.similarity(ctx.intent.text, new[:40])))
    vals = ctx.intent.values
    if vals:
        gone = [v for v in vals if in_text(v, parent.shown) and not in_text(v, ctx.screen.shown)]
        out["lost_values"] = len(gone) / len(vals)
    last = ctx.history[-1]
    a = last.action
    submitted = (a.action == "click" and bool(SUBMIT.search(step_target(last))) and not _tapped_field(last)) or \
        (a.action == "system_button" and a.button == "Enter")
    content = [v for v in vals if v.kind != "name"]  # names are often picked, not typed
    if submitted and content:
        # what the form held when it was sent: the texts shown on the parent or typed on the path
        typed = {norm(t) for t in ctx.typed()}
        missing = [v for v in content if not in_text(v, parent.shown) and norm(v.text) not in typed]
        out["premature"] = len(missing) / len(content)
    out["loading"] = float(ctx.screen.loading)  # the step started something that is still on its way
    if a.action == "click" and a.coordinate is not None and any(v.kind == "name" for v in vals):
        # a row of a list tapped that shows none of the intent's values, while the intent names
        # a name (another place, person or song than the one asked for)
        el = element_at(parent.elements, *a.coordinate, want="clickable")
        # (a list: rows in a scrolling view, or siblings of one kind — a dialog's playlists)
        if el is not None and not el.editable and (any(inside(el, s) for s in parent.scrollables) or (
                el.resource_id and sum(e.clickable and e.resource_id == el.resource_id for e in parent.elements) >= 2)):
            row = norm(" ".join(e.label for e in parent.elements if e.label and (e is el or inside(e, el))))
            if row and not any(value_in(v, row) for v in vals):
                out["off_item"] = 1.0
    if (a.action == "system_button" and a.button == "Back") or (
            a.action == "click" and re.search(r"^(navigate up|back)$", step_target(last), re.I)):
        out["back_step"] = 1.0
    return out


def _carried_over(ctx: Context) -> bool:
    """An intent that names a detail of one of its values ("Alice's email address") is done only
    by a path that typed or tapped a text read from an earlier screen (:meth:`Context.carried`)."""
    if ctx.owner() is None:
        return True
    carried = {norm(v.text) for v in ctx.carried()}
    used = {norm(t) for t in ctx.typed()} | {norm(step_target(s)) for s in ctx.history}
    return bool(carried & used)


def _tapped_field(step: Step) -> bool:
    """The step tapped an editable field ("Add title" is a field, not a submit)."""
    obs = step.observation
    if obs is None or step.action.coordinate is None:
        return False
    el = element_at(obs.elements, *step.action.coordinate, want="clickable")
    return el is not None and el.editable


def _progress_features(ctx: Context) -> dict[str, float]:
    """Process-model features that compare the screen with the one the last step was taken on."""
    out: dict[str, float] = {}
    intent, scr = ctx.intent, ctx.screen
    app = norm((scr.app or "").rsplit(".", 1)[-1])
    hints = app_hints(intent.text)
    named = {norm(a).replace(" ", "") for a in intent.app_names}
    if not scr.home and app:
        if app in named or hints.get(app, 0.0) >= 0.99:
            out["right_app"] = 1.0
        elif (hints or named) and app not in named and hints.get(app, 0.0) < 0.5:
            out["wrong_app"] = 1.0
    parent = ctx.path[-1] if ctx.path else None
    if parent is not None and intent.values:
        now = scr.shown
        was = parent.shown
        new = [v for v in intent.values if in_text(v, now) and not in_text(v, was)]
        out["advance"] = len(new) / len(intent.values)
    missing = [v for v in intent.values if not in_text(v, scr.shown)]
    if missing and scr.editables:
        fields = [scr.focused] if scr.focused is not None else scr.editables[:3]
        best = max((f for el in fields for _, f in value_fits(ctx, el)[:1]), default=0.0)
        out["entry"] = float(min(max(best - 0.4, 0.0), 1.0))
    opened = ctx.opened_pages()
    if opened and opened[-1][1] is scr and ctx.carried():
        out["read"] = 1.0
    last = ctx.history[-1] if ctx.history else None
    obs = getattr(last, "observation", None) if last is not None else None
    if last is not None and obs is not None and last.action.action in ("click", "long_press") \
            and last.action.coordinate:
        el = element_at(obs.elements, *last.action.coordinate, want="clickable")
        if el is not None and re.match(r"(sponsored|ad|advertisement)\b", el.content_desc or el.text, re.I):
            out["ad"] = 1.0
    return out


# state / confirmation words a result screen shows, and the intent words each one confirms
_RESULT_CUES: tuple[tuple[str, str], ...] = (
    (r"now playing|playing", r"\bplay\b|\blisten|\bput on\b|\bhear\b"),
    (r"navigating|navigation started|head (?:north|south|east|west)",
     r"navigat|direction|route|take me|\bgo\b|\bget to\b|\bstart\b"),
    (r"thank you|order (?:#?\s?\d+ )?placed|order confirmed|payment (?:complete|successful)",
     r"\bbuy|order|purchase|\bpay|check ?out|get me"),
    (r"liked", r"\blike"),
    (r"pinned", r"\bpin\b"),
    (r"driver (?:is )?on the way|ride (?:booked|confirmed)|your ride", r"\bbook|\bride\b|\bcar\b|\btaxi|\bcab\b"),
    (r"cancell?ed|canceled", r"cancel"),
)
_SYNONYMS = {"stop": "pause", "pause": "stop", "favourite": "favorite", "favorite": "favourite", "remove": "delete",
             "delete": "remove", "silence": "mute", "save": "bookmark"}
_SHARE = re.compile(r"\bshare\b", re.I)
_NEGATED_PLAY = re.compile(r"\b(stop|pause|end|quit|cancel)\b", re.I)
_DELETE_INTENT = re.compile(r"\b(delete|remove|get rid|throw (?:away|out)|trash|discard|erase|cancel|clear"
                            r"|take\b.{1,40}?\b(?:out of|off))\b", re.I)
_DELETE_CONTROL = re.compile(r"^(delete|remove|discard|trash|erase|clear|yes|ok|confirm|cancel \w+)", re.I)
_DELETED = re.compile(r"delet|remov|cancel|discard|clear|trash|eras|archiv", re.I)
_UPDATE_INTENT = re.compile(r"\b(update|edit|change|modify|reschedule|rename|move|correct"
                            r"|new (?:number|address|email))\b", re.I)
_NOT_DONE_ERROR = re.compile(r"\b(error|failed|failure|invalid|unable to|can't|cannot|went wrong|declined"
                             r"|try again)\b", re.I)
# intents that ask a switch to go off without saying "off"
_WANTS_OFF = re.compile(r"\b(stop|block|silence|mute)\b.*\bnotif|\bno more\b|\bdon'?t\b.*\bnotif"
                        r"|\bunmark\b|\bunfavou?rite\b", re.I)


def _wanted_state(intent: Intent) -> bool | None:
    if intent.wants_on is not None:
        return intent.wants_on
    if _WANTS_OFF.search(intent.text):
        return False
    return None


def _is_navigation(step: Step) -> bool:
    """A step that leaves the page it was on for another route (Back, Home, open, Navigate up)."""
    a = step.action
    if a.action in ("open",) or (a.action == "system_button" and a.button in ("Back", "Home")):
        return True
    if a.action == "key" and (a.text or "").casefold() in ("back", "home"):
        return True
    return a.action == "click" and bool(re.search(r"navigate up|^back$", step_target(step), re.I))


def _name_in(v: Value, text: str, path_text: str) -> bool:
    """A value on screen; a person's name also by its first name ("Carmen" for Carmen Diaz) when
    the full name showed earlier on the path."""
    if in_text(v, text):
        return True
    parts = v.text.split()
    if v.kind == "name" and len(parts) >= 2 and len(parts[0]) >= 3 and value_in(v, norm(path_text)):
        return bool(re.search(rf"(?<![\w]){re.escape(norm(parts[0]))}(?![\w])", norm(text)))
    return False


@dataclass
class _Effect:
    kind: str
    why: str
    done: float = 1.0


def _path_facts(ctx: Context) -> dict:
    """What the path's own screens tell (pure: from the steps' observations)."""
    pages = [p for p in ctx.path if p is not None]
    now = ctx.screen
    parent = ctx.path[-1] if ctx.path else None
    root = ctx.path[0] if ctx.path else None
    # the forward chain: the screens since the path last navigated away (Back, Home, open…)
    chain: list[Screen] = []
    for step, page in zip(reversed(list(ctx.history)), reversed(ctx.path)):
        if page is not None:
            chain.append(page)
        if _is_navigation(step):
            break
    earlier_static = set()
    for p in pages:
        earlier_static |= set(p.static) | set(p.toasts)
    return {"now": now, "parent": parent, "root": root, "pages": pages, "chain": chain,
            "earlier_static": earlier_static}


def _past(verb: str) -> tuple[str, ...]:
    """Regular past forms of a word ("water" → "watered", "save" → "saved", "stop" → "stopped")."""
    if verb.endswith("e"):
        return (verb + "d",)
    if verb.endswith("y") and verb[-2:-1] not in "aeiou":
        return (verb[:-1] + "ied",)
    return (verb + "ed", verb + verb[-1] + "ed")


def _run_on(v: Value) -> tuple[str, str]:
    """(its name, the lower-case words the intent ran on after it) of a name value ("Notes
    notifications" → "Notes", "notifications"; "XL car" → "XL", "car"); else (its text, "")."""
    words = v.text.split()
    n = next((i for i, w in enumerate(words) if not w[:1].isupper()), len(words))
    if v.kind != "name" or not 0 < n < len(words):
        return v.text, ""
    return " ".join(words[:n]), " ".join(words[n:])


def asked_of(intent: Intent) -> str:
    """The intent without its free texts and without the words that name a field ("with phone
    +1 555…", "and email ann@…"): what it asks to be done ("Call me when you land" is the
    message, not a request to call; "email" before an address is no request to send one)."""
    asked = intent.text
    for v in sorted(intent.values, key=lambda v: -v.start):
        if v.kind in ("quoted", "phrase", "name"):  # objects, not requests ("Notes", "Call me…")
            # (a name run on into the words after it keeps them: "a XL car" asks for a car)
            head, tail = _run_on(v)
            asked = asked.replace(v.text, " " + tail if tail else " ")
        elif v.kind in ("email", "phone", "url"):
            head = asked[: v.start] if asked[v.start: v.start + len(v.text)] == v.text else None
            if head is not None:
                m = re.search(r"(\w+)\W*$", head)
                # (the intent's first word is its verb: "Email ann@…, cc …" asks to send one)
                if m and m.group(1).casefold() in ("email", "e-mail", "mail", "phone", "number", "mobile", "url") \
                        and head[: m.start()].strip(" .!?,;:"):
                    asked = head[: m.start()] + " " + asked[v.start:]
    return asked


def _values_accounted(ctx: Context, facts: dict, vals: Sequence[Value], *, chain_ok: bool) -> tuple[bool, list[Value]]:
    """Whether each value shows on the result screen, or was what the path settled on before it:
    in a form's field or a dialog on the screen the submit happened on, or — along the forward
    chain — the page's own title or the very item the path tapped.  A list that merely shows the
    value among others does not count (the path may have picked another item)."""
    now = facts["now"]
    path_text = "\n".join(x for p in facts["pages"] for x in p.static + p.fields)
    chosen: list[tuple[str, str]] = []  # (app, text): what the path committed to on each screen of the chain
    hist = list(ctx.history)
    n_chain = len(facts["chain"]) if chain_ok else 1
    for step, page in list(zip(hist, ctx.path))[-n_chain:]:
        if page is None:
            continue
        got = list(page.fields) + [page.dialog, page.title]
        if not chain_ok and page.fields:  # the form that was submitted: what it showed is what it held
            got += list(page.static)
        if step.action.action in ("click", "long_press", "type"):
            got.append(norm(step_target(step)))
        chosen += [(page.app, x) for x in got]
    pending = _unapplied(ctx)
    chosen_text = "\n".join(x for _, x in chosen if x and x not in pending)
    chosen_here = "\n".join(x for a, x in chosen if x and x not in pending and a == now.app)
    # the pages since the path last came into the app it ends in (its last stint there)
    stint = next((i + 1 for i in range(len(ctx.path) - 1, -1, -1)
                  if ctx.path[i] is not None and ctx.path[i].app != now.app), 0)
    parent = facts["parent"]
    # a bare number ("2 x Desk lamp") shows everywhere (prices, counters): it counts only where the
    # path put it, or as the whole of a small slot (a quantity, a level) on the last two screens
    small = [t for p in (now, parent) if p is not None for _, t in p.slots if len(t.split()) <= 5]
    # a value the path did not type must be what it picked (tapped, opened) or what the result
    # says (a toast, a dialog, the page's title): a list that merely shows it proves nothing
    picked = _picked_text(ctx)
    result = "\n".join((*now.toasts, now.dialog, now.title))
    if len(now.static) <= 12:  # a detail page (a player, an app's info, a conversation), not a list
        result += "\n" + now.shown
    missing = []
    # the value whose detail the path carried ("Carmen Diaz's address" → 59 Hill Street typed)
    carried = ctx.possessed() if _carried_over(ctx) else set()
    for v in vals:
        if v in carried:
            continue
        if v.kind == "number":
            token = rf"(?<![\w.,]){re.escape(norm(v.text))}(?![\w.,])"
            if in_text(v, chosen_text) or any(len(t.split()) <= 4 and re.search(token, t) for t in small):
                continue
        else:
            # a name that the intent's message also contains ("about Book saying … that book?")
            # is not accounted for by the message: its own place (a subject) must show it
            inside = [norm(u.text) for u in vals if u is not v and u.kind in ("quoted", "phrase")
                      and norm(v.text) in norm(u.text)]

            def own(text: str) -> str:
                for t in inside:
                    text = text.replace(t, " ")
                return text
            # whom it goes to is picked where it is sent from (Morty tapped in Messages is no
            # recipient of the e-mail sent in Mail)
            recipient = bool(re.search(r"\bto$", v.cue))
            k = _picked_text(ctx, app=now.app, since=stint) if recipient else picked
            c = chosen_here if recipient else chosen_text
            if inside:
                r, c, k = own(norm(result)), own(norm(c)), own(norm(k))
            else:
                r = result
            if _name_in(v, r, path_text) or _name_in(v, c, path_text) or _name_in(v, k, path_text):
                continue
            # a name the intent ran on into the words after it ("Notes notifications", "a XL car"):
            # the name is the result page's title or what the path picked (the words after it are
            # the intent's own: asked_of keeps them)
            head, tail = _run_on(v)
            if tail and any(_name_in(Value(head, v.kind, v.cue, v.start), t, path_text) for t in (now.title, k)):
                continue
        missing.append(v)
    return not missing, missing


def _typed_fields(history):
    """(index, step, the screen it was typed on, the focused field) for every type step of
    ``history`` whose screen shows a focused field."""
    for i, step in enumerate(history):
        obs = step.observation
        if step.action.action != "type" or obs is None:
            continue
        el = next((e for e in obs.elements if e.editable and e.focused), None)
        if el is not None:
            yield i, step, obs, el


def _unapplied(ctx: Context) -> set[str]:
    """Texts typed into a field that has its own button beside it (Apply, Add, Go, OK…) which
    the path never tapped afterwards: typed, but never applied (normalised)."""
    out: set[str] = set()
    hist = list(ctx.history)
    for i, step, obs, el in _typed_fields(hist):
        left, t, r, b = el.bounds
        # beside it, or right under it with nothing between ("Promo code" over "Apply")
        inline = [lab for e, lab in read_screen_of(obs).clickables if not e.editable and SUBMIT.search(lab) and (
                  (e.bounds[1] < b and e.bounds[3] > t and e.bounds[0] >= (left + r) // 2)
                  or (0 <= e.bounds[1] - b <= (b - t) and e.bounds[0] < r and e.bounds[2] > left))]
        if not inline:
            continue
        later = {norm(step_target(s)) for s in hist[i + 1:] if s.action.action == "click"}
        if not any(norm(lab) in later for lab in inline) and not any(
                s.action.action in ("key", "system_button")
                and (s.action.button or s.action.text or "").casefold() == "enter" for s in hist[i + 1:]):
            out.add(norm(field_text(el) + (step.action.text or "")))
            out.add(norm(step.action.text or ""))
    return out


def _effects(ctx: Context, facts: dict) -> list[_Effect]:
    """Every sign on this screen that the path just achieved (part of) the intent."""
    if not ctx.history:
        return []
    last_target = step_target(ctx.history[-1])
    asked = asked_of(ctx.intent)
    signs = (
        _confirmed(ctx, facts, asked),
        _switched(ctx, facts),
        _changed(ctx, facts),
        _flipped(ctx, facts, last_target),
        _deleted(ctx, facts, asked),
        _delivered(ctx, facts, asked, last_target),
    )
    return [e for e in signs if e is not None]


def _confirmed(ctx: Context, facts: dict, asked: str) -> _Effect | None:
    """1. A confirmation or result text that the last step made appear, confirming what the intent asks."""
    intent, history = ctx.intent, ctx.history
    now, parent, root = facts["now"], facts["parent"], facts["root"]
    before = set(parent.static) | set(parent.toasts) if parent is not None else set()
    at_root = set(root.static) | set(root.toasts) if root is not None else set()
    info = [t for _, t in now.slots]
    same_app = {x for p in facts["pages"] if p.app == now.app for x in p.static + p.toasts}
    fresh_lines = [x for x in now.toasts + tuple(info) if x not in before and x not in at_root
                   and (x not in same_app or x in now.toasts)]
    small_page = len(now.static) <= 10
    for x in dict.fromkeys(fresh_lines):
        if re.search(r"\?|\b(will|would|can|may|if)\b", x):
            continue
        trusted = x in now.toasts or x == now.title or small_page or x in now.dialog or len(x.split()) <= 2 or \
            (parent is not None and parent.similar(now) >= 0.5)
        if not trusted:
            continue
        bare = x
        for v in intent.values:  # "Ordered by mistake" is the intent's own text, not a confirmation
            bare = bare.replace(norm(v.text), " ")
        cue = _confirmation_cue(x, bare, now, asked)
        picked = [norm(step_target(s)) for s in history[-2:] if s.action.action in ("click", "long_press")]
        if cue and any(t and t in bare and not set(words_of(t)) <= intent.words for t in picked):
            cue = ""  # "Added to Chill": the confirmation names what the path picked, not what was asked
        if cue and _DELETE_INTENT.search(asked) and not _DELETED.search(cue):
            cue = ""  # "Driver on the way" confirms a booking, not the cancellation asked for
        if cue and not _NOT_DONE_ERROR.search(x):
            return _Effect("confirmed", f"the screen now shows {x!r}")
    return None


def _confirmation_cue(x: str, bare: str, now: Screen, asked: str) -> str:
    """The words of the line ``x`` (``bare``: without the intent's values) that confirm what the
    intent asks: a success word, its own verb done ("Aloe watered"), a result ("Now playing")."""
    m = next((m for m in SUCCESS.finditer(bare) if _confirms(m.group(0), asked)), None)
    cue = m.group(0) if m else ""
    if not cue and (x in now.toasts or x in now.dialog):
        # a toast saying the intent's own verb is done ("Aloe watered" for "Water the Aloe")
        done = [w for w in re.findall(r"[a-z]+", asked.casefold()) if len(w) >= 3 and w not in STOP]
        cue = next((p for w in done for p in _past(w) if re.search(rf"\b{p}\b", bare)), "")
    if not m:
        for pat, wanted in _RESULT_CUES:
            mm = re.search(rf"\b({pat})\b", bare)
            if mm and re.search(wanted, asked, re.I):
                if pat.startswith("now playing") and _NEGATED_PLAY.search(asked):
                    continue
                cue = mm.group(0)
                break
    return cue


def _switched(ctx: Context, facts: dict) -> _Effect | None:
    """2. A switch the intent names, flipped along the path into the asked state."""
    intent, now = ctx.intent, facts["now"]
    want = _wanted_state(intent)
    for lab, checked in now.switches:
        # the switch the intent names: all its words in the intent, or close in meaning
        # ("flight mode" / "Airplane mode"), not merely sharing a word ("dark mode" / "Airplane mode")
        if overlap(lab, intent.words) < 0.99 and ctx.sims([lab])[0] < 0.45:
            continue
        target = want if want is not None else True
        if checked != target:
            continue
        was = [dict(p.switches).get(lab) for p in facts["pages"] if p.app == now.app]
        if any(w is not None and w != checked for w in was):
            return _Effect("switched", f"the switch {lab!r} is now {'on' if checked else 'off'}", 0.95)
    return None


def _changed(ctx: Context, facts: dict) -> _Effect | None:
    """3. A value shown on the page changed into the intent's value (a setting picked, a stepper moved)."""
    intent, now = ctx.intent, facts["now"]
    if not (ctx.history[-1].action.action == "click" and intent.values):
        return None
    submit_left = any(SUBMIT.search(lab) for _, lab in now.buttons)
    # the same page (same title) before the change, not another item's page of the same layout
    same = [p for p in facts["pages"] if p.app == now.app and p.similar(now) >= 0.5 and p.title == now.title]
    if not (same and not submit_left and not now.fields):
        return None
    ref = dict(same[-1].slots)
    for where, text in now.slots:
        old = ref.get(where)
        if old is None or old == text:
            continue
        new_vals = [v for v in intent.values if in_text(v, text) and not in_text(v, old)]
        # the setting that changed must be the one the intent names ("Ring volume", not "Media volume")
        y = int(where.rsplit(",", 1)[-1])
        above = sorted(((y - int(w.rsplit(",", 1)[-1]), t) for w, t in now.slots + now.buttons
                        if 0 <= y - int(w.rsplit(",", 1)[-1]) <= 8 and (w, t) != (where, text)),
                       key=lambda p: p[0])
        own = text
        for v in new_vals:
            own = own.replace(norm(v.text), " ")
        named = overlap(own, intent.words) > 0 or (above and overlap(above[0][1], intent.words) > 0)
        if new_vals and named and all(in_text(v, now.shown) for v in intent.values):
            return _Effect("changed", f"{old!r} became {text!r}", 0.9)
    return None


def _flipped(ctx: Context, facts: dict, last_target: str) -> _Effect | None:
    """4. The control the intent names was used and flipped (Like → Liked, Pin → Unpin, Pause → Play)."""
    intent, now, parent = ctx.intent, facts["now"], facts["parent"]
    tw = words_of(last_target)
    iws = set(intent.words) | {_SYNONYMS[w] for w in intent.words if w in _SYNONYMS}
    if ctx.history[-1].action.action == "click" and parent is not None and tw and parent.similar(now) >= 0.5 and \
            all(any(w == iw or (len(w) >= 4 and (iw.startswith(w) or w.startswith(iw))) for iw in iws) for w in tw):
        was = dict(parent.buttons)
        tgt = norm(last_target)
        spots = [w for w, lab in was.items() if lab == tgt]
        for where in spots:
            lab = dict(now.buttons).get(where)
            if lab is not None and lab != tgt:
                return _Effect("flipped", f"'{last_target}' became {lab!r}", 0.9)
    return None


def _deleted(ctx: Context, facts: dict, asked: str) -> _Effect | None:
    """5. Something the intent asks to delete is gone from the page it was on (seen in the app
    itself: leaving the app, or the home screen, hides everything)."""
    intent, now, parent = ctx.intent, facts["now"], facts["parent"]
    if not (_DELETE_INTENT.search(asked) and not now.dialog and parent is not None and parent.app == now.app):
        return None
    steps = list(ctx.history[-2:])
    if not any(s.action.action == "click" and _DELETE_CONTROL.search(step_target(s)) for s in steps):
        return None
    objs = [v for v in intent.values if v.kind in ("name", "quoted", "phrase", "number")]
    gone = []
    for v in objs:
        if in_text(v, now.shown):
            continue
        in_dialog = parent is not None and in_text(v, parent.dialog)
        # shown on the page as an item (not a field's content cleared)
        on_page = any(in_text(v, "\n".join(p.static)) and p.similar(now) >= 0.35 for p in facts["pages"]
                      if p.app == now.app and not p.dialog)
        if in_dialog or on_page:
            gone.append(v)
    rest = [v for v in intent.values if v not in gone and not in_text(v, now.shown)]
    if gone and not rest:
        return _Effect("deleted", f"{gone[0].text!r} is gone after '{step_target(steps[-1])}'", 0.95)
    return None


def _delivered(ctx: Context, facts: dict, asked: str, last_target: str) -> _Effect | None:
    """6. What was in a field is now shown as content after a submit (a message sent, a note saved)."""
    now, parent = facts["now"], facts["parent"]
    last = ctx.history[-1]
    submitted = (last.action.action == "click" and bool(SUBMIT.search(last_target))) or \
        (last.action.action == "system_button" and last.action.button == "Enter") or last.action.action == "key"
    # the control says what was done with it ("Send" → sent): that must be what the intent asks
    verb = (re.findall(r"[a-z]+", last_target.casefold()) or ["enter"])[0]
    forms = [p for p in ("sent" if verb == "send" else verb, *_past(verb))
             if any(re.fullmatch(c, p) for c, _ in _CONFIRMS)]  # the confirmation words it is known for
    fits = not forms or any(_confirms(p, asked) for p in forms)
    if submitted and fits and parent is not None and parent.fields and not now.fields:
        earlier = {x for p in facts["pages"] if p.app == now.app for x in p.static}
        for f in parent.fields:
            if len(f) >= 3 and f in now.static and f not in earlier:
                return _Effect("delivered", f"{f!r} now shows on the page")
    return None


# what kinds of value a field takes, by its label (general form knowledge, first match wins;
# None: free text, anything goes)
_FIELD_KINDS: tuple[tuple[re.Pattern[str], frozenset[str] | None], ...] = tuple(
    (re.compile(p, re.I), None if k is None else frozenset(k.split())) for p, k in (
        (r"\b(to|cc|bcc|recipients?|guests?|invitees?|attendees?|participants?|share with)\b", "name email phone"),
        (r"search|find|query|look up", None),
        (r"compose|message|body|\btext\b|note|content|comment|description|caption|reply|reason", None),
        (r"e-?mail", "email"),
        (r"phone|mobile|\btel\b|number", "phone number"),
        (r"\btime\b|\bhour|\bat\b", "time number"),
        (r"\bdate\b|\bday\b|\bwhen\b", "date number"),
        (r"location|address|where|place|destination|city|street", "name phrase quoted number"),
        (r"title|subject|name|label", "name quoted phrase number"),
    ))
def _field_takes(label: str) -> tuple[str, frozenset[str] | None]:
    for i, (pat, kinds) in enumerate(_FIELD_KINDS):
        if pat.search(label):
            return ("recipient", "search", "free")[i] if i < 3 else "typed", kinds
    return "", None


def _kind_of(text: str) -> str:
    for kind, pat in _VALUE_PATTERNS[1:]:
        m = pat.fullmatch(text.strip())
        if m:
            return kind
    return "phrase"


def _entries(ctx: Context) -> list[tuple[str, str, tuple[str, ...]]]:
    """(field label, the field's content after typing, the labels of the form's fields) for
    every type step of the path."""
    out = []
    for _, step, obs, el in _typed_fields(ctx.history):
        before = field_text(el)
        form = tuple(field_label(e) for e in obs.elements if e.editable and e.enabled)
        out.append((field_label(el), before + (step.action.text or ""), form))
    return out


def _form_misfit(ctx: Context, seen_text: str, *, submitted: bool = False) -> str:
    """Why the path's typing cannot be what the intent asks for ("" when it can): a field's
    content that is no intent value (two values run together), a value in a field that does
    not take its kind (a subject in To, a time in Location), a whole name in a first- or
    last-name field, a recipient typed into the message, one value in two fields; and, once the
    form was ``submitted``, a name only partly entered in its name fields."""
    vals = ctx.intent.values
    has_message = any(v.kind in ("quoted", "phrase") for v in vals)
    placed: dict[str, str] = {}
    for label, content, fields in _entries(ctx):
        why = _entry_misfit(ctx, seen_text, label, content, fields, has_message, placed)
        if why:
            return why
    return _split_name_misfit(ctx, submitted)


def _entry_misfit(ctx: Context, seen_text: str, label: str, content: str, fields: tuple[str, ...], has_message: bool,
                  placed: dict[str, str]) -> str:
    """Why the field ``label`` holding ``content`` (on a form of ``fields``) cannot be what the
    intent asks for ("" when it can); records in ``placed`` the field each value went into."""
    vals = ctx.intent.values
    c = norm(content).rstrip(".!?;, ")
    if not c:
        return ""
    role, takes = _field_takes(label)
    v = next((v for v in vals if norm(v.text).rstrip(".!?;, ") == c), None)
    if v is None:
        # adjacent values the intent writes as one ("41" and "Queen's Walk" in "lives at 41 Queen's Walk")
        span = [u for u in vals if re.search(rf"(?<![\w]){re.escape(norm(u.text))}(?![\w])", c)]
        if len(span) >= 2 and re.search(rf"(?<![\w]){re.escape(c)}(?![\w])", norm(ctx.intent.text)):
            v = Value(text=content.strip(), kind="phrase", cue=span[0].cue, start=span[0].start)
    part = v is None and next((v for v in vals if re.search(rf"(?<![\w]){re.escape(c)}(?![\w])", norm(v.text))), None)
    if v is None and part:
        v = part
    if v is None:
        if len(c) >= 3 and c in seen_text:  # copied from a screen on the path
            kind = _kind_of(content)
        else:
            if role == "search" and any(w in ctx.intent.words for w in words_of(c)):
                return ""
            return f"the field '{label}' holds {content!r}, which is not one of the intent's values"
    else:
        kind = v.kind
    if role == "search":
        return ""
    if part and v.kind in ("quoted", "phrase"):
        return f"the field '{label}' holds only part of the message {v.text!r}"
    if kind == "number" and role != "free" and not re.search(_KIND_FIELDS["number"], label.casefold()):
        return f"the number {content!r} went into '{label}', which is not a field for a number"
    if takes is not None and kind not in takes:
        return f"the field '{label}' got {content!r}, a {kind} it does not take"
    if v is not None and v.kind == "name" and len(v.text.split()) >= 2 and not part and (
            FIRST_NAME.search(label) or LAST_NAME.search(label)):
        return f"the whole name {v.text!r} went into '{label}'"
    if role == "recipient" and kind == "name" and any(re.search(r"e-?mail", f, re.I) for f in fields) \
            and not re.search(r"e-?mail", label, re.I) and re.search(r"^(to|cc|bcc)\b", label, re.I):
        # an e-mail form's To / Cc takes an address: a bare name is nobody's ("Julia", not julia@…)
        return f"the name {content!r} went into '{label}' of an e-mail, which takes an address"
    # the one it goes to: "to Alice", "text Bob", "share … with Quentin"
    recipient = v is not None and v.kind in ("name", "email", "phone") and (
        v.cue.endswith(" to")
        or (v.cue.endswith(" with") and re.search(r"\b(share|send|forward)\b", ctx.intent.text, re.I)))
    if role == "free" and (has_message or recipient) and v is not None and v.kind in ("name", "email", "phone") \
            and not any(norm(v.text) in norm(u.text) for u in vals if u.kind in ("quoted", "phrase")):
        return f"{v.text!r} went into the message field '{label}' instead of the message"
    if v is not None and not part and len(fields) > 1 and not (role == "recipient" and kind in takes) \
            and not (role == "free" and kind in ("quoted", "phrase")):
        # another field of the same form fits the value far better ("Trip ideas", titled, in the body)
        here = _fit_of(ctx, v, label)
        better = [f for f in fields if f != label and _fit_of(ctx, v, f) > here + 0.3]
        if better:
            return f"{v.text!r} went into '{label}', though '{better[0]}' is the field for it"
    if v is not None and not part:
        key = norm(v.text)
        if placed.get(key, label) != label:
            return f"{v.text!r} went into both '{placed[key]}' and '{label}'"
        placed[key] = label
    return ""


def _fit_of(ctx: Context, v: Value, label: str) -> float:
    """How well ``v`` fits the field ``label`` (:func:`~m2agents.offline.options._fit`)."""
    return _fit(v, label, ctx.sims_between(label, f"{v.cue} {v.text}"))


def _split_name_misfit(ctx: Context, submitted: bool) -> str:
    """Why a person's name split over a form's first- and last-name fields is misplaced ("" when
    it is not): it goes there whole, the rest in the last-name field, and nowhere else in full
    ("Lena" as first name, "Lena Vogel" as address)."""
    entries = _entries(ctx)
    for v in ctx.intent.values:
        parts = v.text.split()
        if v.kind != "name" or len(parts) < 2:
            continue
        first, rest = norm(parts[0]), norm(" ".join(parts[1:]))
        has_first = any(FIRST_NAME.search(lab) and norm(c) == first for lab, c, _ in entries)
        has_last = any(LAST_NAME.search(lab) and norm(c) == rest for lab, c, _ in entries)
        if not (has_first or has_last):
            continue
        elsewhere = [lab for lab, c, _ in entries
                     if norm(c) == norm(v.text) and not (FIRST_NAME.search(lab) or LAST_NAME.search(lab))]
        if elsewhere:
            return f"the name {v.text!r} went into '{elsewhere[0]}' beside its name fields"
        forms = {f for _, _, fs in entries for f in fs}
        if submitted and ((any(FIRST_NAME.search(f) for f in forms) and not has_first) or (
                any(LAST_NAME.search(f) for f in forms) and not has_last)):
            return f"only part of the name {v.text!r} was entered in its name fields"
    return ""


_CREATES = re.compile(r"\b(add|create|write|make|compose|start|jot(?: down)?|new)\s+(?:a|an|the)\s+\w+\s*[\"“‘']?$",
                      re.I)
_THE_ITEM = re.compile(r"\bthe\s+[a-z]+(?:\s+(?:titled|named|called|about|with|from))?\s*[\"“‘']?$", re.I)


def _refers(text: str, v: Value) -> bool:
    """Whether the intent names ``v`` as an existing item ("the email "Rent reminder"")."""
    head = text[: v.start]
    # "with the text …", "and the subject …" name a field to fill, not an item that exists
    attribute = re.search(r"\b(with|and|saying)\s+the\s+\w+\s*[\"“‘']?$", head, re.I)
    # "my Shopping note", "the Rent reminder email": a possessive or article right before the value
    named_before = bool(_THE_ITEM.search(head)) or bool(re.search(r"\b(my|the)\s+[\"“‘']?$", head, re.I))
    return (v.kind in ("name", "quoted", "phrase") and named_before and not _CREATES.search(head)
            and not attribute)


def _abandoned(ctx: Context) -> set[int]:
    """The steps whose pages the path went back from (Back, Navigate up): what was picked or
    shown there was given up, not kept.  A step back to a screen like an earlier one of the
    path (same app and title) gives up every step since that screen; otherwise the page it
    was taken on."""
    out: set[int] = set()
    screens = list(ctx.path) + [ctx.screen]
    for i, step in enumerate(ctx.history):
        a = step.action
        back = (a.action == "system_button" and a.button == "Back") or (
            a.action == "click" and bool(re.search(r"^(navigate up|back)$", step_target(step), re.I)))
        after = screens[i + 1]
        if not back or after is None:
            continue
        j = next((j for j in range(i - 1, -1, -1) if screens[j] is not None and screens[j].app == after.app
                  and (screens[j].hash == after.hash or (screens[j].title and screens[j].title == after.title))), None)
        out.update(range(j if j is not None else i, i + 1))
    return out


def _picked_text(ctx: Context, app: str | None = None, since: int = 0) -> str:
    """What the path picked: every tapped element with the texts inside it, and the titles and
    dialogs of the pages it went through (normalised, one per line), except on the pages it
    went back from; only in ``app`` and from step ``since`` on, when given."""
    out = []
    gone = _abandoned(ctx)
    for i, (step, page) in enumerate(zip(ctx.history, ctx.path)):
        if page is None or i in gone or i < since or (app is not None and page.app != app):
            continue
        out += [page.title, page.dialog]
        if step.action.action in ("click", "long_press") and step.action.coordinate and step.observation is not None:
            els = step.observation.elements
            el = element_at(els, *step.action.coordinate, want="enabled")
            if el is not None:
                out.append(norm(" ".join(e.label for e in els if e.label and inside(e, el))))
    out.append(ctx.screen.title)
    return "\n".join(x for x in out if x)


def _elsewhere(ctx: Context, now: Screen) -> bool:
    """The effect shows in an app whose usual uses are known and that nothing in the intent
    points at, while its words point at others ("Create a note …" saved as a calendar event).
    An app nothing is known of is never vetoed; nor is one the intent's words hint at at all
    ("Stop Messages from sending notifications" is done in Settings)."""
    app = norm((now.app or "").rsplit(".", 1)[-1]).replace(" ", "")
    if not app or now.home or app not in _APP_WORDS:
        return False
    text = ctx.intent.text  # what the intent asks, without the texts it gives ("a note Meeting agenda")
    for v in ctx.intent.values:
        text = text.replace(v.text, " ")
    hints = app_hints(text)
    # (a share leaves the app it starts in: "Share X from Maps with Vera" ends in Messages)
    return bool(hints) and hints.get(app, 0.0) == 0.0 and not _SHARE.search(text)


def _judge_outcome(ctx: Context) -> tuple[str, float, str] | None:
    """(status, done, why) when the path's screens show the intent achieved or ruined; else None."""
    if not ctx.history:
        return None
    facts = _path_facts(ctx)
    now = facts["now"]
    effects = _effects(ctx, facts)
    if not effects:
        return None
    filling = [e for e in ctx.screen.editables if field_text(e) and _field_takes(field_label(e))[0] != "search"]
    if filling and not any(e.kind in ("switched", "delivered") for e in effects):
        return None  # a form still being filled in (a search box holding its query is no form)
    eff = effects[0]
    if _elsewhere(ctx, now):
        return None  # achieved in another app than the one the intent asks for
    # what the path typed that is neither in the intent nor copied from a screen on the path
    intent_norm = norm(ctx.intent.text)
    seen_text = norm("\n".join(x for p in facts["pages"] for x in p.static))
    wrong = [t for t in ctx.typed() if norm(t) and norm(t) not in intent_norm and norm(t) not in seen_text]
    if wrong:
        return "failure", 0.0, f"the path typed {wrong[0]!r}, which the intent does not ask for, and {eff.why}"
    misfit = _form_misfit(ctx, seen_text, submitted=True)
    if misfit:
        return "failure", 0.0, f"{misfit}, although {eff.why}"
    # "share X from Maps with Mateo": a share goes through the app's Share, not a message typed by hand
    if _SHARE.search(ctx.intent.text) and ctx.intent.app_names and not any(
            re.match(r"share\b", step_target(s), re.I) for s in ctx.history):
        return None
    vals = ctx.intent.values
    if _made_anew(ctx) or not _items_picked(ctx, facts, intent_norm):
        return None
    if eff.kind == "deleted":
        return "success", eff.done, f"{eff.why}"
    if eff.kind in ("flipped", "switched"):  # on the page of the very item the intent names
        absent = [v for v in vals if v.kind in ("name", "quoted", "phrase") and len(v.text.split()[0]) >= 3
                  and not re.search(rf"(?<![\w]){re.escape(norm(v.text.split()[0]))}(?![\w])", facts["now"].shown)]
        if absent:
            return None
    parent = facts["parent"]
    chain_ok = parent is None or not parent.fields
    # (and the place a route must end at that the intent names by a common word: home, work)
    ok, missing = _values_accounted(ctx, facts, (*vals, *kept_places(ctx.intent.text)), chain_ok=chain_ok)
    if not ok or not _choices_named(ctx, facts):
        return None
    return "success", eff.done, f"{eff.why}, and the intent's values are accounted for"


def _made_anew(ctx: Context) -> bool:
    """The intent changes a thing that exists already ("update the contact", "reschedule the
    event"), and the path typed its name: a new one was made instead."""
    if _UPDATE_INTENT.search(ctx.intent.text):
        typed = {norm(t) for t in ctx.typed()}
        typed_words = {w for t in typed for w in t.split()}
        # typed whole, or in parts (first and last name into their fields)
        if any(v.kind == "name" and (norm(v.text) in typed
                                     or (len(norm(v.text).split()) >= 2 and set(norm(v.text).split()) <= typed_words))
               and not re.search(r"\b(to|as|named|called|titled)$", v.cue) for v in ctx.intent.values):
            return True
    return False


def _items_picked(ctx: Context, facts: dict, intent_norm: str) -> bool:
    """Every item the intent names as existing ("the email 'Rent reminder'", "the contact Laura
    Bennett") was picked by the path (tapped, its page opened), not typed or merely passed; and
    one picked in another app than the effect's was carried over."""
    now = facts["now"]
    picked = _picked_text(ctx)
    for v in ctx.intent.values:
        if _refers(ctx.intent.text, v):
            # typed: a new item was made instead, unless the field is named like what the intent
            # calls the value ("apply the code WELCOME5" into "Promo code")
            m = _THE_ITEM.search(ctx.intent.text[: v.start])
            noun = m.group(0).split()[1] if m else ""
            if any(norm(v.text) == norm(c) and (stem(noun) not in words_of(label) or _FREE_TEXT.search(label))
                   for label, c, _ in _entries(ctx) if _field_takes(label)[0] != "search"):
                return False
            if any(norm(v.text) == norm(c) for label, c, _ in _entries(ctx) if _field_takes(label)[0] != "search"):
                continue
            if not in_text(v, picked):
                return False
            # picked in another app than the one the effect shows in: the path must have carried
            # something from there (typed what it read there), or it left the item behind
            if not in_text(v, _picked_text(ctx, app=now.app)):
                elsewhere = {x for p in facts["pages"] if p.app != now.app for x in p.static}
                carried = [t for t in ctx.typed() if norm(t) and norm(t) not in intent_norm
                           and any(norm(t) in x for x in elsewhere)]
                # or the app it went to received it (a share fills the message with the song)
                typed = {norm(t) for t in ctx.typed()}
                arrived = any(in_text(v, f) and f not in typed for p in facts["pages"] if p.app == now.app
                              for f in p.fields)
                if not carried and not arrived:
                    return False
    return True


def _choices_named(ctx: Context, facts: dict) -> bool:
    """A choice the intent names (walk, XL, transit) is the one selected on the last page that
    offers choices (named by the intent's own words, or as one of its values: "XL"; not a word
    inside a name — the Hotels chip is no choice of "Pine Hotel")."""
    own = set(words_of(" ".join(own_words(ctx.intent))))
    given = {norm(v.text) for v in ctx.intent.values}
    for p in [facts["now"]] + facts["chain"]:
        named = [(lab, on) for lab, on in p.choices
                 if set(words_of(lab)) and (set(words_of(lab)) <= own or norm(lab) in given)]
        if p.choices:
            if any(not on for _, on in named):
                return False
            break
    return True
