"""The offline backend: InferAgent, OrchestraAgent and JudgeAgent without a model server.

They read the observation's UI element tree (never the screenshot, never ground truth)
and score things against the intent with a real sentence embedder (all-MiniLM-L6-v2,
:mod:`miner.agents.embedding`) plus a few hand-made features.  Honest and weak: enough
to run the whole miner on a CPU, on the virtual phone, in tests and demos.

How a proposal is made
    Every action the screen affords (click each clickable, type an intent value into the
    focused field, scroll each list, Back, wait, open an app, terminate) becomes an
    :class:`Option` with a feature vector (:data:`FEATURES`).  A :data:`Scorer` maps the
    matrix of feature vectors to scores; the default is :class:`LinearScorer` over
    :data:`WEIGHTS`, the one place the hand-tuned numbers live.  A trained
    ``torch.nn.Module`` can replace it (:class:`TorchScorer`).  ``propose`` returns the
    best option not equivalent to an earlier candidate; ``choose`` returns the option
    among the given candidates with the best score.

The path
    Every step of the history carries the screen it was taken on, so the agents know
    whether the last step changed the screen ("led nowhere"), whether the path is back on
    a screen it has visited (a loop), and what each step made appear.  They keep no
    memory between calls: a resumed search asks them again and gets the same answers.
"""

from __future__ import annotations

import hashlib
import math
import random
import re
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Callable, Iterable, Literal, Sequence

import numpy as np

from miner.actions import Action, equivalent, format_action, swipe_direction
from miner.agents.base import (
    Candidate,
    Choice,
    MergeResult,
    Outcome,
    ProcessJudgment,
    Step,
    Usage,
)
from miner.agents.embedding import Embedder, get_embedder
from miner.environment import Observation, UIElement, element_at

# =============================================================================
# Features and weights: the one place the hand-tuned numbers live
# =============================================================================

FEATURES: tuple[str, ...] = (
    # one-hot action kind (acts as a per-kind bias)
    "is_click",
    "is_long_press",
    "is_type",
    "is_enter",
    "is_scroll",
    "is_back",
    "is_home",
    "is_wait",
    "is_open",
    "is_done",
    "is_give_up",
    # what the option targets, against the intent
    "sim",  # cosine(intent, target text)
    "sim_gap",  # sim minus the best sim on this screen (<= 0)
    "overlap",  # fraction of the target's words found in the intent
    "value",  # the target shows one of the intent's values (a name, a number, a quoted text)
    "field_fit",  # type / focus: how well the best unused value fits the field
    "field_done",  # click a field whose content is already an intent value
    "pending",  # click elsewhere while the focused field still waits for a value that fits it
    "clear",  # clear a field that holds text the intent does not ask for
    "submit",  # a submit-like button (Save, Send, OK) once the intent's values are entered
    "toggle",  # a switch the intent asks to flip, in the wrong state
    "toggle_ok",  # a switch already in the state the intent asks for
    "long_press_cue",  # the intent says delete / remove / pin / long press
    "sponsored",  # an advertisement (a distractor)
    # what the path did
    "visited",  # this target was acted on earlier in the path
    "loop",  # doing this again from a screen the path has already been on
    "nowhere",  # the same action as the previous step, which did not change the screen
    # the screen as a whole
    "loading",  # the screen shows a loading indicator (wait)
    "lost",  # 1 - best match of anything on screen to the intent (back)
    "unseen",  # scroll: wanted values / words are not visible yet
    "scrolled",  # scroll: how many times the path already scrolled this way
    "done",  # the judge's confidence that the intent is achieved (terminate)
    "filled",  # enter: the focused field holds an intent value
    "app_named",  # open: the intent names an app that no icon on this screen shows
    "app_hint",  # a launcher icon of the app this kind of intent belongs in (email → Mail)
    "home_screen",  # the screen is the launcher
    "depth",  # steps in the path so far / 10
)

WEIGHTS: dict[str, float] = {
    "is_click": 0.0,
    "is_long_press": -0.9,
    "is_type": 0.2,
    "is_enter": -0.4,
    "is_scroll": -0.15,
    "is_back": -0.55,
    "is_home": -1.2,
    "is_wait": -1.5,
    "is_open": -1.0,
    "is_done": -1.4,
    "is_give_up": -2.5,
    "sim": 1.0,
    "sim_gap": 0.6,
    "overlap": 0.6,
    "value": 0.8,
    "field_fit": 1.3,
    "field_done": -0.8,
    "pending": -0.8,
    "clear": 1.4,
    "submit": 0.7,
    "toggle": 0.9,
    "toggle_ok": -0.8,
    "long_press_cue": 1.0,
    "sponsored": -1.0,
    "visited": -0.35,
    "loop": -1.2,
    "nowhere": -2.0,
    "loading": 3.0,
    "lost": 0.55,
    "unseen": 1.0,
    "scrolled": -0.2,
    "done": 2.6,
    "filled": 0.9,
    "app_named": 1.6,
    "app_hint": 0.9,
    "home_screen": 0.0,
    "depth": 0.0,
}

# The process model's logit_valid is a weighted sum of these (logit_invalid = 0).
JUDGE_FEATURES: tuple[str, ...] = (
    "bias",
    "relevance",  # best cosine of an element on screen with the intent
    "screen_sim",  # cosine of the whole screen text with the intent
    "coverage",  # fraction of the intent's values / key words visible or typed
    "progress",  # the path's step descriptions against the intent
    "wrong_typed",  # texts typed that are not in the intent
    "error",  # the screen shows an error
    "loop",  # the path revisits a screen
    "nowhere",  # the last step did not change the screen
    "depth",  # steps / 10
    "advance",  # share of the intent's values that the last step made appear (shown or entered)
    "right_app",  # the app in front is the one the intent names or belongs in
    "wrong_app",  # another app than the one the intent belongs in (not the home screen)
    "ad",  # the last step tapped an advertisement
    "entry",  # a field on screen fits a value of the intent that is not entered yet (a search box, a form)
)
JUDGE_WEIGHTS: dict[str, float] = {
    "bias": -2.2,
    "relevance": 2.2,
    "screen_sim": 1.5,
    "coverage": 1.6,
    "progress": 0.8,
    "wrong_typed": -2.0,
    "error": -1.5,
    "loop": -2.0,
    "nowhere": -3.0,
    "depth": -0.3,
    "advance": 2.0,
    "right_app": 0.8,
    "wrong_app": -1.5,
    "ad": -2.5,
    "entry": 1.2,
}

# A scorer maps an (n, len(FEATURES)) float32 matrix to n scores.
Scorer = Callable[[np.ndarray], np.ndarray]


class LinearScorer:
    """``features @ weights``: the default, hand-tuned scorer."""

    def __init__(self, weights: dict[str, float] | None = None, names: Sequence[str] = FEATURES):
        weights = WEIGHTS if weights is None else weights
        unknown = set(weights) - set(names)
        if unknown:
            raise ValueError(f"unknown feature(s) in weights: {', '.join(sorted(unknown))}")
        self.names = tuple(names)
        self.weights = np.array([weights.get(n, 0.0) for n in self.names], dtype=np.float32)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=np.float32) @ self.weights

    def to_torch(self):
        """An ``nn.Linear(len(FEATURES), 1)`` initialised with these weights (for fine-tuning)."""
        import torch

        layer = torch.nn.Linear(len(self.names), 1, bias=False)
        with torch.no_grad():
            layer.weight.copy_(torch.from_numpy(self.weights)[None, :])
        return layer


class TorchScorer:
    """Wrap a trained ``torch.nn.Module`` (features → one score per row) as a :data:`Scorer`."""

    def __init__(self, module):
        self.module = module.eval()

    def __call__(self, x: np.ndarray) -> np.ndarray:
        import torch

        with torch.inference_mode():
            out = self.module(torch.as_tensor(np.asarray(x, dtype=np.float32)))
        return out.reshape(-1).cpu().numpy().astype(np.float32)


# =============================================================================
# Reading the intent
# =============================================================================

_STOP = frozenset(
    """a an the to of in on at for from with by and or into onto my me i you your it its this that
    these those is are be as up down all any some new please then than so just now can could would
    should will app application using use via named called titled saying says which who what
    set make go open tap click press find search select choose show view add create turn
    through about before after until there them anymore now right again too also instead here""".split()
)
_VERBS = frozenset(
    """open send call text message set add create delete remove turn switch enable disable book
    order buy find search show play pause start stop go navigate get check change rename edit update
    schedule remind mark pin share save archive reply forward write compose type enter select choose
    make give reserve cancel move copy clear install uninstall sort filter view look put jot throw
    recommend invite email mail archive reply respond pause mark like unlike mute unmute start
    bring take navigate drive walk purchase apply use get reschedule recommend jot""".split()
)
_NAME_BREAK = frozenset("""saying says said titled named called about because but when while if x than
    out that which who whose mode class route directions on off playlist playlists note notes list app needs wants
    has have chat conversation folder album""".split())
_NOT_NAMES = frozenset("i i'll i'm i've i'd how what when where why who can could would should will do does".split())
_RECIPIENT_VERBS = frozenset("text message email mail call phone ring invite tell ask remind".split())
_MONTHS = (
    "january|february|march|april|may|june|july|august|september|october|november|december|"
    "jan|feb|mar|apr|jun|jul|aug|sep|sept|oct|nov|dec"
)
_WEEKDAYS = "monday|tuesday|wednesday|thursday|friday|saturday|sunday"

_VALUE_PATTERNS: tuple[tuple[str, re.Pattern[str]], ...] = (
    # double quotes may hold apostrophes ("I'll be there"); single quotes may not
    ("quoted", re.compile(r"(?<![\w])\"([^\"]{1,200}?)\"|“([^”]{1,200}?)”|(?<![\w])[‘']([^‘’'\"]{1,200}?)[’'](?![\w])")),
    ("email", re.compile(r"[\w.+-]+@[\w-]+(?:\.[\w-]+)+")),
    ("url", re.compile(r"\bhttps?://\S+|\bwww\.\S+")),
    ("phone", re.compile(r"(?<![\w:])\+?\d[\d ()-]{5,}\d(?!\w)(?!:\d)")),
    ("time", re.compile(r"\b\d{1,2}(?::\d{2})?\s?(?:[ap]\.?m\.?)(?![\w])|\b\d{1,2}:\d{2}\b", re.I)),
    (
        "date",
        re.compile(
            rf"\b(?:(?:{_MONTHS})\.?\s+\d{{1,2}}(?:st|nd|rd|th)?(?:,?\s+\d{{4}})?"
            rf"|\d{{1,2}}(?:st|nd|rd|th)?\s+(?:of\s+)?(?:{_MONTHS})(?:,?\s+\d{{4}})?"
            rf"|\d{{4}}-\d{{2}}-\d{{2}}|\d{{1,2}}/\d{{1,2}}(?:/\d{{2,4}})?"
            rf"|(?:next\s+)?(?:{_WEEKDAYS})|today|tomorrow|tonight)\b",
            re.I,
        ),
    ),
    ("number", re.compile(r"(?<![\w.])\$?\d+(?:[.,]\d+)?%?(?![\w])")),
)
# words after which the rest of a clause is a free-text value ("saying see you soon")
_PHRASE_CUES = re.compile(
    r"\b(saying|that says|with (?:the )?(?:text|message|note|title|subject|body|content|name)"
    r"|titled|named|called|search for|look up|look for|find|type|write|note|reminder to|remind me to"
    r"|as)\s+(?!the\b|a\b|an\b|called\b|named\b|titled\b|saying\b|with\b)",
    re.I,
)
# cues after which the whole rest of the sentence is the message ("saying I'll be late, sorry")
_SAYING = re.compile(r"\b(saying|that says|and say|say|with the (?:text|message)"
                     r"|(?:tell|text|message|remind|ask)\s+[A-Z][\w ]{0,30}?\s+that)\s+(?!the\b|a\b|an\b)", re.I)
_CLAUSE_END = re.compile(r"[.,;!?]|\s(?:and then|then|and|in the|on the|at|from the|using|via)\s"
                         r"|\s(?:in|on|from|with|through|by)\s(?=[A-Z])", re.I)
_NAME = re.compile(r"\b[A-Z][\w'&.-]*(?:\s+(?:of\s+|de\s+|the\s+|&\s+)?[A-Z][\w'&.-]*)*")


@dataclass(frozen=True)
class Value:
    """One thing the intent wants entered or found: a name, a number, a quoted text…"""

    text: str
    kind: str  # quoted | email | url | phone | time | date | number | name | phrase
    cue: str  # the words right before it in the intent, e.g. "message saying"
    start: int = 0


@dataclass(frozen=True)
class Intent:
    text: str
    values: tuple[Value, ...]
    words: frozenset[str]  # content words, normalised
    app_names: tuple[str, ...]  # apps the intent may be naming ("in Maps", "open Calendar")
    wants_on: bool | None  # "turn on" / "enable" → True, "turn off" / "disable" → False
    long_press: bool  # the intent suggests a long press (delete, remove, pin…)


def _norm(s: str) -> str:
    return " ".join(s.split()).casefold()


def _stem(w: str) -> str:
    for suf in ("ing", "ies", "es", "ed", "s"):
        if len(w) > len(suf) + 2 and w.endswith(suf):
            return w[: -len(suf)] + ("y" if suf == "ies" else "")
    return w


def words_of(text: str) -> list[str]:
    return [_stem(w) for w in re.findall(r"[a-z0-9]+", text.casefold()) if w not in _STOP]


def parse_intent(text: str) -> Intent:
    """The values, content words, app names and switch direction of an intent."""
    taken: list[tuple[int, int]] = []
    values: list[Value] = []

    def free(a: int, b: int) -> bool:
        return all(b <= s or a >= e for s, e in taken)

    def cue_before(i: int) -> str:
        before = [w.casefold() for w in re.findall(r"[A-Za-z]+", text[:i])]
        if before and before[-1] in _RECIPIENT_VERBS:  # "Text David", "Email Bob": a recipient
            before.append("to")
        return " ".join(before[-3:])

    def add(kind: str, a: int, b: int, value: str) -> None:
        value = value.strip(" .,;:!?")
        if value and free(a, b):
            taken.append((a, b))
            values.append(Value(value, kind, cue_before(a), a))

    def patterns(kinds: tuple[str, ...]) -> None:
        for kind, pat in _VALUE_PATTERNS:
            if kind in kinds:
                for m in pat.finditer(text):
                    got = next(g for g in m.groups() if g is not None) if kind == "quoted" else m.group(0)
                    add(kind, m.start(), m.end(), got)

    # well-formed values first; then the free-text message, which owns the times and numbers
    # inside it ("… saying can we move lunch to 1pm?"); then the loose kinds
    patterns(("quoted", "email", "url", "phone"))
    # "Text David: Don't forget the tickets": after a colon comes the message
    m = re.search(r":\s+(?=\S)", text)
    if m and not re.match(r"\d", text[m.end():]) and re.search(
            r"\b(text|message|send|e-?mail|write|say|tell|reply|respond|note|jot|post|ask)\b", text[:m.start()], re.I):
        a = m.end()
        end = re.search(r"[;]|\s(?:and then|then)\s", text[a:])
        phrase = text[a: a + end.start()] if end else text[a:]
        if phrase.strip(" .") and free(a, a + len(phrase)) and not re.match(r"[\"“‘']", phrase):
            taken.append((a, a + len(phrase)))
            values.append(Value(phrase.strip().rstrip("."), "phrase", "saying", a))
    elif m and re.match(r"[A-Za-z]", text[m.end():]):  # "mode: walk", "class: XL": a label and its value
        word = re.match(r"[^,;.!?]+", text[m.end():])
        first = word.group(0).split()[0].casefold() if word else ""
        n_words = len(word.group(0).split()) if word else 0
        if word and n_words <= 5 and first not in _STOP and (first not in _VERBS or n_words == 1):
            add("name", m.end(), m.end() + len(word.group(0).rstrip()), word.group(0))
    for m in _SAYING.finditer(text):
        a = m.end()
        rest = text[a:]
        end = re.search(r"[;!?]|\.(?:\s|$)|\s(?:and then|then)\s", rest)
        phrase = rest[: end.start()] if end else rest
        if phrase.strip() and free(a, a + len(phrase)) and not re.match(r"[\"“‘']", phrase):
            add("phrase", a, a + len(phrase), phrase)
    patterns(("time", "date", "number"))
    # "2 x Desk lamp": an item with a quantity
    for m in re.finditer(r"\b\d+\s*x\s+([A-Za-z][\w'-]*(?:\s+[A-Za-z][\w'-]*)*?)(?=\s+(?:in|to|into|from|on|at|for)\b|[,.;]|$)", text):
        if free(m.start(1), m.end(1)):
            add("name", m.start(1), m.end(1), m.group(1))
    for m in _PHRASE_CUES.finditer(text):
        a = m.end()
        rest = text[a:]
        end = _CLAUSE_END.search(rest)
        phrase = rest[: end.start()] if end else rest
        if phrase.strip() and free(a, a + len(phrase)):
            add("phrase", a, a + len(phrase), phrase)
    for m in _NAME.finditer(text):
        a, b = m.start(), m.end()
        name = m.group(0)
        first = name.split()[0]
        if a == 0 or text[:a].rstrip().endswith((".", "!", "?")):
            if first.casefold() in _VERBS or first.casefold() in _STOP:
                rest = name[len(first):].strip()
                if not rest:
                    continue
                a, name = a + name.index(rest), rest
        lead = re.match(r"(?i)(the|a|an|my|your|our)\s+", name)
        if lead:  # "the Mystery novel" → "Mystery novel"
            a, name = a + lead.end(), name[lead.end():]
        if name.split() and name.split()[0].casefold() in _NOT_NAMES:  # "How do I…", "I'll go…"
            continue
        if name.casefold() in _STOP or name.casefold() in ("i",) or not free(a, b):
            continue
        if name.endswith(("'s", "’s")):  # "Priya's chat" → Priya
            name, b = name[:-2], b - 2
        else:
            # "to Work phone in About phone": a name runs on through lower-case words until a
            # small word ("in", "as", "and"), punctuation or the end
            more, n_more = "", 0
            for w in re.findall(r"\s+([\w'-]+)", text[b:]):
                if (w.casefold() in _STOP or w.casefold() in _VERBS or w.casefold() in _NAME_BREAK or w[0].isupper()
                        or not re.match(r"[a-z0-9]", w)):
                    break
                more += " " + w
                n_more += 1
            named_cue = re.search(r"\b(to|named|called|titled|as|subject|about)$", cue_before(a))
            if more and (named_cue or more.replace(" ", "").isdigit() or (n_more <= 2 and len(name.split()) == 1
                                                                         and not re.search(r"\d", more))):
                name, b = name + more, b + len(more)
        inner = [v for v in values if a <= v.start < b and v.kind == "number"]  # "Terminal 2"
        if inner:
            values[:] = [v for v in values if v not in inner]
            taken[:] = [(x, y) for x, y in taken if not any(x == v.start for v in inner)]
        add("name", a, b, name)
    apps: list[str] = []
    for m in re.finditer(r"\b(?:in|using|open|launch|via|go to|switch to|from|through)\s+(?:the\s+)?([A-Z][\w]*(?:\s+[A-Z][\w]*)?)(?:\s+app)?", text):
        apps.append(m.group(1))
    for m in re.finditer(r"\b(?:the\s+)?([A-Za-z]+)\s+app\b", text):
        apps.append(m.group(1))
    # "… in Maps": the app is where to go, not a value to enter
    app_set = {a.casefold() for a in apps}
    values = [v for v in values if not (v.kind == "name" and v.text.casefold() in app_set
                                        and re.search(r"\b(in|on|with|using|open|launch|start|via|the|from|through)$", v.cue))]
    values.sort(key=lambda v: v.start)
    low = text.casefold()
    wants_on: bool | None = None
    if re.search(r"\b(enable|activate|turn on|switch on)\b|\b(turn|switch|set|put|make|have)\b.{1,30}\bon\b", low):
        wants_on = True
    if re.search(r"\b(disable|deactivate|turn off|switch off)\b|\b(turn|switch|set|put|make|have)\b.{1,30}\boff\b", low):
        wants_on = False
    long_press = bool(re.search(r"\b(delete|remove|long[- ]press|pin|unpin|select multiple)\b", low))
    return Intent(
        text=text,
        values=tuple(values),
        words=frozenset(words_of(text)),
        app_names=tuple(dict.fromkeys(apps)),
        wants_on=wants_on,
        long_press=long_press,
    )


# =============================================================================
# Reading the screen
# =============================================================================

_LOADING = re.compile(r"\b(loading|please wait|connecting|processing|refreshing|syncing)\b", re.I)
_SUCCESS = re.compile(
    r"\b(sent|saved|added|created|booked|confirmed|scheduled|completed|done|success|successful|"
    r"successfully|placed|updated|deleted|removed|enabled|disabled|turned on|turned off|paid|"
    r"submitted|posted|shared|archived|reserved|purchased|ordered|thank you|all set|is set|"
    r"alarm set|reminder set|renamed|cancelled|canceled|installed|uninstalled|subscribed|"
    r"calling|copied|marked as read|stopped|muted|unmuted|forwarded)\b",
    re.I,
)
_ERROR = re.compile(
    r"\b(error|failed|failure|invalid|not found|unable to|can't|cannot|denied|went wrong|"
    r"incorrect|declined|unavailable|no results|try again)\b",
    re.I,
)
# confirmation word → the intent words it confirms (a confirmation not listed confirms anything)
_CONFIRMS: tuple[tuple[str, str], ...] = (
    (r"sent|forwarded", r"send|sent|text|message|e-?mail|reply|respond|forward|tell|share|recommend"),
    (r"saved", r"save|add|create|new|jot|write|note|store|keep|update|edit|change|set"),
    (r"added", r"add|put|save|create|new|include|invite"),
    (r"calling", r"call|ring|phone|dial"),
    (r"muted|unmuted", r"mute|unmute|silence|notification"),
    (r"booked|reserved|confirmed", r"book|reserve|ride|order|table"),
    (r"deleted|removed|cancell?ed|canceled", r"delete|remove|cancel|get rid|throw|discard|clear"),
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


_SUBMIT = re.compile(
    r"^(save|send|ok|done|confirm|submit|apply|create|add|book|post|search|go|next|continue|"
    r"set|finish|place order|pay|reserve|update|yes|allow|start|schedule)\b",
    re.I,
)
_LAUNCHER = re.compile(r"launcher|home", re.I)
# what any phone user knows about where things live: intent words → the usual app's name
_APP_WORDS: dict[str, tuple[str, str]] = {  # app → (strong words, weak words)
    "settings": (r"volume|ring(er|tone)?|wi-?fi|bluetooth|airplane|flight mode|dark (theme|mode)|font|text size|"
                 r"brightness|battery|do[- ]not[- ]disturb|dnd|location|vibrat\w*|device name|phone's name|"
                 r"screen timeout|force stop|app info", r"notifications|network|storage"),
    "messages": (r"text|sms|chat|conversation", r"messages?|send"),
    "mail": (r"e-?mail|mail|inbox|archive|reply|respond|forward|cc|subject", r"messages?|send"),
    "contacts": (r"contacts?|favou?rite|phone number|new number|address book", r"address"),
    "music": (r"songs?|playlists?|pause|listen|album|artist|track", r"play(ing)?"),
    "notes": (r"notes?|jot|write down", r"list"),
    "calendar": (r"calendar|events?|schedule|reschedule|meeting|appointment|invite", r"on \w+day"),
    "shop": (r"buy|cart|order|purchase|wishlist|coupon|checkout|check out|shop(ping)?", r"item"),
    "maps": (r"maps?|directions|route|ride|navigat\w*|bike|transit|place", r"drive|walk|home"),
}


def _app_hints(intent: str) -> dict[str, float]:
    """How strongly the intent points at each usual app (1.0 = the best match)."""
    counts = {app: 2 * len(re.findall(rf"\b({strong})\b", intent, re.I)) + len(re.findall(rf"\b({weak})\b", intent, re.I))
              for app, (strong, weak) in _APP_WORDS.items()}
    best = max(counts.values(), default=0)
    return {app: c / best for app, c in counts.items() if best and c}


@dataclass
class Screen:
    """An observation digested for the agents (labels resolved, indicators found)."""

    obs: Observation
    clickables: list[tuple[UIElement, str]]  # (element, label incl. the texts inside it)
    editables: list[UIElement]
    focused: UIElement | None
    scrollables: list[UIElement]
    text: str  # all visible text, one line per element
    text_norm: str
    loading: bool
    home: bool
    hash: str


def element_label(el: UIElement, elements: Sequence[UIElement]) -> str:
    """The element's own label, else the texts of the non-clickable elements inside it."""
    if el.label:
        return el.label
    l, t, r, b = el.bounds
    inner = [
        e.label
        for e in elements
        if e is not el and e.label and not e.clickable
        and l <= e.bounds[0] and t <= e.bounds[1] and e.bounds[2] <= r and e.bounds[3] <= b
    ]
    return " ".join(dict.fromkeys(inner))


def _inside(a: UIElement, b: UIElement) -> bool:
    """Whether ``a``'s box lies within ``b``'s."""
    return b.bounds[0] <= a.bounds[0] and b.bounds[1] <= a.bounds[1] and a.bounds[2] <= b.bounds[2] and a.bounds[3] <= b.bounds[3]


def field_label(el: UIElement) -> str:
    """What goes in an editable field: its description / id, else its (hint) text."""
    rid = el.resource_id.rsplit("/", 1)[-1].replace("_", " ")
    return el.content_desc or rid or el.text or "text field"


_KEYBOARD = re.compile(r"keyboard|inputmethod", re.I)
_SYSTEM_UI = "com.android.systemui"


def _is_key(el: UIElement) -> bool:
    """A soft-keyboard key: text is entered with ``type``, not key by key."""
    return bool(_KEYBOARD.search(el.package) or _KEYBOARD.search(el.class_name))


def _is_chrome(el: UIElement) -> bool:
    """Status bar and navigation bar (clock, battery, Back / Home): not the app's content.
    A toast is kept: it is often the only confirmation an app gives."""
    return el.package == _SYSTEM_UI and "toast" not in el.class_name.casefold()


def read_screen(obs: Observation) -> Screen:
    els = obs.elements
    content = [e for e in els if not _is_key(e) and not _is_chrome(e)]
    clickables: list[tuple[UIElement, str]] = []
    for el in content:
        if (el.clickable or el.editable) and el.enabled:
            clickables.append((el, element_label(el, els) if not el.editable else field_label(el)))
    editables = [e for e in content if e.editable and e.enabled]
    focused = next((e for e in editables if e.focused), None)
    text = "\n".join(e.label for e in content if e.label)
    return Screen(
        obs=obs,
        clickables=clickables,
        editables=editables,
        focused=focused,
        scrollables=[e for e in content if e.scrollable],
        text=text,
        text_norm=_norm(text),
        loading=bool(_LOADING.search(text)),
        home=bool(_LAUNCHER.search(obs.foreground_app or "")),
        hash=obs.ui_hash(),
    )


def _tap_point(el: UIElement, elements: Sequence[UIElement], want: str = "clickable") -> tuple[int, int] | None:
    """A point inside ``el`` that hits ``el`` itself (not a smaller clickable inside it)."""
    l, t, r, b = el.bounds
    if r - l < 1 or b - t < 1:
        return None
    cx, cy = el.center
    for fx, fy in ((0.5, 0.5), (0.15, 0.5), (0.85, 0.5), (0.5, 0.2), (0.5, 0.8), (0.1, 0.15), (0.9, 0.85)):
        x, y = int(l + (r - l) * fx), int(t + (b - t) * fy)
        x, y = min(max(x, l), r - 1), min(max(y, t), b - 1)
        if element_at(elements, x, y, want) is el:
            return (x, y)
    return None if element_at(elements, cx, cy, want) is not el else (cx, cy)


def _value_in(value: Value, text_norm: str) -> bool:
    v = _norm(value.text)
    if not v:
        return False
    if re.search(rf"(?<![\w]){re.escape(v)}(?![\w])" if len(v) <= 4 or value.kind == "number" else re.escape(v),
                 text_norm):
        return True
    if value.kind in ("phone", "number"):
        digits = re.sub(r"\D", "", v)
        return bool(digits) and digits in re.sub(r"\D", "", text_norm)
    return False


# =============================================================================
# The path: what the history says
# =============================================================================

def _step_target(step: Step) -> str:
    """The label a step acted on, from its description ("click 'Route'" → "Route")."""
    m = re.search(r"'(.*)'", step.description or "")
    if m:
        return m.group(1).split("' into '")[0] if step.action.action == "type" else m.group(1)
    a = step.action
    return a.text or a.button or ""


@dataclass(frozen=True)
class _Seen:
    """A screen digested for comparisons along the path (a pure function of the observation)."""

    hash: str
    lines: frozenset[str]  # every visible content label, normalised
    app: str = ""
    static: tuple[str, ...] = ()  # texts of elements that are not editable (content shown, not typed)
    fields: tuple[str, ...] = ()  # texts inside editable fields
    toasts: tuple[str, ...] = ()
    dialog: str = ""  # a dialog's title and message
    switches: tuple[tuple[str, bool], ...] = ()  # (label, checked) of on/off switches
    slots: tuple[tuple[str, str], ...] = ()  # (where, text) of non-editable texts, to see a value change
    buttons: tuple[tuple[str, str], ...] = ()  # (where, label) of clickables
    choices: tuple[tuple[str, bool], ...] = ()  # (label, checked) of options in a row of choices
    title: str = ""  # the top-most text of the page

    @property
    def shown(self) -> str:
        return "\n".join(self.static + self.fields + self.toasts)

    @property
    def static_text(self) -> str:
        return "\n".join(self.static + self.toasts)

    def similar(self, other: "_Seen") -> float:
        a, b = set(self.static), set(other.static)
        return len(a & b) / max(len(a | b), 1)


# a pure cache: the digest of a screen is a function of its UI tree alone
_SEEN_CACHE: "OrderedDict[str, _Seen]" = OrderedDict()


def _seen_of(obs: Observation) -> _Seen:
    """A screen digested (cached by UI hash, not by the observation: screenshots are big)."""
    h = obs.ui_hash()
    seen = _SEEN_CACHE.get(h)
    if seen is None:
        seen = _SEEN_CACHE[h] = _digest(obs, h)
        while len(_SEEN_CACHE) > 4096:
            _SEEN_CACHE.popitem(last=False)
    return seen


def _where(el: UIElement) -> str:
    l, t, r, b = el.bounds
    return f"{el.resource_id.rsplit('/', 1)[-1]}@{l // 24},{t // 24}"


def _digest(obs: Observation, h: str) -> _Seen:
    els = obs.elements
    content = [e for e in els if not _is_key(e) and not _is_chrome(e)]
    static, fields, toasts, dialog, slots, buttons = [], [], [], [], [], []
    for e in content:
        texts = [t for t in dict.fromkeys((e.text, e.content_desc)) if t]
        if "toast" in e.class_name.casefold():
            toasts += [_norm(t) for t in texts]
            continue
        if e.editable:
            if e.text:
                fields.append(_norm(e.text))
            continue
        static += [_norm(t) for t in texts]
        if e.resource_id.endswith(("alertTitle", "id/message")):
            dialog += [_norm(t) for t in texts]
        if e.text and not e.clickable:
            slots.append((_where(e), _norm(e.text)))
        if e.clickable:
            lab = element_label(e, els)
            if lab:
                buttons.append((_where(e), _norm(lab)))
    # on/off switches: checkable elements that are not one option of a row of choices (chips, tabs)
    checks = [e for e in content if e.checkable]
    switches: dict[str, bool] = {}
    choices: dict[str, bool] = {}
    for e in checks:
        lab = _norm(e.text or e.content_desc)
        if not lab:
            continue
        row = {_norm(o.text or o.content_desc) for o in checks if abs(o.bounds[1] - e.bounds[1]) < 40} - {""}
        if len(row) <= 1:
            switches[lab] = e.checked
        else:
            choices[lab] = e.checked or choices.get(lab, False)
    tops = sorted((e for e in content if e.text and not e.clickable and not e.editable), key=lambda e: (e.bounds[1], e.bounds[0]))
    return _Seen(
        hash=h,
        lines=frozenset(_norm(e.label) for e in content if e.label),
        app=obs.foreground_app or "",
        static=tuple(dict.fromkeys(static)),
        fields=tuple(fields),
        toasts=tuple(toasts),
        dialog="\n".join(dialog),
        switches=tuple(switches.items()),
        slots=tuple(slots),
        buttons=tuple(buttons),
        choices=tuple(choices.items()),
        title=_norm(tops[0].text) if tops else "",
    )


# =============================================================================
# Options: every action the screen affords, with its features
# =============================================================================


@dataclass
class Option:
    action: Action
    description: str
    target: str  # the text the option is about (a label, a value)
    features: dict[str, float]
    why: str = ""

    def vector(self) -> np.ndarray:
        return np.array([self.features.get(n, 0.0) for n in FEATURES], dtype=np.float32)


@dataclass
class _Context:
    intent: Intent
    screen: Screen
    history: Sequence[Step]
    path: list[_Seen | None]  # the screen before each step, where remembered
    embedder: Embedder

    # lazily filled
    _sims: dict[str, float] = field(default_factory=dict)

    def sims(self, texts: Iterable[str]) -> list[float]:
        texts = list(texts)
        missing = [t for t in dict.fromkeys(texts) if t not in self._sims]
        if missing:
            for t, s in zip(missing, self.embedder.similarity(self.intent.text, missing)):
                self._sims[t] = float(s)
        return [self._sims[t] for t in texts]

    # -- the path ----------------------------------------------------------------
    @property
    def last(self) -> Step | None:
        return self.history[-1] if self.history else None

    @property
    def path_screens(self) -> list[str | None]:
        return [p.hash if p else None for p in self.path]

    @property
    def parent(self) -> _Seen | None:
        return self.path[-1] if self.path else None

    def new_lines(self) -> list[str] | None:
        """Screen lines the last step made appear (None when the parent screen is unknown)."""
        if self.parent is None:
            return None
        return [x for x in self.screen.text.splitlines() if x and _norm(x) not in self.parent.lines]

    def last_led_nowhere(self) -> bool:
        return bool(self.history) and self.path_screens[-1] == self.screen.hash

    def loop_steps(self) -> list[Step]:
        """Steps taken earlier from a screen identical to the current one."""
        return [s for s, h in zip(self.history, self.path_screens) if h == self.screen.hash]

    def acted_on(self) -> dict[str, int]:
        """How many times the path acted on each target label."""
        out: dict[str, int] = {}
        for s in self.history:
            t = _norm(_step_target(s))
            if t:
                out[t] = out.get(t, 0) + 1
        return out

    def typed(self) -> list[str]:
        return [s.action.text or "" for s in self.history if s.action.action == "type"]


def _fmt(label: str, limit: int = 40) -> str:
    label = " ".join(label.split())
    return label if len(label) <= limit else label[: limit - 1] + "…"


def _describe(action: Action, target: str = "", field_name: str = "") -> str:
    a = action.action
    if a == "click":
        return f"click '{_fmt(target)}'" if target else action.describe()
    if a == "long_press":
        return f"long press '{_fmt(target)}'" if target else action.describe()
    if a == "type":
        return f"type '{action.text}' into '{_fmt(field_name)}'" if field_name else f"type '{action.text}'"
    if a == "swipe":
        direction = swipe_direction(action)
        scroll = {"up": "down", "down": "up", "left": "right", "right": "left"}[direction]
        on = f" on '{_fmt(target)}'" if target else ""
        return f"swipe {direction}{on} (scroll {scroll})"
    return action.describe()


def _swipe(el: UIElement, direction: str) -> Action:
    l, t, r, b = el.bounds
    cx, cy = el.center
    dx, dy = (r - l) * 0.3, (b - t) * 0.3
    a, z = {
        "up": ((cx, cy + dy), (cx, cy - dy)),
        "down": ((cx, cy - dy), (cx, cy + dy)),
        "left": ((cx + dx, cy), (cx - dx, cy)),
        "right": ((cx - dx, cy), (cx + dx, cy)),
    }[direction]
    return Action(action="swipe", coordinate=a, coordinate2=z)


def _overlap(target: str, intent_words: frozenset[str]) -> float:
    ws = words_of(target)
    if not ws:
        return 0.0
    return sum(w in intent_words for w in ws) / len(ws)


# the word right before a value says which field it belongs in ("to Alice" → the To field)
_CUE_FIELDS: dict[str, str] = {
    "to": "to recipient contact name destination where address",
    "from": "from origin start pickup",
    "saying": "message text body content compose",
    "says": "message text body content compose",
    "message": "message text body content",
    "text": "message text body content",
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
    "find": "search query find",
    "up": "search query find",
}
_KIND_FIELDS: dict[str, str] = {
    "email": r"mail",
    "phone": r"phone|number|mobile|tel",
    "time": r"time|hour|when|alarm",
    "date": r"date|day|when",
    "number": r"amount|number|qty|quantity|count|price|age|min|duration|how many|value",
    "url": r"url|link|address|web",
}


def _fit(value: Value, label: str, sim: float) -> float:
    """How well ``value`` fits a field labelled ``label`` (about 0..2)."""
    lab_words = set(re.findall(r"[a-z]+", label.casefold()))
    lab_words |= {_stem(w) for w in lab_words}
    fit = 0.5 * sim
    pattern = _KIND_FIELDS.get(value.kind)
    if pattern and re.search(pattern, label.casefold()):
        fit += 0.6
    cue = re.findall(r"[a-z]+", value.cue)
    if cue:
        last = cue[-1]
        if last in lab_words or set(_CUE_FIELDS.get(last, "").split()) & lab_words:
            fit += 0.7
        if set(cue[:-1]) & lab_words:
            fit += 0.15
    if value.kind in ("quoted", "phrase") and lab_words & {"message", "text", "note", "body", "title", "subject",
                                                           "search", "name", "content", "comment", "description"}:
        fit += 0.2
    if value.kind == "name" and lab_words & {"to", "name", "contact", "recipient", "search", "city", "place",
                                             "destination", "location", "where", "title"}:
        fit += 0.2
    return fit


def _name_part(v: Value, label: str) -> Value:
    """A person's first or last name for a first- / last-name field ("Lucas" of "Lucas Reed")."""
    parts = v.text.split()
    if v.kind != "name" or len(parts) < 2:
        return v
    if _FIRST_NAME.search(label):
        return Value(parts[0], "name", v.cue, v.start)
    if _LAST_NAME.search(label):
        return Value(" ".join(parts[1:]), "name", v.cue, v.start + len(parts[0]) + 1)
    return v


def _value_fits(ctx: _Context, el: UIElement) -> list[tuple[Value, float]]:
    """Intent values not yet in ``el`` or typed on this path, best fit first."""
    label = field_label(el)
    current = _norm(el.text) if el.text != el.content_desc else ""
    typed = {_norm(t) for t in ctx.typed()}
    values = [_name_part(v, label) for v in ctx.intent.values]
    values = [v for v in values if _norm(v.text) != current]
    if not values:
        return []
    cue_texts = [f"{v.cue} {v.text}" for v in values]
    sims = ctx.embedder.encode([label, *cue_texts])
    cos = sims[1:] @ sims[0]
    out = []
    for v, s in zip(values, cos):
        f = _fit(v, label, float(s))
        if _norm(v.text) in typed:
            f -= 0.8
        elif _value_in(v, ctx.screen.text_norm):
            f -= 0.3  # shown somewhere already (maybe entered in another field)
        out.append((v, f))
    out.sort(key=lambda p: -p[1])
    return out


def enumerate_options(ctx: _Context, judge_done: float) -> list[Option]:
    """Every action this screen affords, with features, in a stable order."""
    scr, intent = ctx.screen, ctx.intent
    els = scr.obs.elements
    opts: list[Option] = []
    acted = ctx.acted_on()
    loop_actions = [s.action for s in ctx.loop_steps()]
    last = ctx.last
    nowhere = ctx.last_led_nowhere()
    entered = [v for v in intent.values if _value_in(v, scr.text_norm) or _norm(v.text) in {_norm(t) for t in ctx.typed()}]
    frac_entered = len(entered) / len(intent.values) if intent.values else 0.0
    depth = len(ctx.history) / 10.0

    def path_features(action: Action, target: str) -> dict[str, float]:
        f: dict[str, float] = {"depth": depth, "home_screen": float(scr.home)}
        if target and _norm(target) in acted:
            f["visited"] = float(min(acted[_norm(target)], 3))
        if any(equivalent(action, a, els) for a in loop_actions):
            f["loop"] = 1.0
        if nowhere and last is not None and equivalent(action, last.action, els):
            f["nowhere"] = 1.0
        return f

    hints = _app_hints(intent.text) if scr.home else {}
    focused_fits = _value_fits(ctx, scr.focused) if scr.focused is not None else []
    pending = float(bool(focused_fits) and focused_fits[0][1] >= 0.6 and not _norm(scr.focused.text))

    # -- clicks (and focusing fields) -------------------------------------------------
    seen_points: list[Action] = []
    click_items: list[tuple[Action, UIElement, str]] = []
    for el, label in scr.clickables:
        want = "clickable" if el.clickable else "editable"
        p = _tap_point(el, els, want)
        if p is None or not (0 <= p[0] < scr.obs.width and 0 <= p[1] < scr.obs.height):
            continue
        a = Action(action="click", coordinate=p)
        if any(equivalent(a, b, els) for b in seen_points):
            continue
        seen_points.append(a)
        click_items.append((a, el, label))
    labels = [lab or "unlabeled" for _, _, lab in click_items]
    sims = ctx.sims(labels) if labels else []
    best_sim = max(sims, default=0.0)
    for (a, el, label), s in zip(click_items, sims):
        f = path_features(a, label)
        f.update(is_click=1.0, sim=s if label else 0.0, sim_gap=(s - best_sim) if label else -1.0,
                 overlap=_overlap(label, intent.words), pending=0.0 if el.focused else pending)
        full = _norm(" ".join([label, element_label(el, els) if el.clickable else el.text]))
        if any(_value_in(v, full) for v in intent.values):
            f["value"] = 1.0
        if scr.home and label:
            named = any(_norm(a) == _norm(label) for a in intent.app_names)
            f["app_hint"] = 1.5 if named else hints.get(_norm(label), 0.0)
        if re.match(r"clear\b", label, re.I):
            host = next((e for e in scr.editables if _inside(el, e)), None)
            if host is not None and _norm(host.text) and not any(_norm(v.text) == _norm(host.text) for v in intent.values):
                f["clear"] = 1.0 if host.focused else 0.5
        if re.match(r"(sponsored|ad|advertisement)\b", el.content_desc or el.text, re.I):
            f["sponsored"] = 1.0
        if el.editable:
            fits = _value_fits(ctx, el)
            f["field_fit"] = max(fits[0][1], 0.0) if fits else 0.0
            if _norm(el.text) and any(_norm(v.text) == _norm(el.text) for v in intent.values):
                f["field_done"] = 1.0
            if el.focused:
                f["nowhere"] = max(f.get("nowhere", 0.0), 0.5)  # already focused
        if _SUBMIT.search(label or "") and intent.values:
            f["submit"] = frac_entered
        if el.checkable and intent.wants_on is not None and (s > 0.4 or f["overlap"] > 0.5):
            if el.checked != intent.wants_on:
                f["toggle"] = 1.0
            else:
                f["toggle_ok"] = 1.0
        opts.append(Option(a, _describe(a, label), label, f))
        if el.long_clickable:
            lp = Action(action="long_press", coordinate=a.coordinate, time=1.0)
            g = dict(f, is_click=0.0, is_long_press=1.0, long_press_cue=float(intent.long_press and not scr.home),
                     app_hint=0.0)
            g.pop("nowhere", None)
            opts.append(Option(lp, _describe(lp, label), label, g))
    for el in els:  # long-clickable elements that are not clickable
        if el.long_clickable and not el.clickable:
            p = _tap_point(el, els, "long_clickable")
            if p is None:
                continue
            label = element_label(el, els)
            lp = Action(action="long_press", coordinate=p, time=1.0)
            s = ctx.sims([label or "unlabeled"])[0]
            f = path_features(lp, label)
            f.update(is_long_press=1.0, sim=s, sim_gap=s - best_sim, overlap=_overlap(label, intent.words),
                     long_press_cue=float(intent.long_press))
            opts.append(Option(lp, _describe(lp, label), label, f))

    # -- typing into the focused field -----------------------------------------------
    if scr.focused is not None:
        fl = field_label(scr.focused)
        for v, fit in focused_fits[:4]:
            a = Action(action="type", text=v.text)
            f = path_features(a, v.text)
            f.pop("visited", None)
            f.update(is_type=1.0, field_fit=fit)
            opts.append(Option(a, _describe(a, field_name=fl), v.text, f, why=f"the intent's {v.kind} {v.text!r} fits '{fl}'"))
        if _norm(scr.focused.text):
            a = Action(action="system_button", button="Enter")
            f = path_features(a, "Enter")
            filled = any(_norm(v.text) == _norm(scr.focused.text) for v in intent.values)
            f.update(is_enter=1.0, filled=float(filled))
            opts.append(Option(a, "press Enter", "Enter", f))

    # -- scrolling ----------------------------------------------------------------------
    wanted = [v for v in intent.values if not _value_in(v, scr.text_norm)]
    unseen = (len(wanted) / len(intent.values)) if intent.values else 0.0
    unseen = max(unseen, 1.0 - max(best_sim, 0.0) * 1.6)
    for el in scr.scrollables:
        l, t, r, b = el.bounds
        dirs = ("up", "down") if (b - t) >= (r - l) * 0.5 else ("left", "right")
        label = element_label(el, els) if el.label else (el.resource_id.rsplit("/", 1)[-1] or "list")
        for d in dirs:
            a = _swipe(el, d)
            f = path_features(a, "")
            same = sum(1 for s in ctx.history if s.action.action == "swipe" and swipe_direction(s.action) == d)
            f.update(is_scroll=1.0, unseen=max(0.0, unseen) * (1.0 if d in ("up", "left") else 0.5),
                     scrolled=float(same))
            opts.append(Option(a, _describe(a, _fmt(label, 20)), "", f))

    # -- system buttons, wait, open, terminate ------------------------------------------
    lost = 1.0 - max(best_sim, 0.0)
    if not scr.home:
        a = Action(action="system_button", button="Back")
        f = path_features(a, "Back")
        f.pop("visited", None)
        f.update(is_back=1.0, lost=lost)
        opts.append(Option(a, "press Back", "Back", f))
        a = Action(action="system_button", button="Home")
        f = path_features(a, "Home")
        f.pop("visited", None)
        f.update(is_home=1.0, lost=lost)
        opts.append(Option(a, "press Home", "Home", f))
    a = Action(action="wait", time=2.0)
    f = path_features(a, "")
    f.update(is_wait=1.0, loading=float(scr.loading))
    opts.append(Option(a, "wait 2 s", "", f))
    icon_labels = _norm(" | ".join(lab for _, lab in scr.clickables))
    for app in intent.app_names:
        a = Action(action="open", text=app)
        f = path_features(a, app)
        f.update(is_open=1.0, app_named=float(scr.home and _norm(app) not in icon_labels) * (1.0 if not ctx.history else 0.6))
        opts.append(Option(a, f"open app {app}", app, f))
    a = Action(action="terminate", status="success")
    opts.append(Option(a, "terminate: success", "", {"is_done": 1.0, "done": judge_done, "depth": depth}))
    a = Action(action="terminate", status="failure")
    opts.append(Option(a, "terminate: failure", "", {"is_give_up": 1.0, "depth": depth}))
    return opts


def _option_for_action(action: Action, ctx: _Context, options: Sequence[Option]) -> Option:
    """The enumerated option equivalent to ``action``, else one built for it (a dead tap, odd text…)."""
    els = ctx.screen.obs.elements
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
    return Option(action, _describe(action, target), target, f)


# =============================================================================
# The judge's reading of a screen (shared by the agents)
# =============================================================================


@dataclass(frozen=True)
class _Assessment:
    status: str  # success | failure | intermediate
    done: float  # confidence the intent is achieved (0..1)
    coverage: float
    rationale: str
    features: dict[str, float]


def _assess(ctx: _Context) -> _Assessment:
    intent, screen, history, embedder = ctx.intent, ctx.screen, ctx.history, ctx.embedder
    text_norm = screen.text_norm
    typed = ctx.typed()
    vals = intent.values
    present = [v for v in vals if _value_in(v, text_norm)]
    typed_norm = {_norm(t) for t in typed}
    entered = [v for v in vals if _value_in(v, text_norm) or _norm(v.text) in typed_norm]
    intent_norm = _norm(intent.text)
    wrong = [t for t in typed if _norm(t) and _norm(t) not in intent_norm]
    labels = [line for line in screen.text.splitlines() if line]
    if labels:
        sims = embedder.similarity(intent.text, labels + [screen.text[:2000]])
        relevance, screen_sim = float(np.max(sims[:-1])), float(sims[-1])
    else:
        relevance = screen_sim = 0.0
    if vals:
        coverage = len(entered) / len(vals)
        shown = len(present) / len(vals)
    else:
        ws = set(words_of(screen.text))
        coverage = shown = (len(intent.words & ws) / len(intent.words)) if intent.words else 0.0
    progress = 0.0
    if history:
        descs = " ; ".join(s.description for s in history if s.description)
        if descs:
            progress = float(embedder.similarity(intent.text, [descs])[0])

    # what the last step made appear: new lines (when the parent screen is remembered) and toasts
    # (a whole new page is mostly "new": only its toasts and dialog titles count then)
    notes = [e.label for e in screen.obs.elements if e.label and (
        "toast" in e.class_name.casefold() or e.resource_id.endswith(("alertTitle", "id/message")))]
    new = ctx.new_lines()
    lines = [x for x in screen.text.splitlines() if x]
    if new is None:  # parent unknown: only toasts and dialogs
        changed: list[str] = []
    else:
        changed = new if len(new) <= max(3, len(lines) // 4) else []
    fresh = "\n".join(x for x in dict.fromkeys(changed + notes)
                      if not re.search(r"\?|\b(will|would|can|may|if)\b", x, re.I))
    error_cue = _ERROR.search(fresh)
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

    # "Open Music" / "Go to the Music app" / "I want to use Mail, open it": done when that app is in front
    opened = ""
    if history and not screen.home and re.search(r"\b(open|launch|go to|switch to|use|start)\b", intent.text, re.I):
        app = _norm(screen.obs.foreground_app.rsplit(".", 1)[-1])
        rest = set(intent.words) - {"want", "open", "use", "launch", "go", "switch", "start", "please", "app", "it", "i"}
        names = [n for n in intent.app_names + tuple(v.text for v in intent.values) if _norm(n).replace(" ", "") == app]
        if names and rest <= set(words_of(names[0])):
            opened = names[0]
    m = re.fullmatch(r"\W*(?:please\s+)?(?:open|launch|start|go to|switch to|show)\s+(?:the\s+|my\s+)?"
                     r"([\w+ -]+?)(?:\s+app)?\W*", intent.text, re.I)
    if m and history and not screen.home:
        name = _norm(m.group(1))
        app = _norm(screen.obs.foreground_app.rsplit(".", 1)[-1])
        if name == app or name.replace(" ", "") == app:
            opened = m.group(1)

    status, done, why = "intermediate", 0.0, "the screen does not show the intent achieved yet"
    judged = _judge_outcome(ctx)
    if judged is not None:
        status, done, why = judged
    elif opened:
        status, done, why = "success", 0.9, f"the intent asks to open {opened}, and {opened} is on screen"
    elif history and error_cue and not screen.editables and not screen.clickables:
        status, done, why = "failure", 0.0, f"the screen shows an error ({error_cue.group(0)!r}) and offers nothing to do"
    return _Assessment(status, done, coverage, why, feats)


def _progress_features(ctx: _Context) -> dict[str, float]:
    """Process-model features that compare the screen with the one the last step was taken on."""
    out: dict[str, float] = {}
    intent, scr = ctx.intent, ctx.screen
    app = _norm((scr.obs.foreground_app or "").rsplit(".", 1)[-1])
    hints = _app_hints(intent.text)
    named = {_norm(a).replace(" ", "") for a in intent.app_names}
    if not scr.home and app:
        if app in named or hints.get(app, 0.0) >= 0.99:
            out["right_app"] = 1.0
        elif (hints or named) and app not in named and hints.get(app, 0.0) < 0.5:
            out["wrong_app"] = 1.0
    parent = ctx.path[-1] if ctx.path else None
    if parent is not None and intent.values:
        now = _seen_of(scr.obs).shown
        was = parent.shown
        new = [v for v in intent.values if _in_text(v, now) and not _in_text(v, was)]
        out["advance"] = len(new) / len(intent.values)
    missing = [v for v in intent.values if not _in_text(v, _seen_of(scr.obs).shown)]
    if missing and scr.editables:
        fields = [scr.focused] if scr.focused is not None else scr.editables[:3]
        best = max((f for el in fields for _, f in _value_fits(ctx, el)[:1]), default=0.0)
        out["entry"] = float(min(max(best - 0.4, 0.0), 1.0))
    last = ctx.history[-1] if ctx.history else None
    obs = getattr(last, "observation", None) if last is not None else None
    if last is not None and obs is not None and last.action.action in ("click", "long_press") and last.action.coordinate:
        el = element_at(obs.elements, *last.action.coordinate, want="clickable")
        if el is not None and re.match(r"(sponsored|ad|advertisement)\b", el.content_desc or el.text, re.I):
            out["ad"] = 1.0
    return out


# =============================================================================
# The outcome model: has the path made the intent's effect appear?
# =============================================================================

# state / confirmation words a result screen shows, and the intent words each one confirms
_RESULT_CUES: tuple[tuple[str, str], ...] = (
    (r"now playing|playing", r"\bplay\b|\blisten|\bput on\b|\bhear\b"),
    (r"navigating|navigation started|head (?:north|south|east|west)", r"navigat|direction|route|take me|\bgo\b|\bget to\b|\bstart\b"),
    (r"thank you|order (?:#?\s?\d+ )?placed|order confirmed|payment (?:complete|successful)",
     r"\bbuy|order|purchase|\bpay|check ?out|get me"),
    (r"liked", r"\blike"),
    (r"pinned", r"\bpin\b"),
    (r"driver (?:is )?on the way|ride (?:booked|confirmed)|your ride", r"\bbook|\bride\b|\bcar\b|\btaxi|\bcab\b"),
    (r"cancell?ed|canceled", r"cancel"),
)
_SYNONYMS = {"stop": "pause", "pause": "stop", "favourite": "favorite", "favorite": "favourite", "remove": "delete",
             "delete": "remove", "silence": "mute", "save": "bookmark"}
_NEGATED_PLAY = re.compile(r"\b(stop|pause|end|quit|cancel)\b", re.I)
_DELETE_INTENT = re.compile(r"\b(delete|remove|get rid|throw (?:away|out)|trash|discard|erase|cancel|clear)\b", re.I)
_DELETE_CONTROL = re.compile(r"^(delete|remove|discard|trash|erase|clear|yes|ok|confirm|cancel \w+)", re.I)
_UPDATE_INTENT = re.compile(r"\b(update|edit|change|modify|reschedule|rename|move|correct|new (?:number|address|email))\b", re.I)
_NOT_DONE_ERROR = re.compile(r"\b(error|failed|failure|invalid|unable to|can't|cannot|went wrong|declined|try again)\b", re.I)
# intents that ask a switch to go off without saying "off"
_WANTS_OFF = re.compile(r"\b(stop|block|silence|mute)\b.*\bnotif|\bno more\b|\bdon'?t\b.*\bnotif|\bunmark\b|\bunfavou?rite\b", re.I)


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
    return a.action == "click" and bool(re.search(r"navigate up|^back$", _step_target(step), re.I))


def _in_text(v: Value, text: str) -> bool:
    return _value_in(v, _norm(text))


def _name_in(v: Value, text: str, path_text: str) -> bool:
    """A value on screen; a person's name also by its first name ("Carmen" for Carmen Diaz) when
    the full name showed earlier on the path."""
    if _in_text(v, text):
        return True
    parts = v.text.split()
    if v.kind == "name" and len(parts) >= 2 and len(parts[0]) >= 3 and _value_in(v, _norm(path_text)):
        return bool(re.search(rf"(?<![\w]){re.escape(_norm(parts[0]))}(?![\w])", _norm(text)))
    return False


@dataclass
class _Effect:
    kind: str
    why: str
    done: float = 1.0


def _path_facts(ctx: _Context) -> dict:
    """What the path's own screens tell (pure: from the steps' observations)."""
    pages = [p for p in ctx.path if p is not None]
    now = _seen_of(ctx.screen.obs)
    parent = ctx.path[-1] if ctx.path else None
    root = ctx.path[0] if ctx.path else None
    # the forward chain: the screens since the path last navigated away (Back, Home, open…)
    chain: list[_Seen] = []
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


def _values_accounted(ctx: _Context, facts: dict, vals: Sequence[Value], *, chain_ok: bool) -> tuple[bool, list[Value]]:
    """Whether each value shows on the result screen, or was what the path settled on before it:
    in a form's field or a dialog on the screen the submit happened on, or — along the forward
    chain — the page's own title or the very item the path tapped.  A list that merely shows the
    value among others does not count (the path may have picked another item)."""
    now = facts["now"]
    path_text = "\n".join(x for p in facts["pages"] for x in p.static + p.fields)
    chosen: list[str] = []  # what the path committed to on each screen of the chain
    hist = list(ctx.history)
    n_chain = len(facts["chain"]) if chain_ok else 1
    for step, page in list(zip(hist, ctx.path))[-n_chain:]:
        if page is None:
            continue
        chosen += list(page.fields) + [page.dialog, page.title]
        if step.action.action in ("click", "long_press", "type"):
            chosen.append(_norm(_step_target(step)))
    chosen_text = "\n".join(x for x in chosen if x)
    missing = []
    for v in vals:
        if _name_in(v, now.shown, path_text) or _name_in(v, chosen_text, path_text):
            continue
        missing.append(v)
    return not missing, missing


def _effects(ctx: _Context, facts: dict) -> list[_Effect]:
    """Every sign on this screen that the path just achieved (part of) the intent."""
    intent, history = ctx.intent, ctx.history
    now, parent, root = facts["now"], facts["parent"], facts["root"]
    if not history:
        return []
    out: list[_Effect] = []
    last = history[-1]
    last_target = _step_target(last)
    asked = intent.text
    for v in intent.values:  # "Call me when you land" is the message, not a request to call
        if v.kind in ("quoted", "phrase"):
            asked = asked.replace(v.text, " ")
    before = set(parent.static) | set(parent.toasts) if parent is not None else set()
    at_root = set(root.static) | set(root.toasts) if root is not None else set()

    # 1. a confirmation / result text that the last step made appear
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
            bare = bare.replace(_norm(v.text), " ")
        m = next((m for m in _SUCCESS.finditer(bare) if _confirms(m.group(0), asked)), None)
        cue = m.group(0) if m else ""
        if not m:
            for pat, wanted in _RESULT_CUES:
                mm = re.search(rf"\b({pat})\b", bare)
                if mm and re.search(wanted, asked, re.I):
                    if pat.startswith("now playing") and _NEGATED_PLAY.search(asked):
                        continue
                    cue = mm.group(0)
                    break
        if cue and not _NOT_DONE_ERROR.search(x):
            out.append(_Effect("confirmed", f"the screen now shows {x!r}"))
            break

    # 2. a switch the intent names, flipped along the path into the asked state
    want = _wanted_state(intent)
    for lab, checked in now.switches:
        if _overlap(lab, intent.words) <= 0:
            continue
        target = want if want is not None else True
        if checked != target:
            continue
        was = [dict(p.switches).get(lab) for p in facts["pages"] if p.app == now.app]
        if any(w is not None and w != checked for w in was):
            out.append(_Effect("switched", f"the switch {lab!r} is now {'on' if checked else 'off'}", 0.95))
            break

    # 3. a value shown on the page changed into the intent's value (a setting picked, a stepper moved)
    if last.action.action == "click" and intent.values:
        submit_left = any(_SUBMIT.search(lab) for _, lab in now.buttons)
        same = [p for p in facts["pages"] if p.app == now.app and p.similar(now) >= 0.5]
        if same and not submit_left and not now.fields:
            ref = dict(same[-1].slots)
            for where, text in now.slots:
                old = ref.get(where)
                if old is None or old == text:
                    continue
                new_vals = [v for v in intent.values if _in_text(v, text) and not _in_text(v, old)]
                # the setting that changed must be the one the intent names ("Ring volume", not "Media volume")
                y = int(where.rsplit(",", 1)[-1])
                above = sorted(((y - int(w.rsplit(",", 1)[-1]), t) for w, t in now.slots + now.buttons
                                if 0 <= y - int(w.rsplit(",", 1)[-1]) <= 8 and (w, t) != (where, text)),
                               key=lambda p: p[0])
                own = text
                for v in new_vals:
                    own = own.replace(_norm(v.text), " ")
                named = _overlap(own, intent.words) > 0 or (above and _overlap(above[0][1], intent.words) > 0)
                if new_vals and named and all(_in_text(v, now.shown) for v in intent.values):
                    out.append(_Effect("changed", f"{old!r} became {text!r}", 0.9))
                    break

    # 4. the control the intent names was used and flipped (Like → Liked, Pin → Unpin, Pause → Play)
    tw = words_of(last_target)
    iws = set(intent.words) | {_SYNONYMS[w] for w in intent.words if w in _SYNONYMS}
    if last.action.action == "click" and parent is not None and tw and parent.similar(now) >= 0.5 and \
            all(any(w == iw or (len(w) >= 4 and (iw.startswith(w) or w.startswith(iw))) for iw in iws) for w in tw):
        was = dict(parent.buttons)
        tgt = _norm(last_target)
        spots = [w for w, lab in was.items() if lab == tgt]
        for where in spots:
            lab = dict(now.buttons).get(where)
            if lab is not None and lab != tgt:
                out.append(_Effect("flipped", f"'{last_target}' became {lab!r}", 0.9))
                break

    # 5. something the intent asks to delete is gone from the page it was on
    if _DELETE_INTENT.search(asked) and not now.dialog:
        steps = list(history[-2:])
        if any(s.action.action == "click" and _DELETE_CONTROL.search(_step_target(s)) for s in steps):
            objs = [v for v in intent.values if v.kind in ("name", "quoted", "phrase", "number")]
            gone = []
            for v in objs:
                if _in_text(v, now.shown):
                    continue
                in_dialog = parent is not None and _in_text(v, parent.dialog)
                on_page = any(_in_text(v, p.shown) and p.similar(now) >= 0.35 for p in facts["pages"]
                              if p.app == now.app and not p.dialog)
                if in_dialog or on_page:
                    gone.append(v)
            rest = [v for v in intent.values if v not in gone and not _in_text(v, now.shown)]
            if gone and not rest:
                out.append(_Effect("deleted", f"{gone[0].text!r} is gone after '{_step_target(steps[-1])}'", 0.95))

    # 6. what was in a field is now shown as content after a submit (a message sent, a note saved)
    submitted = (last.action.action == "click" and bool(_SUBMIT.search(last_target))) or \
        (last.action.action == "system_button" and last.action.button == "Enter") or last.action.action == "key"
    if submitted and parent is not None and parent.fields and not now.fields:
        earlier = {x for p in facts["pages"] if p.app == now.app for x in p.static}
        for f in parent.fields:
            if len(f) >= 3 and f in now.static and f not in earlier:
                out.append(_Effect("delivered", f"{f!r} now shows on the page"))
                break
    return out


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
        (r"title|subject|name|label", "name quoted phrase number date"),
    ))
_FIRST_NAME = re.compile(r"\b(first|given)\s*name\b", re.I)
_LAST_NAME = re.compile(r"\b(last|family|sur)\s*name\b", re.I)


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


def _entries(ctx: _Context) -> list[tuple[str, str]]:
    """(field label, the field's content after typing) for every type step of the path."""
    out = []
    for step in ctx.history:
        obs = step.observation
        if step.action.action != "type" or obs is None:
            continue
        el = next((e for e in obs.elements if e.editable and e.focused), None)
        if el is None:
            continue
        before = el.text if el.text != el.content_desc else ""
        out.append((field_label(el), before + (step.action.text or "")))
    return out


def _form_misfit(ctx: _Context, seen_text: str) -> str:
    """Why the path's typing cannot be what the intent asks for ("" when it can): a field's
    content that is no intent value (two values run together), a value in a field that does
    not take its kind (a subject in To, a time in Location), a whole name in a first- or
    last-name field, a recipient typed into the message, one value in two fields."""
    vals = ctx.intent.values
    has_message = any(v.kind in ("quoted", "phrase") for v in vals)
    placed: dict[str, str] = {}
    for label, content in _entries(ctx):
        c = _norm(content)
        if not c:
            continue
        role, takes = _field_takes(label)
        v = next((v for v in vals if _norm(v.text) == c), None)
        part = v is None and next((v for v in vals if re.search(rf"(?<![\w]){re.escape(c)}(?![\w])", _norm(v.text))), None)
        if v is None and part:
            v = part
        if v is None:
            if len(c) >= 3 and c in seen_text:  # copied from a screen on the path
                kind = _kind_of(content)
            else:
                if role == "search" and any(w in ctx.intent.words for w in words_of(c)):
                    continue
                return f"the field '{label}' holds {content!r}, which is not one of the intent's values"
        else:
            kind = v.kind
        if role == "search":
            continue
        if takes is not None and kind not in takes:
            return f"the field '{label}' got {content!r}, a {kind} it does not take"
        if v is not None and v.kind == "name" and len(v.text.split()) >= 2 and not part and (
                _FIRST_NAME.search(label) or _LAST_NAME.search(label)):
            return f"the whole name {v.text!r} went into '{label}'"
        if role == "free" and has_message and v is not None and v.kind in ("name", "email", "phone") and \
                not any(_norm(v.text) in _norm(u.text) for u in vals if u.kind in ("quoted", "phrase")):
            return f"{v.text!r} went into the message field '{label}' instead of the message"
        if v is not None and not part:
            key = _norm(v.text)
            if placed.get(key, label) != label:
                return f"{v.text!r} went into both '{placed[key]}' and '{label}'"
            placed[key] = label
    return ""


def _judge_outcome(ctx: _Context) -> tuple[str, float, str] | None:
    """(status, done, why) when the path's screens show the intent achieved or ruined; else None."""
    if not ctx.history:
        return None
    facts = _path_facts(ctx)
    now = facts["now"]
    effects = _effects(ctx, facts)
    if not effects:
        return None
    if now.fields and not any(e.kind in ("switched", "delivered") for e in effects):
        return None  # a form still being filled in
    eff = effects[0]
    # what the path typed that is neither in the intent nor copied from a screen on the path
    intent_norm = _norm(ctx.intent.text)
    seen_text = _norm("\n".join(x for p in facts["pages"] for x in p.static))
    wrong = [t for t in ctx.typed() if _norm(t) and _norm(t) not in intent_norm and _norm(t) not in seen_text]
    if wrong:
        return "failure", 0.0, f"the path typed {wrong[0]!r}, which the intent does not ask for, and {eff.why}"
    misfit = _form_misfit(ctx, seen_text)
    if misfit:
        return "failure", 0.0, f"{misfit}, although {eff.why}"
    vals = ctx.intent.values
    # "update the contact", "reschedule the event": the thing to change exists already; typing its
    # name means a new one was made instead
    if _UPDATE_INTENT.search(ctx.intent.text):
        typed = {_norm(t) for t in ctx.typed()}
        if any(v.kind == "name" and _norm(v.text) in typed and not re.search(r"\b(to|as|named|called|titled)$", v.cue)
               for v in vals):
            return None
    if eff.kind == "deleted":
        return "success", eff.done, f"{eff.why}"
    parent = facts["parent"]
    chain_ok = parent is None or not parent.fields
    ok, missing = _values_accounted(ctx, facts, vals, chain_ok=chain_ok)
    if not ok:
        return None
    # a choice the intent names (walk, XL, transit) must be the one selected when it was submitted
    for p in [now] + facts["chain"]:
        named = [(lab, on) for lab, on in p.choices if set(words_of(lab)) and set(words_of(lab)) <= ctx.intent.words]
        if p.choices:
            if any(not on for _, on in named):
                return None
            break
    return "success", eff.done, f"{eff.why}, and the intent's values are accounted for"


# =============================================================================
# The agents
# =============================================================================


def _stable_seed(*parts: object) -> int:
    h = hashlib.sha256("\x1f".join(map(str, parts)).encode()).digest()
    return int.from_bytes(h[:8], "big")


class _OfflineBase:
    def __init__(self, embedder: Embedder | None = None):
        self._embedder = embedder

    @property
    def embedder(self) -> Embedder:
        if self._embedder is None:
            self._embedder = get_embedder()
        return self._embedder

    def _context(self, intent: str, obs: Observation, history: Sequence[Step]) -> _Context:
        screen = read_screen(obs)
        return _Context(
            intent=parse_intent(intent),
            screen=screen,
            history=list(history),
            path=[_seen_of(s.observation) if s.observation is not None else None for s in history],
            embedder=self.embedder,
        )

    def _scored(self, ctx: _Context, scorer: Scorer) -> tuple[list[Option], np.ndarray, _Assessment]:
        judged = _assess(ctx)
        options = enumerate_options(ctx, judged.done)
        scores = scorer(np.stack([o.vector() for o in options])) if options else np.zeros(0)
        return options, np.asarray(scores, dtype=np.float64), judged


Policy = Literal["scored", "random"]


class OfflineInferAgent(_OfflineBase):
    """Propose the best action (by :data:`WEIGHTS`) not equivalent to any earlier candidate.

    ``policy="random"`` makes the vanilla-MCTS expansion policy instead: uniform over the
    screen's plain actions (click a clickable, swipe a list, type an intent value into the
    focused field, Back).  ``temperature > 0`` samples the scored policy instead of taking
    its maximum (diversity across several offline InferAgents with different seeds).
    """

    def __init__(
        self,
        seed: int = 0,
        *,
        policy: Policy = "scored",
        temperature: float = 0.0,
        scorer: Scorer | None = None,
        name: str | None = None,
        embedder: Embedder | None = None,
    ):
        if policy not in ("scored", "random"):
            raise ValueError(f"policy must be 'scored' or 'random', not {policy!r}")
        if temperature < 0 or not math.isfinite(temperature):
            raise ValueError("temperature must be a finite number >= 0")
        super().__init__(embedder)
        self.seed = seed
        self.policy = policy
        self.temperature = temperature
        self.scorer: Scorer = scorer if scorer is not None else LinearScorer()
        self.name = name or ("offline-random" if policy == "random" else "offline-infer")

    def propose(
        self,
        intent: str,
        observation: Observation,
        history: Sequence[Step],
        previous: Sequence[Candidate],
    ) -> Candidate:
        t0 = time.perf_counter()
        ctx = self._context(intent, observation, history)
        rng = random.Random(_stable_seed(self.seed, self.policy, intent, ctx.screen.hash,
                                         *(format_action(s.action) for s in history), len(previous)))
        els = observation.elements
        taken = [c.action for c in previous if c.action is not None]
        if self.policy == "random":
            options = [o for o in _plain_options(ctx, rng) if not any(equivalent(o.action, p, els) for p in taken)]
            pick = rng.choice(options) if options else None
            thought = "I pick one of the screen's actions at random." if pick else ""
        else:
            options, scores, _ = self._scored(ctx, self.scorer)
            keep = [i for i, o in enumerate(options) if not any(equivalent(o.action, p, els) for p in taken)]
            pick = None
            if keep:
                s = scores[keep]
                if self.temperature > 0:
                    z = (s - s.max()) / self.temperature
                    w = np.exp(z)
                    i = keep[_weighted_index(rng, w / w.sum())]
                else:
                    # ties: a seeded, stable jitter far below any real difference
                    jitter = np.array([rng.random() for _ in keep]) * 1e-9
                    i = keep[int(np.argmax(s + jitter))]
                pick = options[i]
                thought = _thought(pick, ctx)
        latency = time.perf_counter() - t0
        usage = Usage(calls=1, latency_s=latency)
        if pick is None:
            return Candidate(
                raw="Thought: every action I can see on this screen has been proposed already.",
                action=None,
                backend=self.name,
                error="no action left that is not equivalent to an earlier candidate",
                usage=usage,
            )
        raw = f"Thought: {thought}\n{format_action(pick.action)}"
        return Candidate(raw=raw, action=pick.action, backend=self.name, description=pick.description,
                         thought=thought, usage=usage)

    def rank(self, intent: str, observation: Observation, history: Sequence[Step]) -> list[tuple[Option, float]]:
        """Every option on the screen with its score, best first (for inspection and training)."""
        ctx = self._context(intent, observation, history)
        options, scores, _ = self._scored(ctx, self.scorer)
        order = sorted(range(len(options)), key=lambda i: -scores[i])
        return [(options[i], float(scores[i])) for i in order]


def _weighted_index(rng: random.Random, p: np.ndarray) -> int:
    r, acc = rng.random(), 0.0
    for i, pi in enumerate(p):
        acc += float(pi)
        if r < acc:
            return i
    return len(p) - 1


def _plain_options(ctx: _Context, rng: random.Random) -> list[Option]:
    """The random policy's action set: clicks, swipes on lists, typing into the focused field, Back."""
    scr = ctx.screen
    els = scr.obs.elements
    out: list[Option] = []
    for el, label in scr.clickables:
        p = _tap_point(el, els, "clickable" if el.clickable else "editable")
        if p is None or not (0 <= p[0] < scr.obs.width and 0 <= p[1] < scr.obs.height):
            continue
        a = Action(action="click", coordinate=p)
        if not any(equivalent(a, o.action, els) for o in out):
            out.append(Option(a, _describe(a, label), label, {}))
    for el in scr.scrollables:
        for d in ("up", "down", "left", "right"):
            a = _swipe(el, d)
            out.append(Option(a, _describe(a, element_label(el, els) or "list"), "", {}))
    if scr.focused is not None:
        pool = [v.text for v in ctx.intent.values] or [w for w in re.findall(r"[A-Za-z0-9]+", ctx.intent.text) if w.casefold() not in _STOP]
        pool = [t for t in pool if _norm(t) != _norm(scr.focused.text)]
        if pool:
            a = Action(action="type", text=rng.choice(pool))
            out.append(Option(a, _describe(a, field_name=field_label(scr.focused)), a.text or "", {}))
    if not scr.home:
        a = Action(action="system_button", button="Back")
        out.append(Option(a, "press Back", "Back", {}))
    return out


def _thought(o: Option, ctx: _Context) -> str:
    f = o.features
    a = o.action.action
    if o.why:
        return f"I should type into the focused field: {o.why}."
    if f.get("loading"):
        return "The screen is still loading; I should wait."
    if a == "terminate":
        return "The screen shows the task is done." if o.action.status == "success" else "Nothing here can achieve the task."
    if a == "open":
        return f"The task needs the {o.target} app, and no icon for it is on this screen."
    if a == "swipe":
        return "What the task needs is not visible; I should scroll the list."
    if a == "system_button" and o.action.button == "Back":
        return "This screen does not look relevant to the task; I should go back."
    if a == "system_button" and o.action.button == "Enter":
        return "The field holds what the task asks for; I should submit it."
    if a in ("click", "long_press"):
        verb = "long-press" if a == "long_press" else "tap"
        if f.get("toggle"):
            return f"The task asks to switch '{_fmt(o.target)}'; I should {verb} it."
        if f.get("submit", 0) > 0.5:
            return f"The task's values are entered; I should {verb} '{_fmt(o.target)}' to confirm."
        if f.get("field_fit", 0) > 0:
            return f"I should {verb} the '{_fmt(o.target)}' field to enter the task's value."
        return f"'{_fmt(o.target)}' is the element on this screen closest to the task; I should {verb} it."
    return f"I should {o.description}."


class OfflineOrchestraAgent(_OfflineBase):
    """Merge equivalent candidates; answer "which option is most likely to achieve the intent?"
    with the InferAgent's scoring."""

    name = "offline-orchestra"

    def __init__(self, *, scorer: Scorer | None = None, embedder: Embedder | None = None):
        super().__init__(embedder)
        self.scorer: Scorer = scorer if scorer is not None else LinearScorer()

    def merge(self, intent: str, observation: Observation, candidates: Sequence[Candidate]) -> MergeResult:
        t0 = time.perf_counter()
        els = observation.elements
        groups: list[list[int]] = []
        for i, c in enumerate(candidates):
            if c.action is not None:
                for g in groups:
                    head = candidates[g[0]].action
                    if head is not None and equivalent(c.action, head, els):
                        g.append(i)
                        break
                else:
                    groups.append([i])
            else:
                groups.append([i])  # an invalid candidate is never merged
        raw = "\n".join(
            f"group {n + 1}: " + ", ".join(f"[{i}] {candidates[i].description or _raw_head(candidates[i])}" for i in g)
            for n, g in enumerate(groups)
        )
        return MergeResult(groups=tuple(tuple(g) for g in groups), raw=raw,
                           usage=Usage(calls=1, latency_s=time.perf_counter() - t0))

    def choose(self, intent: str, observation: Observation, history: Sequence[Step],
               options: Sequence[Candidate]) -> Choice:
        t0 = time.perf_counter()
        if not options:
            raise ValueError("choose needs at least one option")
        scores = self.scores(intent, observation, history, options)
        best = int(np.argmax(scores))  # ties: the earliest option
        letter = _letter(best)
        raw = f"Answer: ({letter}) {options[best].description or _raw_head(options[best])}"
        return Choice(index=best, raw=raw, usage=Usage(calls=1, latency_s=time.perf_counter() - t0))

    def scores(self, intent: str, observation: Observation, history: Sequence[Step],
               options: Sequence[Candidate]) -> np.ndarray:
        """The score of each option (``-inf`` for an invalid one)."""
        ctx = self._context(intent, observation, history)
        enumerated, _, _ = self._scored(ctx, self.scorer)
        out = np.full(len(options), -np.inf)
        valid = [(i, c.action) for i, c in enumerate(options) if c.action is not None]
        if valid:
            opts = [_option_for_action(a, ctx, enumerated) for _, a in valid]
            s = self.scorer(np.stack([o.vector() for o in opts]))
            for (i, _), si in zip(valid, s):
                out[i] = float(si)
        return out


def _letter(i: int) -> str:
    return chr(ord("A") + i) if i < 26 else str(i + 1)


def _raw_head(c: Candidate) -> str:
    return (c.raw or "").strip().splitlines()[-1][:60] if c.raw else "(empty)"


class OfflineJudgeAgent(_OfflineBase):
    """Outcome from confirmation / error cues and the intent's values on screen; process reward
    from how close the screen and the path are to the intent."""

    name = "offline-judge"

    def __init__(self, *, weights: dict[str, float] | None = None, embedder: Embedder | None = None):
        super().__init__(embedder)
        w = JUDGE_WEIGHTS if weights is None else weights
        unknown = set(w) - set(JUDGE_FEATURES)
        if unknown:
            raise ValueError(f"unknown judge feature(s): {', '.join(sorted(unknown))}")
        self.weights = {n: float(w.get(n, 0.0)) for n in JUDGE_FEATURES}

    def outcome(self, intent: str, observation: Observation, history: Sequence[Step]) -> Outcome:
        t0 = time.perf_counter()
        ctx = self._context(intent, observation, history)
        a = _assess(ctx)
        raw = f"Status: {a.status}\nReason: {a.rationale}"
        return Outcome(status=a.status, rationale=a.rationale, raw=raw,
                       usage=Usage(calls=1, latency_s=time.perf_counter() - t0))

    def process(self, intent: str, observation: Observation, history: Sequence[Step]) -> ProcessJudgment:
        t0 = time.perf_counter()
        ctx = self._context(intent, observation, history)
        a = _assess(ctx)
        lv = sum(self.weights[n] * a.features.get(n, 0.0) for n in JUDGE_FEATURES)
        top = sorted(((self.weights[n] * a.features.get(n, 0.0), n) for n in JUDGE_FEATURES if n != "bias"),
                     key=lambda p: -abs(p[0]))[:3]
        rationale = ", ".join(f"{n} {v:+.2f}" for v, n in top)
        raw = f"{'valid' if lv >= 0 else 'invalid'}\n({rationale})"
        return ProcessJudgment(logit_valid=float(lv), logit_invalid=0.0, rationale=rationale, raw=raw,
                               usage=Usage(calls=1, latency_s=time.perf_counter() - t0))


def offline_agents(seed: int = 0, *, policy: Policy = "scored") -> tuple[OfflineInferAgent, OfflineOrchestraAgent, OfflineJudgeAgent]:
    """The three offline agents sharing one embedder."""
    embedder = get_embedder()
    return (
        OfflineInferAgent(seed, policy=policy, embedder=embedder),
        OfflineOrchestraAgent(embedder=embedder),
        OfflineJudgeAgent(embedder=embedder),
    )


__all__ = [
    "FEATURES",
    "JUDGE_FEATURES",
    "JUDGE_WEIGHTS",
    "WEIGHTS",
    "Intent",
    "LinearScorer",
    "OfflineInferAgent",
    "OfflineJudgeAgent",
    "OfflineOrchestraAgent",
    "Option",
    "Scorer",
    "TorchScorer",
    "Value",
    "offline_agents",
    "parse_intent",
    "read_screen",
]
