"""What one decision sees: the intent, the screen, the path (each step with the screen it was
taken on), and the embedder; with what the path tells (loops, steps that led nowhere,
targets acted on, text typed).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Iterable, Sequence

from m2agents.embedding import Embedder
from m2agents.offline.intent import _VALUE_PATTERNS, Intent, Value, norm, words_of
from m2agents.offline.screen import Screen, inside, value_in
from m2core.agents import Step
from m2core.environment import UIElement


def step_target(step: Step) -> str:
    """The label a step acted on, from its description ("click 'Route'" → "Route")."""
    m = re.search(r"'(.*)'", step.description or "")
    if m:
        return m.group(1).split("' into '")[0] if step.action.action == "type" else m.group(1)
    a = step.action
    return a.text or a.button or ""




# the details a contact or place card shows, which an intent may ask to carry elsewhere (stemmed)
_DETAILS = frozenset({"addres", "email", "e-mail", "phone", "number", "mobile", "place", "home", "location",
                      "website", "link", "birthday"})
_WHERE = frozenset({"addres", "place", "home", "location"})
# the intent points at what a page says without saying it
_UNNAMED = re.compile(r"\b(?:the|that|this)\s+(?:item|thing|product|one|text|content|entry|words)\b"
                      r"|\bwhat (?:it|the \w+) says\b|\bwhat(?:'s| is) (?:on|in)\b", re.I)


def _area(e: UIElement) -> int:
    left, t, r, b = e.bounds
    return (r - left) * (b - t)


@dataclass
class Context:
    intent: Intent
    screen: Screen
    history: Sequence[Step]
    path: list[Screen | None]  # the screen before each step, where remembered
    embedder: Embedder

    # lazily filled
    _sims: dict[str, float] = field(default_factory=dict)
    _carried: list[Value] | None = None
    _opened: list[tuple[Value, Screen]] | None = None
    _field_fits: dict = field(default_factory=dict)  # options.value_fits' per-field fits

    def sims(self, texts: Iterable[str]) -> list[float]:
        """The intent's similarity to each text, cached on the context per text."""
        texts = list(texts)
        missing = [t for t in dict.fromkeys(texts) if t not in self._sims]
        if missing:
            for t, s in zip(missing, self.embedder.similarity(self.intent.text, missing)):
                self._sims[t] = float(s)
        return [self._sims[t] for t in texts]

    def sims_between(self, a: str, b: str) -> float:
        """Cosine of two texts (cached vectors)."""
        va, vb = self.embedder.encode([a, b])
        return float(va @ vb)

    # -- the path ----------------------------------------------------------------
    @property
    def last(self) -> Step | None:
        """The path's last step (None at the root)."""
        return self.history[-1] if self.history else None

    @property
    def path_screens(self) -> list[str | None]:
        """The hash of the screen before each step (None where not remembered)."""
        return [p.hash if p else None for p in self.path]

    @property
    def parent(self) -> Screen | None:
        """The screen before the last step (None at the root or when not remembered)."""
        return self.path[-1] if self.path else None

    def new_lines(self) -> list[str] | None:
        """Screen lines the last step made appear (None when the parent screen is unknown)."""
        if self.parent is None:
            return None
        return [x for x in self.screen.text.splitlines() if x and norm(x) not in self.parent.lines]

    def last_led_nowhere(self) -> bool:
        """Whether the last step left the screen as it was."""
        return bool(self.history) and self.path_screens[-1] == self.screen.hash

    def loop_steps(self) -> list[Step]:
        """Steps taken earlier from a screen identical to the current one."""
        return [s for s, h in zip(self.history, self.path_screens) if h == self.screen.hash]

    def acted_on(self) -> dict[str, int]:
        """How many times the path acted on each target label (tapped, pressed: not text typed,
        which the search result that shows it is no repeat of)."""
        out: dict[str, int] = {}
        for s in self.history:
            if s.action.action == "type":
                continue
            t = norm(step_target(s))
            if t:
                out[t] = out.get(t, 0) + 1
        return out

    def carried(self) -> list[Value]:
        """Texts an earlier screen of the path showed under a caption the intent names but gives
        no value for ("Carmen Diaz's address" → the row captioned "Home address" on her contact
        page): what the intent asks to carry from one screen, or app, to another."""
        if self._carried is not None:
            return self._carried
        out = self._details(self.path)
        for v in self._contents():
            out.setdefault(norm(v.text), v)
        self._carried = list(out.values())
        return self._carried

    def holds_detail(self) -> bool:
        """The path has read, or this screen shows, the detail the intent asks to carry."""
        return bool(self.carried() or self._details([self.screen]))

    def _details(self, pages: Sequence[Screen | None]) -> dict[str, Value]:
        """The owner's details that ``pages`` show under a caption the intent names (see carried)."""
        owner = self.owner()
        free = self._free_words() & _DETAILS if owner is not None else set()
        if "email" in free or "e-mail" in free:
            free -= {"addres"}  # "Alice's email address" is one detail, her e-mail
        if free & _WHERE:  # "Kenji's place" is what a card calls an address
            free |= _WHERE
        intent_norm = norm(self.intent.text)
        out: dict[str, Value] = {}
        # (the owner by its name: "Carmen Diaz" of the phrase "Carmen Diaz's address")
        head, _, tail = owner.text.partition("'s ") if owner is not None else ("", "", "")
        shown = Value(head, "name", owner.cue, owner.start) if owner is not None and tail[:1].islower() else owner
        for page in pages:
            # the owner's detail is read where the owner is shown (Sam's page, not Laura's)
            if page is None or not free or not value_in(shown, page.text_norm):
                continue
            els = page.elements
            for i, cap in enumerate(els):
                words = set(words_of(cap.text))
                if cap.clickable or not words & free or len(cap.text.split()) > 3:
                    continue
                # the row the caption sits in, else the text just above it
                rows = [e for e in els if e is not cap and e.text and inside(cap, e) and norm(e.text) != norm(cap.text)]
                above = [e for e in els[:i] if e.text and not e.editable][-1:]
                for e in (min(rows, key=lambda e: _area(e)),) if rows else tuple(above):
                    x = e.text.strip()
                    nx = norm(x)
                    if not nx or nx in intent_norm or set(words_of(x)) & set(words_of(cap.text)) or len(x) > 80:
                        continue
                    kind = next((k for k, pat in _VALUE_PATTERNS if k in ("email", "phone", "url")
                                 and pat.fullmatch(x)), "phrase")
                    out.setdefault(nx, Value(x, kind, owner.cue))
        return out

    def opened_pages(self) -> list[tuple[Value, Screen]]:
        """(the named thing, the page a tap on it opened), when the intent asks for what is on
        it without saying it."""
        if self._opened is not None:
            return self._opened
        self._opened = []
        if _UNNAMED.search(self.intent.text):
            named = [v for v in self.intent.values if v.kind == "name"]
            for step, page in zip(self.history, [*self.path[1:], self.screen]):
                target = norm(step_target(step))
                v = next((v for v in named if target and norm(v.text) == target), None)
                if step.action.action == "click" and v is not None and page is not None:
                    self._opened.append((v, page))
        return self._opened

    def _contents(self) -> list[Value]:
        """The lines of the page the path opened for a thing the intent names, when the intent
        asks for what is on it without saying it ("the item on my Shopping note", "what it
        says"): each short text line there (after its caption's colon: "Buy: Socks" → "Socks")."""
        out: list[Value] = []
        for v, page in self.opened_pages():
            for e in page.elements:
                x = (e.text or "").strip()
                if (not x or e.clickable or e.editable or "systemui" in e.resource_id or len(x) > 60
                        or len(x.split()) > 8 or norm(x) == norm(v.text) or re.fullmatch(r"[\d:. ]+", x)):
                    continue
                head, sep, tail = x.partition(": ")
                # (a caption's line is its value: "Buy: Running socks" says what to buy)
                out.append(Value(tail.strip() if sep and tail.strip() and len(head.split()) <= 3 else x, "phrase",
                                 v.cue))
        return out

    def _owner(self, attribute: set[str]) -> Value | None:
        """The intent value whose detail this is ("Rosa Marin" of "Rosa Marin's postal address"):
        a detail a card shows (an address, a number…) that the intent gives no value for ("Update
        Vera's number to +1 555-0340" gives it; "Leo's message" is an item, not a detail)."""
        attribute = attribute & _DETAILS
        kinds = {v.kind for v in self.intent.values}
        if not attribute or ("email" in attribute and "email" in kinds) or (
                attribute & {"number", "phone", "mobile"} and kinds & {"phone", "number"}):
            return None
        for v in self.intent.values:
            head, _, tail = v.text.partition("'s ")
            if tail[:1].islower() and attribute & set(words_of(tail)):  # the value is the whole phrase
                return v
            after = self.intent.text[v.start + len(v.text):][:40]
            if re.match(r"['’]s\b", after) and attribute & set(words_of(after)):
                return v
            # "the location of St. Mary Hospital", "the address of the bakery"
            before = re.search(r"\b([\w-]+)\s+of\s+(?:the\s+)?$", self.intent.text[:v.start])
            if before and attribute & set(words_of(before.group(1))):
                return v
        return None

    def _free_words(self) -> set[str]:
        """The intent's content words that no value of it gives ("address" of "Rosa's address")."""
        given: set[str] = set()
        for v in self.intent.values:
            head, _, tail = v.text.partition("'s ")
            # "Carmen Diaz's address" names a detail; "Queen's Walk" is a name
            given |= set(words_of(head if tail and tail[:1].islower() else v.text))
        return set(self.intent.words) - given

    def owner(self) -> Value | None:
        """The value whose detail the intent names ("Rosa Marin" of "Rosa Marin's postal address")."""
        return self._owner(self._free_words())

    def possessed(self) -> set[Value]:
        """Intent values that stand for one of their details the path has seen (the person
        whose address is to be typed, not the person's name)."""
        owner = self.owner()
        out = {owner} if owner is not None and self.carried() else set()
        return out | {v for v, _ in self.opened_pages()}

    def typed(self) -> list[str]:
        """The texts the path's type steps typed, in order."""
        return [s.action.text or "" for s in self.history if s.action.action == "type"]


