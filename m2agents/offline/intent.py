"""Reading the intent: the values it wants entered or found, its content words, the apps it
names, the direction of a switch, whether it suggests a long press.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

STOP = frozenset(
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
    ("quoted", re.compile(r"(?<![\w])\"([^\"]{1,200}?)\"|“([^”]{1,200}?)”"
                          r"|(?<![\w])[‘']([^‘’'\"]{1,200}?)[’'](?![\w])")),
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
    r"|as)\s+(?!the\b|a\b|an\b|called\b|named\b|titled\b|saying\b|with\b"
    # a text does not start with a preposition: "my Shopping note to the cart" is no note to write
    r"|to\b|in\b|into\b|on\b|at\b|from\b|for\b|of\b|by\b"
    # nor with a conjunction: "open the Shopping note and add …" names a note, it writes none
    r"|and\b|or\b|then\b)",
    re.I,
)
# cues after which the whole rest of the sentence is the message ("saying I'll be late, sorry")
_SAYING = re.compile(r"\b(saying|that says|and say|say|with the (?:text|message)"
                     r"|(?:tell|text|message|remind|ask)\s+[A-Z][\w ]{0,30}?\s+that)\s+(?!the\b|a\b|an\b)", re.I)
_CLAUSE_END = re.compile(r"[.,;!?]|\s(?:and then|then|and|in the|on the|at|from the|using|via)\s"
                         r"|\s(?:in|on|from|with|through|by)\s(?=[A-Z])", re.I)
# where the subject after "about" ends: punctuation, the next clause, the message's cue, the place it goes
_SUBJECT_END = re.compile(r"[,;:!?]|\.(?:\s|$)"
                          r"|\s(?:and|then|saying|says|that says|with|on to|to the|to my|to (?=[A-Z]))\b", re.I)
_NAME = re.compile(r"\b[A-Z][\w'&.-]*(?:\s+(?:of\s+|de\s+|the\s+|&\s+)?[A-Z][\w'&.-]*)*")


# an intent that makes something new (general verbs, not an app's)
_CREATES = re.compile(r"^(?:please\s+)?(?:send|create|add|new|write|compose|make|schedule|set up|draft|post|start a|"
                      r"put|jot|log|record|text|email|message|invite|book|plan)\b|\b(?:a|an) new\b")


@dataclass(frozen=True)
class Value:
    """One thing the intent wants entered or found: a name, a number, a quoted text…"""

    text: str
    kind: str  # quoted | email | url | phone | time | date | number | name | phrase
    cue: str  # the words right before it in the intent, e.g. "message saying"
    start: int = 0
    part: bool = False  # a person's first or last name, split from the whole name for its own field


@dataclass(frozen=True)
class Intent:
    text: str
    values: tuple[Value, ...]
    words: frozenset[str]  # content words, normalised
    app_names: tuple[str, ...]  # apps the intent may be naming ("in Maps", "open Calendar")
    wants_on: bool | None  # "turn on" / "enable" → True, "turn off" / "disable" → False
    long_press: bool  # the intent suggests a long press (delete, remove, pin…)
    creates: bool = False  # the intent asks for something new: a message, an event, a contact, a list
    destroys: bool = False  # the intent asks to delete, remove or empty something


def norm(s: str) -> str:
    """``s`` with its whitespace collapsed and case folded."""
    return " ".join(s.split()).casefold()


def stem(w: str) -> str:
    """A crude stem of ``w``: one suffix (-ing, -ies, -es, -ed, -s) and a silent e removed."""
    for suf in ("ing", "ies", "es", "ed", "s"):
        if len(w) > len(suf) + 2 and w.endswith(suf):
            w = w[: -len(suf)] + ("y" if suf == "ies" else "")
            break
    # a silent e goes too, so that a word and its forms meet ("like"/"liked", "note"/"notes")
    return w[:-1] if len(w) > 3 and w.endswith("e") else w


def words_of(text: str) -> list[str]:
    """The stems of ``text``'s lower-case words, without stop words."""
    return [stem(w) for w in re.findall(r"[a-z0-9]+", text.casefold()) if w not in STOP]


def own_words(intent: "Intent") -> set[str]:
    """The intent's own words, lower-case and outside its values ("to contacts", not "Isla Ward")."""
    text = intent.text
    for v in intent.values:
        if text[v.start:v.start + len(v.text)] == v.text:
            text = text[:v.start] + " " * len(v.text) + text[v.start + len(v.text):]
    return set(re.findall(r"[a-z0-9]+", text.casefold()))


def names_word(label: str, words: set[str]) -> bool:
    """A one-word label the intent says, singular or plural ("Contacts" in "to contacts",
    "Messages" in "by message"; not "Notes" in "do-not-disturb")."""
    low = norm(label)
    return bool(low) and " " not in low and (low in words or low.removesuffix("s") in words or f"{low}s" in words)


def parse_intent(text: str) -> Intent:
    """The values, content words, app names and switch direction of an intent."""
    found = _Values(text)
    # well-formed values first; then the free-text message, which owns the times and numbers
    # inside it ("… saying can we move lunch to 1pm?"); then the loose kinds
    found.patterns(("quoted", "email", "url", "phone"))
    _after_colon(found)
    _said(found)
    _email_subject(found)
    found.patterns(("time", "date", "number"))
    _dates_that_name(found)
    _quantities(found)
    _cued_phrases(found)
    for m in _NAME.finditer(text):
        _name(found, m)
    values = found.values
    if found.heading >= 0:
        heading = found.heading
        values = [Value(v.text, v.kind, "titled", v.start)
                  if v.kind == "name" and v.cue and not re.search(r"\bto$", v.cue)
                  and not text[v.start + len(v.text):heading].strip() else v for v in values]
    apps = _app_names(text)
    # "… in Maps": the app is where to go, not a value to enter
    app_set = {a.casefold() for a in apps}
    values = [v for v in values if not (v.kind == "name" and v.text.casefold() in app_set and re.search(
        r"\b(in|on|with|using|open|launch|start|via|the|from|through)$", v.cue))]
    values.sort(key=lambda v: v.start)
    low = text.casefold()
    long_press = bool(re.search(r"\b(delete|remove|long[- ]press|pin|unpin|select multiple)\b", low))
    # ("Rick has a new number: update the contact" changes one that is there)
    creates = bool(_CREATES.search(low)) and not re.search(r"\b(update|edit|change|rename|correct|fix|replace)\b", low)
    destroys = bool(re.search(r"\b(delete|remove|discard|erase|uninstall|reset|wipe|empty|clear|get rid of|throw away|"
                              r"take\b.{1,40}?\b(?:out of|off)|cancel|unsubscribe)\b", low))
    return Intent(
        text=text,
        values=tuple(values),
        words=frozenset(words_of(text)),
        app_names=tuple(dict.fromkeys(apps)),
        wants_on=_wants_on(low),
        long_press=long_press,
        creates=creates,
        destroys=destroys,
    )


class _Values:
    """The values of one intent as :func:`parse_intent` finds them: each claims its span of the
    text, and what comes later takes only what is still free."""

    def __init__(self, text: str):
        self.text = text
        self.taken: list[tuple[int, int]] = []
        self.values: list[Value] = []
        self.heading = -1  # where a message after a colon starts: what comes right before it is a title

    def free(self, a: int, b: int) -> bool:
        """No value found so far overlaps ``text[a:b]``."""
        return all(b <= s or a >= e for s, e in self.taken)

    def cue_before(self, i: int, kind: str = "name") -> str:
        """The last three words before position ``i``, lower-case (with "to" after a verb whose
        object is a recipient)."""
        before = [w.casefold() for w in re.findall(r"[A-Za-z]+", self.text[:i])]
        if before and before[-1] in _RECIPIENT_VERBS and kind not in ("quoted", "phrase"):
            # "Text David", "Email Bob": a recipient (but text "See you" is the message)
            before.append("to")
        return " ".join(before[-3:])

    def add(self, kind: str, a: int, b: int, value: str) -> None:
        """Adds ``value`` (trimmed the way its kind is) found at ``text[a:b]``, if that span is free."""
        text = self.text
        # a message keeps its own question or exclamation mark ("Can we move lunch to 1pm?")
        # a quoted text keeps what is inside the quotes ("… from our trip." ends with its full stop)
        if kind == "quoted":
            value = value.strip()
        elif kind == "phrase":
            # (a full stop that ends the intent ends the message too: "saying I'll be late.")
            value = value.strip().rstrip(",;:").strip()
            ends = a + len(value) >= len(text.rstrip()) - 1 and value.endswith(".") and not value.endswith("..")
            value = value if ends else value.rstrip(".").strip()
        else:
            value = value.strip(" .,;:!?")
        if value and self.free(a, b):
            self.taken.append((a, b))
            self.values.append(Value(value, kind, self.cue_before(a, kind), a))

    def patterns(self, kinds: tuple[str, ...]) -> None:
        """Adds every match of the value patterns of ``kinds``, in the patterns' order."""
        for kind, pat in _VALUE_PATTERNS:
            if kind in kinds:
                for m in pat.finditer(self.text):
                    got = next(g for g in m.groups() if g is not None) if kind == "quoted" else m.group(0)
                    self.add(kind, m.start(), m.end(), got)


def _after_colon(found: _Values) -> None:
    """After a colon: a message ("Text David: Don't forget the tickets"), with an e-mail's
    subject before a dash; or a label's value ("mode: walk")."""
    text = found.text
    m = re.search(r":\s+(?=\S)", text)
    # (unless an instruction follows: "Laura needs Sam's email: message it to them")
    instruction = re.match(r"([a-z]+)\b", text[m.end():]) if m else None
    if instruction and instruction.group(1) in _VERBS:
        m = None
    if m and not re.match(r"\d", text[m.end():]) and re.search(
            r"\b(text|message|send|e-?mail|mail|compose|body|write|say|tell|reply|respond|note|jot|post|ask)\b",
            text[:m.start()], re.I):
        _colon_message(found, m)
    elif m and re.match(r"[A-Za-z]", text[m.end():]):  # "mode: walk", "class: XL": a label and its value
        word = re.match(r"[^,;.!?]+", text[m.end():])
        first = word.group(0).split()[0].casefold() if word else ""
        n_words = len(word.group(0).split()) if word else 0
        # (a clause is no label's value: "employed at Northwind Labs" says where the name is)
        clause = word and re.search(r"\s(at|in|on|to|from|with|by|for)\s", word.group(0), re.I)
        # (nor a date or a time: "in the calendar: Tuesday, 7 May" — the patterns take those)
        when = word and any(k in ("date", "time") and p.match(word.group(0)) for k, p in _VALUE_PATTERNS)
        if word and n_words <= 5 and first not in STOP and (first not in _VERBS or n_words == 1) and not clause \
                and not when:
            found.add("name", m.end(), m.end() + len(word.group(0).rstrip()), word.group(0))


def _colon_message(found: _Values, m: re.Match[str]) -> None:
    """The message after the colon ``m`` (to the end of its clause), and an e-mail's subject
    before a dash in it."""
    text, taken, values = found.text, found.taken, found.values
    a = m.end()
    end = re.search(r"[;]|\s(?:and then|then)\s", text[a:])
    phrase = text[a: a + end.start()] if end else text[a:]
    # "email them: Keys - I left my keys at yours": an e-mail's subject, a dash, its text
    dash = re.match(r"(\S[^-–—:]{0,40}?)\s+[-–—]\s+(?=\S)", phrase) if re.search(
        r"\be-?mail\b", text[:m.start()], re.I) else None
    if dash and len(dash.group(1).split()) <= 5 and found.free(a, a + len(phrase)):
        taken.append((a, a + dash.end(1)))
        values.append(Value(dash.group(1), "name", "subject", a))
        a, phrase = a + dash.end(), phrase[dash.end():]
    if phrase.strip(" .") and found.free(a, a + len(phrase)) and not re.match(r"[\"“‘']", phrase):
        taken.append((a, a + len(phrase)))
        values.append(Value(phrase.strip(), "phrase", "saying", a))
        found.heading = m.start()  # "a note Meeting agenda: Budget, …": what comes right before is its title


def _said(found: _Values) -> None:
    """What the intent says to say: the rest of its sentence after "saying", "tell X that"…"""
    text = found.text
    for m in _SAYING.finditer(text):
        a = m.end()
        rest = text[a:]
        end = re.search(r"[;]|\.\s|(?<=[!?])(?:\s|$)|\s(?:and then|then)\s", rest)
        phrase = rest[: end.start()] if end else rest
        if phrase.strip() and found.free(a, a + len(phrase)) and not re.match(r"[\"“‘']", phrase):
            found.add("phrase", a, a + len(phrase), phrase)


def _email_subject(found: _Values) -> None:
    """What an e-mail is "about", to the end of its clause, as a name (its subject)."""
    text, taken = found.text, found.taken
    # "an email about Slides for Monday and copy …": what an e-mail is about is its subject, to
    # the end of its clause (the times and days inside it are the subject's words)
    if re.search(r"\be-?mails?\b|\bmail\b", text, re.I):
        for m in re.finditer(r"\babout\s+(?=[A-Z\d])", text):
            a = m.end()
            end = _SUBJECT_END.search(text[a:])
            b = a + (end.start() if end else len(text) - a)
            b = min([b, *(s for s, _ in taken if s >= a)])
            subject = text[a:b].rstrip(" :")
            subject = subject + text[b] if text[b:b + 1] in ("?", "!") else subject  # "Dinner on Friday?"
            if subject and len(subject.split()) <= 8 and found.free(a, a + len(subject)):
                found.add("name", a, a + len(subject), subject)


def _dates_that_name(found: _Values) -> None:
    """A date right before an app's noun is that thing's name ("Start a Sunday playlist")."""
    text, values = found.text, found.values
    for i, v in enumerate(values):
        if v.kind == "date" and _APP_NOUN_NEXT.match(text[v.start + len(v.text):]):
            values[i] = Value(v.text, "name", v.cue, v.start)  # "Start a Sunday playlist": the playlist's name


def _quantities(found: _Values) -> None:
    """The item of a quantity ("2 x Desk lamp" → "Desk lamp") as a name."""
    for m in re.finditer(r"\b\d+\s*x\s+([A-Za-z][\w'-]*(?:\s+[A-Za-z][\w'-]*)*?)"
                         r"(?=\s+(?:in|to|into|from|on|at|for)\b|[,.;]|$)", found.text):
        if found.free(m.start(1), m.end(1)):
            found.add("name", m.start(1), m.end(1), m.group(1))


def _cued_phrases(found: _Values) -> None:
    """The free texts after a cue ("titled …", "search for …"), to the end of their clause."""
    text = found.text
    for m in _PHRASE_CUES.finditer(text):
        a = m.end()
        rest = text[a:]
        end = _CLAUSE_END.search(rest)
        phrase = rest[: end.start()] if end else rest
        if phrase.strip() and found.free(a, a + len(phrase)):
            found.add("phrase", a, a + len(phrase), phrase)


def _name(found: _Values, m: re.Match[str]) -> None:
    """Adds the name of the capitalised run ``m``, unless it is no name: without the verb that
    opens a sentence and an article, run on through lower-case words, with a house number."""
    text = found.text
    a, b = m.start(), m.end()
    name = m.group(0)
    first = name.split()[0]
    if a == 0 or text[:a].rstrip().endswith((".", "!", "?")):
        words = name.split()
        # a sentence opens with its verb: "Water the Aloe", "Repot the Fern" (known or not)
        if first.casefold() in _VERBS or first.casefold() in _RECIPIENT_VERBS or first.casefold() in STOP or (
                len(words) > 1 and words[1].casefold() in ("the", "of", "de", "&", "my", "a", "an")):
            rest = name[len(first):].strip()
            if not rest:
                return
            a, name = a + name.index(rest), rest
    lead = re.match(r"(?i)(the|a|an|my|your|our)\s+", name)
    if lead:  # "the Mystery novel" → "Mystery novel"
        a, name = a + lead.end(), name[lead.end():]
    if name.split() and name.split()[0].casefold() in _NOT_NAMES and not found.cue_before(a).endswith(" to"):
        return  # "How do I…", "I'll go…" (but "Invite Will", "Text Will": a person)
    if (name.casefold() in STOP and not found.cue_before(a).endswith(" to")) or name.casefold() in ("i",) \
            or not found.free(a, b):
        return
    if name.endswith(("'s", "’s")):  # "Priya's chat" → Priya
        name, b = name[:-2], b - 2
    else:
        name, b = _run_on(found, a, b, name)
    a, name = _house_number(found, a, name)
    values, taken = found.values, found.taken
    inner = [v for v in values if a <= v.start < b and v.kind == "number"]  # "Terminal 2"
    if inner:
        values[:] = [v for v in values if v not in inner]
        taken[:] = [(x, y) for x, y in taken if not any(x == v.start for v in inner)]
    found.add("name", a, b, name)


def _run_on(found: _Values, a: int, b: int, name: str) -> tuple[str, int]:
    """The name at ``text[a:b]`` with the lower-case words that continue it, and where it ends."""
    text = found.text
    # "to Work phone in About phone": a name runs on through lower-case words until a
    # small word ("in", "as", "and"), punctuation or the end
    more, n_more = "", 0
    for w in re.findall(r"\s+([\w'-]+)", re.match(r"(?:\s+[\w'-]+)*", text[b:]).group(0)):
        if (w.casefold() in STOP or w.casefold() in _VERBS or w.casefold() in _NAME_BREAK or w[0].isupper()
                or not re.match(r"[a-z0-9]", w)):
            break
        more += " " + w
        n_more += 1
    named_cue = re.search(r"\b(to|named|called|titled|as|subject|about)$", found.cue_before(a))
    if more and (named_cue or more.replace(" ", "").isdigit() or (n_more <= 2 and len(name.split()) == 1
                                                                 and not re.search(r"\d", more))):
        name, b = name + more, b + len(more)
    return name, b


def _house_number(found: _Values, a: int, name: str) -> tuple[int, str]:
    """The name at ``a`` with the house number found right before it, which it takes over
    ("lives at 41 Queen's Walk", "deliver to 12 High Street": a house number opens the address)."""
    text, values = found.text, found.values
    house = next((v for v in values if v.kind == "number" and v.text.isdigit() and v.start + len(v.text) + 1 == a
                  and text[v.start + len(v.text)] == " " and re.search(r"\b(at|to|from|address|is)$", v.cue)), None)
    if house is not None:
        values.remove(house)
        found.taken.remove(next(t for t in found.taken if t[0] == house.start))
        a, name = house.start, f"{house.text} {name}"
    return a, name


def _app_names(text: str) -> list[str]:
    """The apps the intent may be naming ("in Maps", "open Calendar", "the Notes app"), in order
    of the two patterns."""
    apps: list[str] = []
    for m in re.finditer(r"\b(?:in|using|open|launch|via|go to|switch to|from|through)\s+(?:the\s+)?"
                         r"([A-Z][\w]*(?:\s+[A-Z][\w]*)?)(?:\s+app)?", text):
        apps.append(m.group(1))
    for m in re.finditer(r"\b(?:the\s+)?([A-Za-z]+)\s+app\b", text):
        apps.append(m.group(1))
    return apps


def _wants_on(low: str) -> bool | None:
    """The direction of the switch the (lower-case) intent asks for; "off" wins when it says both."""
    wants_on: bool | None = None
    if re.search(r"\b(enable|activate|turn on|switch on)\b|\b(turn|switch|set|put|make|have)\b.{1,30}\bon\b", low):
        wants_on = True
    if re.search(r"\b(disable|deactivate|turn off|switch off)\b"
                 r"|\b(turn|switch|set|put|make|have)\b.{1,30}\boff\b", low):
        wants_on = False
    return wants_on


_LOOKUP = re.compile(r"\b[A-Z][\w-]*(?:\s+[A-Z][\w-]*)*['’]s\s+(?:\w+\s+)?"
                     r"(?:e-?mail|address|number|phone|birthday|details|contact)\b")
# what any phone user knows about where things live: intent words → the usual app's name
_APP_WORDS: dict[str, tuple[str, str]] = {  # app → (strong words, weak words)
    "settings": (r"volume|ring(er|tone)?|wi-?fi|bluetooth|airplane|flight mode|dark (theme|mode)|font|text size|"
                 r"brightness|battery|do[- ]not[- ]disturb|dnd|location|vibrat\w*|device name|phone's name|"
                 r"screen timeout|force stop|app info", r"notifications|network|storage"),
    "messages": (r"text|sms|chat|conversation|messages?", r"messages?|send"),
    "mail": (r"e-?mail|mail|inbox|archive|reply|respond|forward|cc|subject", r"messages?|send"),
    "contacts": (r"contacts?|favou?rite|phone number|new number|address book", r"address"),
    "music": (r"songs?|playlists?|pause|listen|album|artist|track", r"play(ing)?"),
    "notes": (r"notes?|jot|write down", r"list"),
    "calendar": (r"calendar|events?|schedule|reschedule|meeting|appointment|invite", r"on \w+day"),
    "shop": (r"buy|cart|order|purchase|wishlist|coupon|checkout|check out|shop(ping)?", r"item"),
    "maps": (r"maps?|directions|route|ride|navigat\w*|bike|transit|place", r"drive|walk|home"),
}


# right after a value, the noun of a thing some app keeps ("a Sunday playlist", "my Shopping note")
_APP_NOUN_NEXT = re.compile(rf"\s+({'|'.join(s for s, _ in _APP_WORDS.values())})(?:s|es)?\b", re.I)


@functools.lru_cache(maxsize=256)
def app_hints(intent: str) -> dict[str, float]:
    """How strongly the intent points at each usual app (1.0 = the best match).  Words inside
    the intent's addresses and quoted texts are values, not hints ("isla@mail.com" names no
    Mail app; a quoted "see you at the cafe" no Maps)."""
    original = intent
    for kind, pattern in _VALUE_PATTERNS:
        if kind in ("quoted", "email", "url"):
            intent = pattern.sub(" ", intent)
    # nor a word of the name of a thing the intent says what it is ("my Shopping note" is a
    # note, not the Shop)
    parsed = parse_intent(original)
    for v in parsed.values:
        after = original[v.start + len(v.text):]
        if v.kind == "name" and original[v.start:v.start + len(v.text)] == v.text and _APP_NOUN_NEXT.match(after):
            intent = intent.replace(v.text, " " * len(v.text), 1)
    counts = {app: 2 * len(re.findall(rf"\b({strong})(?:s|es)?\b", intent, re.I))
              + len(re.findall(rf"\b({weak})(?:s|es)?\b", intent, re.I))
              for app, (strong, weak) in _APP_WORDS.items()}
    # a person's detail the intent does not give ("Alice Nguyen's email address") is looked up
    # where people's details are kept, before it goes anywhere
    if _LOOKUP.search(intent):
        counts["contacts"] = max(counts.values()) + 2
    elif re.search(rf"\b({_APP_WORDS['mail'][0]})\b", intent, re.I) and not dict(_VALUE_PATTERNS)["email"].search(
            original) and any(v.kind == "name" and re.search(r"\b(to|send|cc|copy)$", v.cue) for v in parsed.values):
        # an e-mail to someone the intent names but gives no address for: the address is kept
        # with the person ("Send Omar an email …": Mail, or first Contacts)
        counts["contacts"] = max(counts["contacts"], max(counts.values()))
    best = max(counts.values(), default=0)
    return {app: c / best for app, c in counts.items() if best and c}



_KEPT_PLACE = re.compile(r"\b(?:take me|get me|go|head|navigate|drive|walk|ride|cycle|directions|route|way)\s+"
                         r"(?:back\s+)?(?:to\s+)?(home|work)\b", re.I)


def kept_places(text: str) -> list[Value]:
    """The places every phone keeps by a common word ("take me home", "directions to work"): no
    value to type or look for, but where a route must end (the outcome checks it)."""
    return [Value(m.group(1), "name", m.group(0)[: m.start(1) - m.start()].strip().casefold(), m.start(1))
            for m in _KEPT_PLACE.finditer(text)]


def is_recipient(v: Value) -> bool:
    """The person a recipient verb addresses ("Invite Carmen", "Text Bob", "an email to Ana") or
    a thing is shared, a chat held with ("share it with Quentin", "a chat with Zoe"): a person,
    for a person's field, not the title or the place of what is sent."""
    return v.kind == "name" and bool(re.search(rf"\b(?:{'|'.join(sorted(_RECIPIENT_VERBS))}) to$|\bwith$", v.cue))


FIRST_NAME = re.compile(r"\b(first|given)\s*name\b", re.I)
LAST_NAME = re.compile(r"\b(last|family|sur)\s*name\b", re.I)




def overlap(target: str, intent_words: frozenset[str]) -> float:
    """The share of ``target``'s content words that are among ``intent_words`` (0 when it has none)."""
    ws = words_of(target)
    if not ws:
        return 0.0
    return sum(w in intent_words for w in ws) / len(ws)


