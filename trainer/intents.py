"""Intent generation for the model-in-the-loop (paper, section 3.4 and appendix B.1).

* **basic intents** per app, from the app's home screen: offline, from the screen's element
  labels and simple templates of GUI verbs; with an MLLM (an agent with ``ask()``: the
  OpenAI-compatible or transformers backend), through ``m2core/prompts/intent_basic.txt``;
* **conditional rewriting**: concrete values (dates, places, items, amounts, names) in place
  of the generic ones; offline, values *seen on the app's screens* are substituted;
* **complex intents** that combine two intents or add a condition (offline: joining two
  basic intents; MLLM: ``intent_complex.txt``);
* plus the **failed intents** of earlier stages (the loop passes them in).

Generated intents never read the phone's ground truth: only observations (what an agent
sees).  They become tasks without a template — ``Task(task_id=..., intent=..., app=...)``
— mined like any other intent.
"""

from __future__ import annotations

import hashlib
import json
import random
import re
from dataclasses import dataclass
from typing import Any, Protocol, Sequence

from environments.phone import VirtualPhone, list_apps
from m2agents.offline.screen import is_chrome, is_key, read_screen
from m2core.environment import Observation, Task
from m2core.errors import UsageError
from m2core.prompts import load


class IntentError(UsageError):
    """Intent generation failed in a way the user must fix; one line."""


class Describer(Protocol):
    def ask(self, text: str, observation: Observation | None = None, *,
            max_tokens: int | None = None) -> tuple[str, Any]:
        """The model's answer to ``text`` (with the screenshot of ``observation`` if given) and its usage."""
        ...


@dataclass(frozen=True)
class AppView:
    """What the generator may know of an app: its name and the observations of its home screen."""

    app: str
    home: Observation
    labels: tuple[str, ...]  # clickable element labels, in screen order
    texts: tuple[str, ...]  # other visible texts


def _task_id(stage: str, intent: str, app: str | None) -> str:
    return f"gen-{stage}-" + hashlib.sha256(f"{app}\x00{intent}".encode()).hexdigest()[:10]


def app_views(apps: Sequence[str] | None = None, *, width: int = 1080, height: int = 2400,
              seed: int = 0) -> list[AppView]:
    """The home screen of each app on a fresh virtual phone (observations only)."""
    phone = VirtualPhone(width=width, height=height, seed=seed)
    out = []
    for app in apps or list_apps():
        obs = phone.reset(Task(task_id=f"home-{app}", intent="", app=app))
        scr = read_screen(obs)
        labels = tuple(dict.fromkeys(label.strip() for _, label in scr.clickables if label and label.strip()))
        texts = tuple(dict.fromkeys(e.label.strip() for e in scr.elements  # not the status bar, not the keyboard
                                    if e.label and not e.clickable and len(e.label.strip()) > 1
                                    and not is_chrome(e) and not is_key(e)))
        out.append(AppView(app, obs, labels, texts))
    return out


# -- offline: labels + GUI-verb templates ------------------------------------------------
_AD = re.compile(r"\b(free|off|premium|pro:|sale|ad|sponsored|\d+%)\b", re.I)
_CREATE = re.compile(r"^(new|create|compose|start|add)\b", re.I)
_CHROME = re.compile(r"^(more options|search\b|navigate up|back|menu)", re.I)
_AMOUNT = re.compile(r"^\$?\d+(?:[.,]\d+)?%?$|^\$\d")
_DATE = re.compile(r"\b(monday|tuesday|wednesday|thursday|friday|saturday|sunday|january|february|march|april|may|"
                   r"june|july|august|september|october|november|december)\b", re.I)
_TIME = re.compile(r"^\d{1,2}:\d{2}$")


def _values(views: Sequence[AppView]) -> dict[str, list[str]]:
    """Values seen on the screens, by kind (for conditional rewriting)."""
    vals: dict[str, list[str]] = {"date": [], "time": [], "amount": [], "name": [], "item": []}

    apps = set(list_apps())
    for v in views:
        for t in v.texts + v.labels:
            if _AD.search(t) or _CHROME.match(t) or len(t) > 40:
                continue
            if "?" in t or t in apps:
                continue
            if _DATE.search(t) and re.search(r"\d", t):
                vals["date"].append(t.split(" - ")[-1])
            elif _TIME.match(t):
                vals["time"].append(t)
            elif _AMOUNT.match(t):
                vals["amount"].append(t)
            elif re.fullmatch(r"[A-Z][a-z]+ [A-Z][a-z]+", t):
                vals["name"].append(t)
            elif 1 <= len(t.split()) <= 4 and not t.isupper():
                vals["item"].append(t)
    return {k: list(dict.fromkeys(x)) for k, x in vals.items()}


def _basic_for(view: AppView, rng: random.Random, values: dict[str, list[str]]) -> list[str]:
    app = view.app
    out: list[str] = []
    labels = [lab for lab in view.labels if not _AD.search(lab) and not _CHROME.match(lab) and lab != app]
    for label in labels:
        if _CREATE.match(label):
            noun = _CREATE.sub("", label).strip() or "item"
            value = rng.choice(values["item"] or [noun])
            out.append(f"In {app}, {label.lower()} named '{value}'" if noun != "item" else f"In {app}, {label.lower()}")
            if values["name"] and re.search(r"chat|contact|message|compose|mail", label, re.I):
                out.append(f"In {app}, {label.lower()} with {rng.choice(values['name'])}")
        else:
            verb = rng.choice(("Open", "Show me", "Go to"))
            out.append(f"{verb} {label} in {app}")
    if any(re.search(r"search", lab, re.I) for lab in view.labels):
        pool = values["item"] or labels
        if pool:
            out.append(f"Search for {rng.choice(pool)} in {app}")
    return list(dict.fromkeys(out))


def rewrite(intent: str, values: dict[str, list[str]], rng: random.Random) -> str:
    """Conditional rewriting: add one concrete condition (a date, a time, an amount, a name)
    taken from values seen on the screens."""
    kinds = [k for k in ("date", "time", "amount", "name") if values.get(k)]
    if not kinds:
        return intent
    kind = rng.choice(kinds)
    v = rng.choice(values[kind])
    cond = {"date": f" for {v}", "time": f" at {v}", "amount": f" under {v}", "name": f" for {v}"}[kind]
    return intent + cond


def basic_intents(views: Sequence[AppView], count: int, *, seed: int = 0, stage: str = "basic",
                  describer: Describer | None = None, rewrite_share: float = 0.3) -> list[Task]:
    """``count`` basic intents spread over the apps (round robin), some conditionally rewritten."""
    if count <= 0:
        return []
    rng = random.Random(seed)
    per_app: list[list[str]] = []
    for view in views:
        if describer is not None:
            got = ask_basic(describer, view, max(2, count // max(1, len(views)) + 1))
        else:
            got = _basic_for(view, random.Random(f"{seed}:{view.app}"), _values([view]))
            rng.shuffle(got)
        per_app.append([g for g in got])
    tasks: list[Task] = []
    seen: set[str] = set()
    i = 0
    while len(tasks) < count and any(per_app):
        pool = per_app[i % len(per_app)]
        view = views[i % len(views)]
        i += 1
        if not pool:
            continue
        intent = pool.pop(0)
        if describer is None and rng.random() < rewrite_share:
            intent = rewrite(intent, _values([view]), rng)  # values seen on this app's screens
        if intent in seen:
            continue
        seen.add(intent)
        tasks.append(Task(task_id=_task_id(stage, intent, view.app), intent=intent, app=view.app))
    return tasks


def complex_intents(basics: Sequence[Task], count: int, *, seed: int = 0, stage: str = "complex",
                    describer: Describer | None = None, views: Sequence[AppView] = ()) -> list[Task]:
    """Intents that combine two basic ones (same app first) or add a condition to one."""
    if count <= 0 or not basics:
        return []
    rng = random.Random(seed)
    if describer is not None:
        texts = ask_complex(describer, [b.intent for b in basics], count)
        apps = [b.app for b in basics]
        return [Task(task_id=_task_id(stage, t, apps[i % len(apps)]), intent=t, app=apps[i % len(apps)])
                for i, t in enumerate(texts[:count])]
    by_app = {v.app: _values([v]) for v in views}
    out: list[Task] = []
    seen: set[str] = set()
    tries = 0
    while len(out) < count and tries < 20 * count:
        tries += 1
        a = rng.choice(basics)
        same = [b for b in basics if b.app == a.app and b.intent != a.intent]
        if same and rng.random() < 0.7:
            b = rng.choice(same)
            second = re.sub(rf"\s+in {re.escape(a.app or '')}$|^In {re.escape(a.app or '')}, ", "", b.intent)
            intent = f"{a.intent}, then {second[0].lower() + second[1:]}"
        else:
            intent = rewrite(a.intent, by_app.get(a.app or "", {}), rng)
            if intent == a.intent:
                continue
        if intent in seen:
            continue
        seen.add(intent)
        out.append(Task(task_id=_task_id(stage, intent, a.app), intent=intent, app=a.app))
    return out


# -- MLLM backends -----------------------------------------------------------------------
def _json_list(raw: str, what: str) -> list[str]:
    m = re.search(r"\[.*\]", raw, re.S)
    if not m:
        raise IntentError(f"the {what} answer is not a JSON list: {raw[:80]!r}")
    try:
        items = json.loads(m.group(0))
    except json.JSONDecodeError as err:
        raise IntentError(f"the {what} answer is not valid JSON ({err.msg})") from None
    return [s.strip() for s in items if isinstance(s, str) and s.strip()]


def ask_basic(describer: Describer, view: AppView, count: int) -> list[str]:
    """Up to ``count`` basic intents for the app of ``view``, asked with its home screen."""
    text = load("intent_basic").render(app=view.app, count=count)
    raw, _usage = describer.ask(text, view.home)
    return _json_list(raw, "intent_basic")[:count]


def ask_complex(describer: Describer, intents: Sequence[str], count: int) -> list[str]:
    """Up to ``count`` complex intents composed from the basic ``intents``."""
    text = load("intent_complex").render(intents="\n".join(f"- {i}" for i in intents), count=count)
    raw, _usage = describer.ask(text, None)
    return _json_list(raw, "intent_complex")[:count]


__all__ = ["AppView", "Describer", "IntentError", "app_views", "ask_basic", "ask_complex", "basic_intents",
           "complex_intents", "rewrite"]
