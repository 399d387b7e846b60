"""Mail tasks: compose (with and without Cc), reply, forward, archive."""

from __future__ import annotations

from environments.phone.tasks.base import TaskTemplate, norm, tap_text

SUBJECTS = (("Quick question", "Do you have time for a call tomorrow?"),
            ("Slides for Monday", "I attached the latest version of the slides."),
            ("Holiday photos", "Here are the photos from our trip."),
            ("Lunch next week", "Are you free for lunch on Wednesday?"))
REPLIES = ("Thanks, sounds good!", "I'll get back to you tomorrow.", "Yes, that works for me.")


def mail(state) -> dict:
    """The mail app's data in ``state``."""
    return state["data"]["mail"]


def _sent(state, **want) -> bool:
    return any(all(norm(m[k]) == norm(v) if k != "body_has" else norm(v) in norm(m["body"])
                   for k, v in want.items()) for m in mail(state)["sent"])


def _compose_sample(rng, world):
    a, b = rng.sample(world["contacts"]["people"], 2)
    subject, body = rng.choice(SUBJECTS)
    return {"to": a["email"], "name": a["first"], "cc": b["email"], "subject": subject, "body": body}


def _compose_solve(d, p, cc: bool):
    d.open("Mail")
    d.tap("Compose")
    d.fill("To", p["to"])
    if cc:
        d.fill("Cc", p["cc"])
    d.fill("Subject", p["subject"])
    d.fill("Compose email", p["body"])
    d.tap("Send")


def _mail_sample(rng, world):
    m = rng.choice(world["mail"]["mail"])
    other = rng.choice(world["contacts"]["people"])
    return {"subject": m["subject"], "id": m["id"], "sender": m["from"], "address": m["address"],
            "text": rng.choice(REPLIES), "to": other["email"], "name": other["first"]}


def _reply_solve(d, p):
    d.open("Mail")
    tap_text(d, p["subject"])
    d.tap("Reply")
    d.fill("Compose email", p["text"])
    d.tap("Send")


def _forward_solve(d, p):
    d.open("Mail")
    tap_text(d, p["subject"])
    d.tap("Forward")
    d.fill("To", p["to"])
    d.tap("Send")


def _archive_solve(d, p):
    d.open("Mail")
    tap_text(d, p["subject"])
    d.tap("Archive")


TEMPLATES = [
    TaskTemplate(
        id="mail.send_email", app="mail",
        phrasings=("Email {to} with the subject \"{subject}\" saying: {body}",
                   "Send an email to {to}, subject {subject}, text \"{body}\"",
                   "Write {name} an email ({to}) titled {subject}: {body}"),
        sample=_compose_sample,
        check=lambda s, p: _sent(s, to=p["to"], subject=p["subject"], body=p["body"]),
        solve=lambda d, p: _compose_solve(d, p, False)),
    TaskTemplate(
        id="mail.send_email_cc", app="mail",
        phrasings=("Email {to}, cc {cc}, subject \"{subject}\": {body}",
                   "Send {to} an email about {subject} and copy {cc}; write \"{body}\"",
                   "Compose a mail to {to} with {cc} in Cc, subject {subject}, body: {body}"),
        sample=_compose_sample,
        check=lambda s, p: _sent(s, to=p["to"], cc=p["cc"], subject=p["subject"], body=p["body"]),
        solve=lambda d, p: _compose_solve(d, p, True)),
    TaskTemplate(
        id="mail.reply", app="mail",
        phrasings=("Reply to the email \"{subject}\" with \"{text}\"", "Answer {sender}'s mail about {subject}: {text}",
                   "Respond to \"{subject}\" saying {text}"),
        sample=_mail_sample,
        check=lambda s, p: _sent(s, to=p["address"], subject=f"Re: {p['subject']}", body=p["text"]),
        solve=_reply_solve),
    TaskTemplate(
        id="mail.forward", app="mail",
        phrasings=("Forward the email \"{subject}\" to {to}", "Send {sender}'s mail about {subject} on to {to}",
                   "Forward \"{subject}\" to {name} at {to}"),
        sample=_mail_sample, check=lambda s, p: _sent(s, to=p["to"], subject=f"Fwd: {p['subject']}"),
        solve=_forward_solve),
    TaskTemplate(
        id="mail.archive", app="mail",
        phrasings=("Archive the email \"{subject}\"", "Move {sender}'s mail about {subject} to the archive",
                   "Archive the message titled {subject}"),
        sample=_mail_sample,
        check=lambda s, p: any(m["id"] == p["id"] and m["folder"] == "archive" for m in mail(s)["mail"]),
        solve=_archive_solve),
]
