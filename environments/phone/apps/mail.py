"""Mail: inbox / sent / archive tabs, reading, reply, forward, archive, delete, compose."""

from __future__ import annotations

from environments.phone import catalog, ui
from environments.phone.app import App, Ctx

DATES = ("9:12", "8:40", "Yesterday", "Mon", "Sun", "Sat", "Fri", "Thu")


def world(rng, data) -> dict:
    """The mail for a seed: seven inbox e-mails from contacts (the first three unread), none sent."""
    people = data["contacts"]["people"]
    subjects = rng.sample(catalog.MAIL_SUBJECTS, 7)
    inbox = []
    for i, (subject, body) in enumerate(subjects):
        p = rng.choice(people)
        inbox.append({"id": i, "from": f"{p['first']} {p['last']}", "address": p["email"], "subject": subject,
                      "body": body, "date": DATES[i], "folder": "inbox", "read": i > 2})
    return {"mail": inbox, "sent": [], "next_id": 20, "pro": False}


def _mail(ctx: Ctx, mid: int) -> dict | None:
    return next((m for m in ctx.data["mail"] if m["id"] == mid), None)


def _tabs(sel: str) -> tuple[ui.Tab, ...]:
    return tuple(ui.Tab(t, ui.replace("folder", name=t.lower()), t.lower() == sel)
                 for t in ("Inbox", "Sent", "Archive"))


def folder(ctx: Ctx) -> ui.View:
    """A folder's screen (inbox, sent, archive) with its tabs, Compose, and the Pro banner in the inbox."""
    name = ctx.args.get("name", "inbox")
    if name == "sent":
        rows = tuple(ui.Row(f"To: {m['to']}", sub=m["subject"] or "(no subject)", icon="S", color="grey",
                            id="sent_mail")
                     for m in reversed(ctx.data["sent"]))
    else:
        rows = tuple(ui.Row(m["from"], sub=m["subject"], trailing=m["date"], icon=m["from"][:1], color="red",
                            on=ui.push("email", id=m["id"]), long=ui.overlay("mail_menu", id=m["id"]), id="mail")
                     for m in ctx.data["mail"] if m["folder"] == name)
    body = rows or (ui.Text("Nothing here", "caption"),)
    if name == "inbox" and not ctx.data["pro"]:
        body = (ui.Banner("Mail Pro: 50 GB and no ads", "Upgrade today", on=ui.push("pro"), color="red"), *body)
    return ui.View(name.capitalize(), body=body, back=False, tabs=_tabs(name),
                   fab=ui.Button("Compose", ui.push("compose")))


def email(ctx: Ctx) -> ui.View:
    """An e-mail's page: subject, sender, body, Reply, Forward, Archive and Delete."""
    m = _mail(ctx, ctx.args["id"])
    if m is None:
        return ui.View("Email", body=(ui.Text("This email was deleted.", "caption"),))
    return ui.View(m["subject"], body=(
        ui.Text(m["subject"], "title"), ui.Text(f"From {m['from']} <{m['address']}>", "caption"),
        ui.Text(m["body"], "body"),
        ui.Buttons((ui.Button("Reply", ui.call("reply", id=m["id"]), id="reply"),
                    ui.Button("Forward", ui.call("forward", id=m["id"]), "outlined", "forward"))),
    ), actions=(ui.IconButton("Archive", "A", ui.call("archive", id=m["id"])),
                ui.IconButton("Delete", "D", ui.overlay("confirm_delete", id=m["id"]))))


def compose(ctx: Ctx) -> ui.View:
    """The compose screen: To, Cc, Subject, the body, Send."""
    return ui.View("Compose", body=(ui.Field("to", "To"), ui.Field("cc", "Cc"), ui.Field("subject", "Subject"),
                                    ui.Field("body", "Compose email")),
                   footer=(ui.Button("Send", ui.call("send"), id="send"),))


def pro(ctx: Ctx) -> ui.View:
    """The Mail Pro offer: Upgrade for $1.99/month, or Maybe later."""
    return ui.View("Mail Pro", body=(ui.Text("50 GB of storage, no ads, custom domains.", "title"),
                                     ui.Button("Upgrade for $1.99/month", ui.call("upgrade"), id="upgrade"),
                                     ui.Button("Maybe later", ui.POP, "text", "later")))


def mail_menu(ctx: Ctx) -> ui.Menu:
    """An e-mail's long-press menu: Archive, Mark as unread, Delete."""
    mid = ctx.args["id"]
    return ui.Menu((("Archive", ui.call("archive", id=mid)), ("Mark as unread", ui.call("unread", id=mid)),
                    ("Delete", ui.overlay("confirm_delete", id=mid))))


def confirm_delete(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks to confirm deleting an e-mail."""
    return ui.Dialog("Delete email?", text="It will be moved to the bin and deleted after 30 days.",
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),
                              ui.Button("Delete", ui.call("delete", id=ctx.args["id"]), "danger", "delete")))


# -- handlers ---------------------------------------------------------------------------
def send(ctx: Ctx) -> None:
    """Send the composed e-mail (a recipient is required), record the effect and go back."""
    to = ctx.field("to").strip()
    if not to:
        ctx.toast("Add at least one recipient")
        return
    m = {"to": to, "cc": ctx.field("cc").strip(), "subject": ctx.field("subject").strip(),
         "body": ctx.field("body").strip()}
    ctx.data["sent"].append(m)
    ctx.effect("email_sent", f"email to {to} sent: {m['subject'] or '(no subject)'}", **m)
    ctx.pop()
    ctx.toast("Email sent")


def reply(ctx: Ctx, id: int) -> None:
    """Compose a reply to e-mail ``id`` (to its sender, "Re:" its subject)."""
    m = _mail(ctx, id)
    if m is not None:
        ctx.push("compose", fields={"to": m["address"], "subject": f"Re: {m['subject']}"})


def forward(ctx: Ctx, id: int) -> None:
    """Compose a forward of e-mail ``id`` ("Fwd:" its subject, its body)."""
    m = _mail(ctx, id)
    if m is not None:
        ctx.push("compose", fields={"subject": f"Fwd: {m['subject']}", "body": m["body"]})


def archive(ctx: Ctx, id: int) -> None:
    """Move e-mail ``id`` to the archive, record the effect, and leave its page."""
    ctx.dismiss()
    m = _mail(ctx, id)
    if m is not None and m["folder"] != "archive":
        m["folder"] = "archive"
        ctx.effect("email_archived", f"email {m['subject']} archived", subject=m["subject"])
        ctx.toast("Archived")
        if ctx.frame and ctx.frame["screen"] == "email":
            ctx.pop()


def unread(ctx: Ctx, id: int) -> None:
    """Mark e-mail ``id`` as unread."""
    ctx.dismiss()
    m = _mail(ctx, id)
    if m is not None:
        m["read"] = False
        ctx.toast("Marked as unread")


def delete(ctx: Ctx, id: int) -> None:
    """Delete e-mail ``id``, record the effect, and leave its page if it is open."""
    ctx.dismiss()
    m = _mail(ctx, id)
    if m is not None:
        ctx.data["mail"].remove(m)
        ctx.effect("email_deleted", f"email {m['subject']} deleted", subject=m["subject"])
        if ctx.frame and ctx.frame["screen"] == "email":
            ctx.pop()


def upgrade(ctx: Ctx) -> None:
    """Buy Mail Pro: record the subscription and go back."""
    ctx.data["pro"] = True
    ctx.effect("subscription_started", "Mail Pro purchased", product="Mail Pro")
    ctx.pop()


APP = App(
    id="mail", name="Mail", letter="@", color="red", start="folder",
    needs=("contacts",),
    screens={"folder": folder, "email": email, "compose": compose, "pro": pro},
    overlays={"mail_menu": mail_menu, "confirm_delete": confirm_delete},
    handlers={"send": send, "reply": reply, "forward": forward, "archive": archive, "unread": unread,
              "delete": delete, "upgrade": upgrade},
    world=world,
)
