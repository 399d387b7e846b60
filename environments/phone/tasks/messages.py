"""Messages tasks: reply in a thread, start a new chat, delete, mute."""

from __future__ import annotations

from environments.phone.tasks.base import TaskTemplate, norm

TEXTS = ("I'll be there in 10 minutes", "Can we move lunch to 1pm?", "Happy birthday!", "Thanks, see you soon",
         "Don't forget the tickets", "Call me when you land", "Running late, sorry", "Dinner at 8 tonight?")


def threads(state) -> dict:
    """The message threads in ``state``, by contact."""
    return state["data"]["messages"]["threads"]


def sent(state, to: str, text: str) -> bool:
    """Whether a message with ``text`` was sent to ``to``."""
    return any(m["out"] and norm(m["text"]) == norm(text) for m in threads(state).get(to, []))


def _thread_sample(rng, world):
    return {"name": rng.choice(sorted(world["messages"]["threads"])), "text": rng.choice(TEXTS)}


def _send_solve(d, p):
    d.open("Messages")
    d.tap(p["name"])
    d.fill("Text message", p["text"])
    d.tap("Send")


def _new_sample(rng, world):
    names = sorted(p["first"] for p in world["contacts"]["people"] if p["first"] not in world["messages"]["threads"])
    first = rng.choice(names)
    last = next(p["last"] for p in world["contacts"]["people"] if p["first"] == first)
    return {"name": first, "full": f"{first} {last}", "text": rng.choice(TEXTS)}


def _new_solve(d, p):
    d.open("Messages")
    d.tap("Start chat")
    d.fill("To: name or number", p["name"])
    d.tap(p["full"])
    d.fill("Text message", p["text"])
    d.tap("Send")


def _delete_solve(d, p):
    d.open("Messages")
    d.long_press(p["name"])
    d.tap("Delete conversation")
    d.tap("Delete")


def _mute_solve(d, p):
    d.open("Messages")
    d.tap(p["name"])
    d.tap("More options")
    d.tap("Mute notifications")


def _msg_sample(rng, world):
    name = rng.choice(sorted(world["messages"]["threads"]))
    return {"name": name, "text": rng.choice(("Your code is 4512", "Wrong number, sorry", "Ignore my last text"))}


def _msg_setup(data, p):
    data["messages"]["threads"][p["name"]].append({"out": False, "text": p["text"]})


def _msg_solve(d, p):
    d.open("Messages")
    d.tap(p["name"])
    d.long_press(p["text"])
    d.tap("Delete")
    d.tap("Delete")


TEMPLATES = [
    TaskTemplate(
        id="messages.send_message", app="messages",
        phrasings=("Send \"{text}\" to {name}", "Text {name}: {text}", "Reply to {name} saying \"{text}\"",
                   "Message {name} that {text}"),
        sample=_thread_sample, check=lambda s, p: sent(s, p["name"], p["text"]), solve=_send_solve),
    TaskTemplate(
        id="messages.new_message", app="messages",
        phrasings=("Start a new chat with {full} and say \"{text}\"", "Send a new message to {full}: {text}",
                   "Write to {name}, who I haven't texted yet: \"{text}\""),
        sample=_new_sample, check=lambda s, p: sent(s, p["name"], p["text"]), solve=_new_solve),
    TaskTemplate(
        id="messages.delete_conversation", app="messages",
        phrasings=("Delete my conversation with {name}", "Remove the chat with {name}",
                   "Get rid of all messages with {name}"),
        sample=_thread_sample, check=lambda s, p: p["name"] not in threads(s), solve=_delete_solve),
    TaskTemplate(
        id="messages.mute_conversation", app="messages",
        phrasings=("Mute notifications from {name}'s chat", "Mute the conversation with {name}",
                   "I don't want notifications from {name}'s messages"),
        sample=_thread_sample, check=lambda s, p: p["name"] in s["data"]["messages"]["muted"], solve=_mute_solve),
    TaskTemplate(
        id="messages.delete_message", app="messages",
        phrasings=("Delete the message \"{text}\" from {name}", "In my chat with {name}, delete \"{text}\"",
                   "Remove {name}'s message saying {text}"),
        sample=_msg_sample, setup=_msg_setup,
        check=lambda s, p: not any(norm(m["text"]) == norm(p["text"]) for m in threads(s).get(p["name"], [])),
        solve=_msg_solve),
]
