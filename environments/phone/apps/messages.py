"""Messages: conversation list, chats with a composer, a new-message screen with suggestions."""

from __future__ import annotations

from environments.phone import catalog, ui
from environments.phone.app import App, Ctx
from environments.phone.apps.contacts import find

DAYS = ("Mon", "Tue", "Wed", "Thu", "Fri", "Sat", "Sun")
SHOWN = 8  # messages shown in a chat (the latest)


def world(rng, data) -> dict:
    """The messages for a seed: conversations with nine contacts, one to four messages each."""
    people = [p["first"] for p in data["contacts"]["people"]]
    names = rng.sample(people, 9)
    threads = {}
    for name in names:
        n = rng.randint(1, 4)
        threads[name] = [{"out": rng.random() < 0.4, "text": rng.choice(catalog.MESSAGE_LINES)} for _ in range(n)]
    return {"threads": threads, "order": names, "muted": [], "when": {n: DAYS[i % 7] for i, n in enumerate(names)}}


def inbox(ctx: Ctx) -> ui.View:
    """The conversation list, latest first: each with its last message, muted mark and day."""
    d = ctx.data
    rows = []
    for name in d["order"]:
        msgs = d["threads"][name]
        last = msgs[-1]["text"] if msgs else "No messages"
        prefix = "You: " if msgs and msgs[-1]["out"] else ""
        rows.append(ui.Row(name, sub=prefix + last, icon=name[:1], color="blue",
                           trailing=("Muted " if name in d["muted"] else "") + d["when"].get(name, "Now"),
                           on=ui.push("chat", name=name), long=ui.overlay("thread_menu", name=name), id="conversation"))
    if not rows:
        rows.append(ui.Text("No conversations yet", "caption"))
    return ui.View("Messages", body=tuple(rows), back=False, fab=ui.Button("Start chat", ui.push("compose")),
                   menu="inbox_menu")


def chat(ctx: Ctx) -> ui.View:
    """A conversation: its last SHOWN messages as bubbles, the composer, Send, Call."""
    name = ctx.args["name"]
    msgs = ctx.data["threads"].get(name, [])
    first = max(0, len(msgs) - SHOWN)
    body = tuple(ui.Bubble(m["text"], m["out"], long=ui.overlay("message_menu", name=name, i=first + i))
                 for i, m in enumerate(msgs[first:]))
    footer = (ui.Field("composer", "Text message", submit=None),
              ui.Button("Send", ui.call("send", to=name), id="send"))
    return ui.View(name, body=body or (ui.Text("Say hello!", "caption"),), footer=footer, menu="chat_menu",
                   actions=(ui.IconButton("Call", "C", ui.call("dial", name=name)),))


def compose(ctx: Ctx) -> ui.View:
    """The new-message screen: To with contact suggestions, the text, Send."""
    q = ctx.field("to").strip().casefold()
    people = ctx.app_data("contacts")["people"]
    matches = [p for p in people if q and (p["first"].casefold().startswith(q) or
                                           f"{p['first']} {p['last']}".casefold().startswith(q))]
    body = tuple(ui.Row(f"{p['first']} {p['last']}", sub=p["phone"], icon=p["first"][:1], color="green",
                        on=ui.call("pick", name=p["first"]), id="suggestion") for p in matches[:6])
    return ui.View("New message", header=(ui.Field("to", "To: name or number"),), body=body,
                   footer=(ui.Field("body", "Text message"), ui.Button("Send", ui.call("send_new"), id="send")))


def thread_menu(ctx: Ctx) -> ui.Menu:
    """A conversation's long-press menu: (un)mute, Delete conversation."""
    name = ctx.args["name"]
    mute = "Unmute" if name in ctx.data["muted"] else "Mute notifications"
    return ui.Menu(((mute, ui.call("mute", name=name)),
                    ("Delete conversation", ui.overlay("confirm_thread", name=name))))


def chat_menu(ctx: Ctx) -> ui.Menu:
    """The chat's overflow menu: (un)mute, View contact, Delete conversation."""
    name = ctx.frame_args["name"]
    mute = "Unmute" if name in ctx.data["muted"] else "Mute notifications"
    return ui.Menu(((mute, ui.call("mute", name=name)), ("View contact", ui.call("view_contact", name=name)),
                    ("Delete conversation", ui.overlay("confirm_thread", name=name))))


def inbox_menu(ctx: Ctx) -> ui.Menu:
    """The inbox's overflow menu: Mark all as read, Settings (the app's info page)."""
    return ui.Menu((("Mark all as read", ui.call("mark_read")),
                    ("Settings", ui.launch("settings", "app_info", app="messages"))))


def message_menu(ctx: Ctx) -> ui.Menu:
    """A message's long-press menu: Copy text, Forward, Delete."""
    a = ctx.args
    return ui.Menu((("Copy text", ui.call("copy", name=a["name"], i=a["i"])),
                    ("Forward", ui.call("forward", name=a["name"], i=a["i"])),
                    ("Delete", ui.overlay("confirm_message", name=a["name"], i=a["i"]))))


def confirm_thread(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks to confirm deleting a conversation."""
    return ui.Dialog("Delete this conversation?", text=f"All messages with {ctx.args['name']} will be deleted.",
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),
                              ui.Button("Delete", ui.call("delete_thread", name=ctx.args["name"]), "danger",
                                        "delete")))


def confirm_message(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks to confirm deleting a message."""
    return ui.Dialog("Delete message?", text="This message will be deleted from this phone.",
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),
                              ui.Button("Delete", ui.call("delete_message", name=ctx.args["name"], i=ctx.args["i"]),
                                        "danger", "delete")))


# -- handlers ---------------------------------------------------------------------------
def _deliver(ctx: Ctx, to: str, text: str) -> None:
    d = ctx.data
    d["threads"].setdefault(to, []).append({"out": True, "text": text})
    if to in d["order"]:
        d["order"].remove(to)
    d["order"].insert(0, to)
    d["when"][to] = "Now"
    ctx.effect("message_sent", f"message sent to {to}: {text}", to=to, text=text)


def send(ctx: Ctx, to: str) -> None:
    """Send the composer's text to ``to`` (a text is required) and clear the composer."""
    text = ctx.field("composer").strip()
    if not text:
        ctx.toast("Type a message first")
        return
    _deliver(ctx, to, text)
    ctx.set_field("composer", "")


def pick(ctx: Ctx, name: str) -> None:
    """Open the chat with the suggested contact ``name``, carrying the draft over."""
    draft = ctx.field("body")
    ctx.replace("chat", name=name)
    if draft:
        ctx.state["stacks"][ctx.app_id][-1]["fields"]["composer"] = draft


def send_new(ctx: Ctx) -> None:
    """Send the new message to a contact or a number typed in To, then show that chat."""
    to, text = ctx.field("to").strip(), ctx.field("body").strip()
    people = ctx.app_data("contacts")["people"]
    match = next((p["first"] for p in people if to.casefold() in
                  (p["first"].casefold(), f"{p['first']} {p['last']}".casefold(), p["phone"])), None)
    if match is None and not to.replace("+", "").replace(" ", "").replace("-", "").isdigit():
        ctx.toast("Choose a recipient")
        return
    if not text:
        ctx.toast("Type a message first")
        return
    _deliver(ctx, match or to, text)
    ctx.replace("chat", name=match or to)


def mute(ctx: Ctx, name: str) -> None:
    """Mute the conversation with ``name``, or unmute it, and record the effect."""
    ctx.dismiss()
    muted = ctx.data["muted"]
    if name in muted:
        muted.remove(name)
    else:
        muted.append(name)
    ctx.effect("conversation_muted", f"conversation with {name} {'muted' if name in muted else 'unmuted'}",
               name=name, value=name in muted)


def delete_thread(ctx: Ctx, name: str) -> None:
    """Delete the conversation with ``name``, record it, and leave the chat if it is open."""
    d = ctx.data
    ctx.dismiss()
    if name in d["threads"]:
        del d["threads"][name]
        d["order"].remove(name)
        ctx.effect("conversation_deleted", f"conversation with {name} deleted", name=name)
    if ctx.frame and ctx.frame["screen"] == "chat":
        ctx.pop()


def delete_message(ctx: Ctx, name: str, i: int) -> None:
    """Delete message ``i`` of the conversation with ``name`` and record it."""
    msgs = ctx.data["threads"].get(name, [])
    ctx.dismiss()
    if 0 <= i < len(msgs):
        m = msgs.pop(i)
        ctx.effect("message_deleted", f"message to/from {name} deleted: {m['text']}", name=name, text=m["text"])


def copy(ctx: Ctx, name: str, i: int) -> None:
    """Copy a message's text (only a toast says so)."""
    ctx.dismiss()
    ctx.toast("Copied to clipboard")


def forward(ctx: Ctx, name: str, i: int) -> None:
    """Open the new-message screen with message ``i``'s text."""
    msgs = ctx.data["threads"].get(name, [])
    ctx.dismiss()
    if 0 <= i < len(msgs):
        ctx.push("compose", fields={"body": msgs[i]["text"]})


def dial(ctx: Ctx, name: str) -> None:
    """Call ``name``: record the call and show "Calling …"."""
    ctx.effect("call_started", f"called {name}", name=name)
    ctx.toast(f"Calling {name}…")


def view_contact(ctx: Ctx, name: str) -> None:
    """Open ``name``'s page in Contacts (a toast if it is no contact)."""
    ctx.dismiss()
    p = find(ctx.app_data("contacts"), name)
    if p is None:
        ctx.toast("Not in your contacts")
    else:
        ctx.launch("contacts", "detail", id=p["id"])


def mark_read(ctx: Ctx) -> None:
    """Mark every conversation as read (only a toast says so)."""
    ctx.dismiss()
    ctx.toast("All conversations marked as read")


APP = App(
    id="messages", name="Messages", letter="M", color="blue", start="inbox",
    needs=("contacts",),
    screens={"inbox": inbox, "chat": chat, "compose": compose},
    overlays={"thread_menu": thread_menu, "chat_menu": chat_menu, "inbox_menu": inbox_menu,
              "message_menu": message_menu, "confirm_thread": confirm_thread, "confirm_message": confirm_message},
    handlers={"send": send, "pick": pick, "send_new": send_new, "mute": mute, "delete_thread": delete_thread,
              "delete_message": delete_message, "copy": copy, "forward": forward, "dial": dial,
              "view_contact": view_contact, "mark_read": mark_read},
    world=world,
)
