"""Is a recycled intent correct?  Measured against the virtual phone's ground truth (never
used when recycling; the benchmark and the tests use it).

The rule
    Replay the path from the task's start on a fresh phone (:func:`evaluation.ground_truth.replay_path`)
    and collect the effects it records (``phone.ground_truth.effects``).

    * **With effects**: the intent must name the **last** effect — one of its kind's words
      (:data:`KIND_WORDS`: "send"/"text"/"message" for ``message_sent``, "cart" for
      ``cart_add``…) and each of its key values (:data:`KEY_VALUES`: the recipient and the
      text of a message, the item put in the cart, the song liked; for a setting the
      setting's name and its new state, "on"/"off" or the value) — and the key values of
      every earlier effect (what else the path changed must be in the intent too).  A
      person's name counts when its first name is there ("Call Alice" for Alice Nguyen);
      case and punctuation do not matter.
    * **Without effects**: the intent must be a navigation / viewing intent (it starts with
      open, show, go to, view, find, search, look up, browse or check) and name the screen
      reached — the app in front after the replay, and, when that is not the app's start
      screen, one of the screen's arguments (the contact, product, query…) or its title.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from environments.phone.apps import APPS
from evaluation.ground_truth import replay_path
from m2core.environment import Task
from m2store.reducer import TreeState

KIND_WORDS: dict[str, tuple[str, ...]] = {
    "setting_changed": ("turn", "set", "switch", "enable", "disable", "change", "make", "rename", "increase",
                        "decrease", "raise", "lower"),
    "notifications_changed": ("notification",),
    "app_stopped": ("stop",),
    "subscription_started": ("trial", "subscri", "premium", "start", "buy", "try", "upgrade"),
    "message_sent": ("send", "text", "message", "tell"),
    "message_deleted": ("delete", "remove"),
    "conversation_deleted": ("delete", "remove", "get rid"),
    "conversation_muted": ("mute",),
    "call_started": ("call", "ring", "phone"),
    "email_sent": ("email", "mail", "send", "reply", "forward"),
    "email_archived": ("archive",),
    "email_deleted": ("delete", "remove", "trash"),
    "contact_added": ("contact",),
    "contact_edited": ("contact", "edit", "update", "change"),
    "contact_deleted": ("delete", "remove"),
    "contact_favourite": ("favourite", "favorite"),
    "cart_add": ("cart",),
    "cart_remove": ("remove", "delete"),
    "wishlist_add": ("wishlist", "save"),
    "wishlist_remove": ("wishlist", "remove"),
    "coupon_applied": ("code", "coupon", "promo"),
    "order_placed": ("buy", "order", "purchase", "check out", "checkout"),
    "order_cancelled": ("cancel",),
    "song_played": ("play", "listen", "put on"),
    "song_liked": ("like",),
    "song_unliked": ("unlike", "remove"),
    "playback": ("pause", "resume", "play", "stop"),
    "playlist_add": ("add", "put"),
    "playlist_created": ("playlist",),
    "route_started": ("direction", "route", "navigat"),
    "route_ended": ("end", "stop"),
    "ride_booked": ("ride", "book", "pickup"),
    "ride_cancelled": ("cancel",),
    "place_saved": ("save",),
    "place_unsaved": ("unsave", "remove"),
    "event_created": ("event", "schedule", "create", "add"),
    "event_edited": ("event", "edit", "reschedule", "change", "move", "save"),
    "event_deleted": ("delete", "remove", "cancel"),
    "note_created": ("note",),
    "note_edited": ("note", "edit"),
    "note_pinned": ("pin",),
    "note_deleted": ("delete", "remove", "throw"),
}
KEY_VALUES: dict[str, tuple[str, ...]] = {
    "notifications_changed": ("app",),
    "app_stopped": ("app",),
    "subscription_started": ("product",),
    "message_sent": ("to", "text"),
    "message_deleted": ("text",),
    "conversation_deleted": ("name",),
    "conversation_muted": ("name",),
    "call_started": ("name",),
    "email_sent": ("to", "subject"),
    "email_archived": ("subject",),
    "email_deleted": ("subject",),
    "contact_added": ("first", "last"),
    "contact_edited": ("first", "last"),
    "contact_deleted": ("name",),
    "contact_favourite": ("name",),
    "cart_add": ("item",),
    "cart_remove": ("item",),
    "wishlist_add": ("item",),
    "wishlist_remove": ("item",),
    "coupon_applied": ("code",),
    "order_cancelled": ("id",),
    "song_played": ("song",),
    "song_liked": ("song",),
    "song_unliked": ("song",),
    "playback": ("song",),
    "playlist_add": ("song", "playlist"),
    "playlist_created": ("playlist",),
    "route_started": ("name", "mode"),
    "route_ended": ("name",),
    "ride_booked": ("name", "option"),
    "ride_cancelled": ("name",),
    "place_saved": ("name",),
    "place_unsaved": ("name",),
    "event_created": ("title",),
    "event_edited": ("title",),
    "event_deleted": ("title",),
    "note_created": ("title",),
    "note_edited": ("title",),
    "note_pinned": ("title",),
    "note_deleted": ("title",),
}
SETTING_WORDS: dict[str, tuple[str, ...]] = {
    "wifi": ("wi-fi", "wifi"), "bluetooth": ("bluetooth",), "airplane": ("airplane", "flight"),
    "dark": ("dark",), "dnd": ("do not disturb", "do-not-disturb", "dnd"), "battery_saver": ("battery saver",),
    "location": ("location",), "adaptive_brightness": ("brightness",), "vibrate": ("vibrat",),
    "battery_percent": ("battery percent",), "font": ("font",), "ring_volume": ("ring",),
    "media_volume": ("media",), "device_name": ("name",),
}
_VIEWING = re.compile(r"^(open|show|go to|view|find|search|look up|look at|browse|check|see)\b", re.I)


def _norm(text: Any) -> str:
    return " ".join(re.sub(r"[^\w@.+'#&$:-]+", " ", str(text).casefold()).replace("’", "'").split())


def _has(intent: str, value: Any) -> bool:
    v = _norm(re.sub(r"^(re|fwd):\s*", "", str(value), flags=re.I))
    if not v:
        return True
    i = f" {_norm(intent)} "
    if f" {v} " in i or re.search(rf"(?<![\w]){re.escape(v)}(?![\w])", i):
        return True
    parts = v.split()
    return len(parts) >= 2 and len(parts[0]) >= 3 and parts[0][:1].isalpha() and bool(
        re.search(rf"(?<![\w]){re.escape(parts[0])}(?![\w])", i))


def _state_named(intent: str, value: Any) -> bool:
    i = _norm(intent)
    on = bool(re.search(r"\b(on|enable|activate|start)\b", i))
    off = bool(re.search(r"\b(off|disable|deactivate|stop)\b", i))
    return (on and not off) if value else (off and not on)


@dataclass(frozen=True)
class Verdict:
    correct: bool
    why: str
    effects: tuple[dict, ...]


def names_effect(intent: str, effect: dict, *, last: bool) -> tuple[bool, str]:
    """(whether ``intent`` names the ground-truth ``effect``, why not); ``last``: the path's last effect."""
    kind = effect["kind"]
    i = _norm(intent)
    if kind == "setting_changed":
        words = SETTING_WORDS.get(effect.get("key", ""), (str(effect.get("key", "")).replace("_", " "),))
        if not any(w in i for w in words):
            return False, f"does not name the setting {effect.get('key')!r}"
        if not last:
            return True, ""
        value = effect.get("value")
        if isinstance(value, bool):
            return (True, "") if _state_named(intent, value) else (False, f"does not say {'on' if value else 'off'}")
        return (True, "") if _has(intent, value) else (False, f"does not name the value {value!r}")
    if last:
        words = KIND_WORDS.get(kind, tuple(kind.split("_")))
        if not any(w in i for w in words):
            return False, f"does not say what {kind} did (one of {', '.join(words)})"
    for key in KEY_VALUES.get(kind, ()):
        if not _has(intent, effect.get(key, "")):
            return False, f"does not name {key} = {effect.get(key)!r} of {kind}"
    if last and isinstance(effect.get("value"), bool):  # on / off, pinned / unpinned, muted / unmuted
        if kind == "notifications_changed" and not _state_named(intent, effect["value"]):
            return False, "does not say on or off"
        if kind != "notifications_changed" and not effect["value"] and not re.search(r"\b(off|un\w+|remove)\b", i):
            return False, "does not say it is undone (off, un-, remove)"
    if kind == "order_placed":
        items = [it.get("item", "") for it in effect.get("items", [])]
        missing = [x for x in items if not _has(intent, x)]
        if missing:
            return False, f"does not name the item {missing[0]!r} ordered"
    if kind == "message_sent" and last and not re.search(r"\b(send|text|message|tell)\b", i):
        return False, "does not say a message is sent"
    return True, ""


def judge_intent(intent: str, effects: list[dict] | tuple[dict, ...], screen: dict | None = None) -> Verdict:
    """Apply the rule to an intent and what the replayed path did (``screen``: app name, app
    start screen or not, the screen's args and title — for paths without effects)."""
    effects = tuple(effects)
    if effects:
        for n, eff in enumerate(effects):
            ok, why = names_effect(intent, eff, last=n == len(effects) - 1)
            if not ok:
                return Verdict(False, f"{why} ({eff.get('summary', eff['kind'])})", effects)
        return Verdict(True, f"names {effects[-1].get('summary', effects[-1]['kind'])}", effects)
    if not _VIEWING.match(intent.strip()):
        return Verdict(False, "the path changed nothing, but the intent is not a navigation intent", effects)
    screen = screen or {}
    app = screen.get("app_name", "")
    if app and not _has(intent, app):
        return Verdict(False, f"does not name the app reached ({app})", effects)
    if not screen.get("start", True):
        named = [v for v in screen.get("args", {}).values() if isinstance(v, str) and v and _has(intent, v)]
        title = screen.get("title", "")
        if not named and not (title and _has(intent, title)):
            return Verdict(False, f"does not name the screen reached ({title or screen.get('screen')})", effects)
    return Verdict(True, f"navigation to {app} {screen.get('title', '')}".strip(), effects)


def check(state: TreeState, node_id: int, intent: str) -> Verdict | None:
    """Replay the path to ``node_id`` of a virtual-phone tree and judge ``intent`` (None: the
    tree's task has no template, hence no ground truth)."""
    task = Task.from_dict(state.task)
    root = state.nodes[0].observation or {}
    phone = replay_path(state, node_id, task, root.get("width", 1080), root.get("height", 2400))
    if phone is None:
        return None
    verdict = judge_on(phone, intent)
    phone.close()
    return verdict


def judge_on(phone: Any, intent: str) -> Verdict:
    """Apply the rule to ``intent`` and what a virtual phone did since its reset: its effects, and
    the screen in front (app, start screen or not, the frame's args, the page's title)."""
    effects = list(phone.ground_truth.effects)
    st = phone.ground_truth.state()
    fg = st["fg"]
    stack = st["stacks"].get(fg, [])
    frame = stack[-1] if stack else {"screen": "", "args": {}}
    obs = phone.observe()
    title = next((e.label for e in obs.elements if e.resource_id.rsplit("/", 1)[-1] == "title" and e.label), "")
    screen = {"app_name": APPS[fg].name if fg in APPS and fg != "launcher" else "", "start": len(stack) <= 1
              and not frame.get("overlay"), "screen": frame.get("screen"), "args": dict(frame.get("args") or {}),
              "title": title}
    return judge_intent(intent, effects, screen)


__all__ = ["KEY_VALUES", "KIND_WORDS", "Verdict", "check", "judge_intent", "judge_on", "names_effect"]
