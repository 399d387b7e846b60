"""What the offline agents read off an intent and a screen: the cases behind the mining fixes of
issue 13 (a number inside a price, an address that named an app, an instruction after a colon,
a free-text field, a detail read on somebody else's page), on hand-built screens."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from m2agents import offline  # noqa: E402
from m2agents.embedding import get_embedder  # noqa: E402
from m2agents.offline.context import Context  # noqa: E402
from m2agents.offline.intent import Value, app_hints, names_word, own_words, parse_intent  # noqa: E402
from m2agents.offline.options import _fit  # noqa: E402
from m2agents.offline.screen import value_in  # noqa: E402
from m2core.actions import Action  # noqa: E402
from m2core.agents import Step  # noqa: E402
from m2core.environment import Observation, UIElement  # noqa: E402

W, H = 1080, 2400


@pytest.fixture(scope="module")
def embedder():
    return get_embedder()


def el(bounds, text="", **kw) -> UIElement:
    return UIElement(bounds=bounds, text=text, **kw)


def screen(*elements: UIElement, app: str) -> Observation:
    return Observation(W, H, tuple(elements), app, b"")


@pytest.mark.parametrize("text, shown", [("qty 1", True), ("1 x", True), ("$1", True), ("$17.99", False),
                                         ("puzzle 1000 pieces", False), ("1,000", False), ("x1", False)])
def test_a_number_is_a_whole_number_on_screen(text, shown):
    assert value_in(Value("1", "number", "", 0), text) is shown


def test_a_number_shows_with_its_thousands_separator():
    assert value_in(Value("1000", "number", "", 0), "1,000 pieces")
    assert value_in(Value("+1 555-0417", "phone", "", 0), "+1 (555) 0417")
    assert not value_in(Value("+1 555-0417", "phone", "", 0), "call 911")


def test_words_inside_an_address_or_a_quote_hint_no_app():
    assert "mail" not in app_hints("Add a contact with the address isla.ward@mail.com")
    assert "mail" in app_hints("Email Isla about the trip")


def test_a_person_s_detail_is_looked_up_where_people_are_kept():
    hints = app_hints("Send Alice Nguyen's email address to Morty by message")
    assert hints["contacts"] == 1.0


@pytest.mark.parametrize("intent, label, named", [
    ("Add Isla Ward to contacts: phone +1 555-0564", "Contacts", True),
    ("Send it by message", "Messages", True),
    ("Set do-not-disturb on", "Notes", False),
    ("Add Notes Pro to the cart", "Notes", False),  # a value's word is no app's name
])
def test_a_one_word_app_the_intent_says(intent, label, named):
    assert names_word(label, own_words(parse_intent(intent))) is named


def test_an_instruction_after_a_colon_is_no_message():
    values = parse_intent("Laura needs Sam's email: message it to them").values
    assert all(v.kind != "phrase" for v in values)
    msg = parse_intent("Text David: Don't forget the tickets").values
    assert any(v.kind == "phrase" and v.text == "Don't forget the tickets" for v in msg)


def test_a_note_named_before_a_conjunction_writes_no_note():
    values = parse_intent("Open the Shopping note and add what it says to my cart").values
    assert not any(v.text.startswith("and ") for v in values)
    assert any(v.text == "buy milk" for v in parse_intent("Make a note saying buy milk").values)


def test_a_message_fits_the_body_and_an_address_the_recipient():
    intent = parse_intent('Send an email to david.kim@example.com, subject Holiday photos, text "Here are the photos."')
    address, subject, body = intent.values
    assert body.kind == "quoted" and "to" not in body.cue.split()  # 'text "…"' names the message, not a recipient
    assert _fit(body, "Compose email", 0.0) > _fit(address, "Compose email", 0.0)
    assert _fit(address, "To", 0.0) > _fit(body, "To", 0.0)
    assert _fit(subject, "Subject", 0.0) > _fit(subject, "To", 0.0)


def contact_page(name: str, email: str) -> Observation:
    return screen(el((0, 0, 1080, 160), name),
                  el((40, 300, 1040, 520), email, clickable=True),  # the row, captioned inside
                  el((60, 310, 400, 380), "Email"),
                  app="com.example.people")


def test_a_detail_is_carried_only_from_its_owner_s_page(embedder):
    intent = "Laura needs Sam Lee's email: send it to her"
    laura = contact_page("Laura Bennett", "laura.bennett@example.com")
    sam = contact_page("Sam Lee", "sam.lee@example.com")
    here = screen(el((0, 0, 1080, 160), "New message"), app="com.example.chat")
    tap = Action(action="click", coordinate=(540, 470))

    def carried(*pages):
        history = [Step(tap, "click", observation=p) for p in pages]
        ctx = Context(intent=parse_intent(intent), screen=offline.read_screen(here), history=history,
                      path=[offline.read_screen(p) for p in pages], embedder=embedder)
        return [v.text for v in ctx.carried()]

    assert carried(laura) == []
    assert carried(laura, sam) == ["sam.lee@example.com"]


@pytest.mark.parametrize("a, b", [("like", "liked"), ("note", "notes"), ("save", "saved"), ("message", "messages"),
                                  ("place", "places"), ("play", "playing")])
def test_a_word_and_its_forms_meet(a, b):
    from m2agents.offline.intent import stem

    assert stem(a) == stem(b)


def test_a_name_right_before_the_colon_is_the_title_of_what_follows():
    values = parse_intent("Write a page Weekly plan: gym, groceries").values
    assert [(v.text, v.cue) for v in values] == [("Weekly plan", "titled"), ("gym, groceries", "saying")]
    # a recipient stays a recipient ("Tell Anna: …"), and the name is not run on into the message
    told = parse_intent("Tell Anna: see you soon").values
    assert [(v.text, v.cue) for v in told] == [("Anna", "tell to"), ("see you soon", "saying")]


def test_an_e_mail_to_a_named_person_is_addressed_from_where_people_are_kept():
    assert app_hints("Send Omar an email about the lease")["contacts"] == 1.0
    assert "contacts" not in app_hints("Send an email to omar@example.com about the lease")
    assert "contacts" not in app_hints("Reply to the email from Omar")


def stepper_page(count: int) -> Observation:
    return screen(el((0, 0, 1080, 160), "Lamp"),
                  el((0, 600, 700, 700), "Guests"), el((980, 620, 1040, 680), str(count)),
                  el((40, 720, 520, 840), "Fewer", clickable=True), el((560, 720, 1040, 840), "More", clickable=True),
                  el((40, 900, 1040, 1020), "Reserve", clickable=True),
                  app="com.example.tables")


@pytest.mark.parametrize("count, more, fewer", [(1, 1.0, -1.0), (3, -1.0, -1.0), (5, -1.0, 1.0)])
def test_a_stepper_moves_toward_the_count_the_intent_asks_for(count, more, fewer):
    infer = offline.OfflineInferAgent(0)
    got = {o.description: o.features for o, _ in infer.rank("Reserve a table for 3 guests", stepper_page(count), [])}
    assert got["click 'More'"]["step"] == more and got["click 'Fewer'"]["step"] == fewer
    # the submit waits until the count is the intent's
    assert got["click 'Reserve'"].get("early_submit", 0.0) == (0.0 if count == 3 else 1.0)


def test_the_apps_back_is_no_match_for_the_intent_s_words():
    page = screen(el((16, 108, 136, 228), content_desc="Navigate up", clickable=True),
                  el((160, 135, 600, 201), "Office"),
                  el((40, 400, 520, 520), "Directions", clickable=True),
                  el((560, 400, 1040, 520), "Share", clickable=True), app="com.example.atlas")
    infer = offline.OfflineInferAgent(0)
    got = {o.description: o.features for o, _ in infer.rank("Navigate to the Office", page, [])}
    up = got["click 'Navigate up'"]
    assert up["nav_up"] == 1.0 and up.get("overlap", 0.0) == 0.0 and up.get("sim", 0.0) == 0.0


def test_a_route_home_must_end_at_home():
    from m2agents.offline.intent import kept_places

    assert [v.text for v in kept_places("Take me home - walk route")] == ["home"]
    assert [v.text for v in kept_places("Get directions to work by bike")] == ["work"]
    assert kept_places("Go to the home screen") == [] and kept_places("Work out at the gym") == []


def test_a_person_named_like_a_word_is_still_a_person():
    assert [v.text for v in parse_intent("Invite Will to Lunch on Friday").values][0] == "Will"
    assert [v.text for v in parse_intent("Text May: running late").values] == ["May", "running late"]
    assert parse_intent("Will you open the door").values == ()


def test_the_full_stop_that_ends_the_intent_ends_its_message():
    assert parse_intent("Reply to Bob saying I'll call you tomorrow.").values[-1].text == "I'll call you tomorrow."
    assert parse_intent("Tell Bob saying hi. Then call him").values[-1].text == "hi"


def test_a_house_number_opens_an_address_and_a_count_stays_a_count():
    values = {v.text: v.kind for v in parse_intent("Ship the parcel to 12 Elm Road").values}
    assert values.get("12 Elm Road") == "name" and "12" not in values
    values = {v.text: v.kind for v in parse_intent("Add 3 Lemons to my basket").values}
    assert values.get("3") == "number"


def test_an_e_mail_s_subject_comes_before_its_dash():
    values = [(v.text, v.kind) for v in parse_intent("Email Priya: Offsite - bring your laptops").values]
    assert ("Offsite", "name") in values and ("bring your laptops", "phrase") in values
    # a text message has no subject: the dash is part of it
    assert ("Hi - running late", "phrase") in [(v.text, v.kind)
                                               for v in parse_intent("Text Bo: Hi - running late").values]


def form(*labels: str) -> Observation:
    return screen(el((0, 0, 1080, 160), "New entry"),
                  *(el((40, 200 + 160 * i, 1040, 320 + 160 * i), "", content_desc=lab, editable=True, clickable=True)
                    for i, lab in enumerate(labels)),
                  el((40, 1500, 1040, 1620), "Save", clickable=True), app="com.example.people")


def best_values(intent: str, page: Observation, embedder) -> dict[str, str]:
    from m2agents.offline.options import value_fits
    from m2agents.offline.screen import field_label

    scr = offline.read_screen(page)
    ctx = Context(intent=parse_intent(intent), screen=scr, history=[], path=[], embedder=embedder)
    return {field_label(e): value_fits(ctx, e)[0][0].text for e in scr.editables}


def test_each_value_goes_to_the_field_it_fits_best(embedder):
    got = best_values("Save Omar Haddad as a contact: employed at Northwind Labs, living at 7 Birch Lane",
                      form("First name", "Last name", "Company", "Street address"), embedder)
    assert got == {"First name": "Omar", "Last name": "Haddad", "Company": "Northwind Labs",
                   "Street address": "7 Birch Lane"}



def _features(intent, page):
    """Each option's features on ``page`` (a path's first screen), by its description."""
    return {o.description: o.features for o, _ in offline.OfflineInferAgent(0).rank(intent, page, [])}

def test_the_person_invited_is_a_guest_not_the_title(embedder):
    got = best_values("Invite Noor to Pottery night", form("Event name", "Invitees"), embedder)
    assert got == {"Event name": "Pottery night", "Invitees": "Noor"}


@pytest.mark.parametrize("intent, destroys", [("Move my dentist visit to Friday", True),
                                              ("Remove the dentist visit", False)])
def test_a_control_that_deletes_is_marked_for_an_intent_that_deletes_nothing(intent, destroys):
    page = screen(el((0, 0, 1080, 160), "Dentist visit"), el((40, 300, 500, 420), "Remove", clickable=True),
                  el((580, 300, 1040, 420), "Change", clickable=True), app="com.example.agenda")
    got = _features(intent, page)
    assert got["click 'Remove'"].get("destroys", 0.0) == float(destroys)
    assert "destroys" not in got["click 'Change'"]


def test_what_a_page_the_intent_points_at_says_is_carried_and_the_next_app_can_be_opened(embedder):
    intent = "Order the thing on my Groceries list from the shop"
    home = screen(el((40, 300, 300, 560), "Lists", clickable=True), el((340, 300, 600, 560), "Shop", clickable=True),
                  el((640, 300, 900, 560), "Clock", clickable=True), app="com.example.launcher")
    lists = screen(el((0, 0, 1080, 160), "Lists"), el((40, 300, 1040, 420), "Groceries", clickable=True),
                   app="com.example.lists")
    page = screen(el((0, 0, 1080, 160), "Groceries"), el((40, 300, 1040, 420), "Get: Oat milk"),
                  el((40, 500, 1040, 620), "Edit", clickable=True), app="com.example.lists")
    history = [Step(Action(action="click", coordinate=(470, 430)), "click 'Lists'", observation=home),
               Step(Action(action="click", coordinate=(540, 360)), "click 'Groceries'", observation=lists)]
    ctx = Context(intent=parse_intent(intent), screen=offline.read_screen(page), history=history,
                  path=[offline.read_screen(home), offline.read_screen(lists)], embedder=embedder)
    assert [v.text for v in ctx.carried()] == ["Oat milk"]
    got = [o.description for o, _ in offline.OfflineInferAgent(0).rank(intent, page, history)]
    assert "open app Shop" in got and "open app Lists" not in got and "open app Clock" not in got


def test_what_an_e_mail_is_about_is_its_subject_to_the_end_of_its_clause():
    values = [(v.text, v.kind) for v in parse_intent(
        "Mail dana@example.org about Budget for Q3 and copy li@example.org").values]
    assert ("Budget for Q3", "name") in values and ("dana@example.org", "email") in values


def test_an_intent_that_updates_something_creates_nothing():
    assert not parse_intent("Omar has a new address: update his card").creates
    assert parse_intent("Add a new card for Omar").creates


def edit_page(held: str) -> Observation:
    return screen(el((0, 0, 1080, 160), "Edit card"),
                  el((40, 300, 1040, 420), held, content_desc="Mobile", editable=True, clickable=True, focused=True),
                  el((940, 320, 1020, 400), "", content_desc="Clear text", clickable=True),
                  el((40, 500, 1040, 620), "", content_desc="Notes", editable=True, clickable=True),
                  el((40, 1500, 1040, 1620), "Save", clickable=True), app="com.example.cards")


def test_text_in_the_way_of_a_value_is_cleared_not_appended_to():
    intent = "Omar's mobile is now +1 555-0199: update his card"
    got = _features(intent, edit_page("+1 555-0100"))
    assert got["click 'Clear text'"]["clear"] == 1.0 and got["click 'Clear text'"]["field_fit"] > 0.5
    assert not any(d.startswith("type ") for d in got)  # typing would append to the old number
    # once the field holds the intent's value whole, nothing more is typed into it
    done = [o.description for o, _ in offline.OfflineInferAgent(0).rank(intent, edit_page("+1 555-0199"), [])]
    assert not any(d.startswith("type ") for d in done) and "click 'Clear text'" in done


@pytest.mark.parametrize("intent, value, kind", [
    ("Start a Weekend playlist and add Blue Sky to it", "Weekend", "name"),
    ("Start a Monday playlist and add Blue Sky to it", "Monday", "name"),  # a day named before what it names
    ("Put Board meeting in the agenda: Friday, 9 June, 10:00", "Friday", "date"),
    ("Compose a mail to ann@example.org, body: Are you in on Thursday?", "Are you in on Thursday?", "phrase")])
def test_what_a_value_is_by_where_it_stands(intent, value, kind):
    assert (value, kind) in [(v.text, v.kind) for v in parse_intent(intent).values]


def test_the_artist_that_says_which_song_is_no_song_of_hers():
    intent = "Put Blue Sky by Nora Vale on my Road trip playlist"
    page = screen(el((0, 0, 1080, 160), "Songs"),
                  el((40, 300, 1040, 420), "", content_desc="Paper Moon", clickable=True, resource_id="x:id/row"),
                  el((60, 310, 600, 360), "Paper Moon"), el((60, 365, 600, 410), "Nora Vale"),
                  el((40, 440, 1040, 560), "", content_desc="Blue Sky", clickable=True, resource_id="x:id/row"),
                  el((60, 450, 600, 500), "Blue Sky"), el((60, 505, 600, 550), "Nora Vale"), app="com.example.tunes")
    got = _features(intent, page)
    rows = {d: f for d, f in got.items() if d.startswith("click")}
    assert any(f.get("value") or f.get("item") for d, f in rows.items() if "Blue Sky" in d)
    assert not any(f.get("item") for d, f in rows.items() if "Paper Moon" in d)


def test_a_value_named_before_what_a_field_is_of_fits_that_field(embedder):
    got = best_values("Start a Weekend playlist and add Blue Sky by Nora Vale to it", form("Playlist name"), embedder)
    assert got == {"Playlist name": "Weekend"}


@pytest.mark.parametrize("intent, creates", [("Book a ride to Omar Haddad's address", False),
                                             ("Create a card for Omar Haddad", True)])
def test_nothing_new_is_made_before_the_detail_it_needs_is_read(intent, creates):
    page = screen(el((0, 0, 1080, 160), "People"), el((40, 300, 1040, 420), "Omar Haddad", clickable=True),
                  el((800, 2100, 1040, 2260), "Create card", clickable=True), app="com.example.people")
    got = _features(intent, page)
    assert got["click 'Create card'"].get("creates", 0.0) == float(creates)


def test_whom_a_thing_is_shared_with_goes_in_the_recipient_field(embedder):
    got = best_values("Share the song Blue Sky with Ada Park by message", form("To", "Text message"), embedder)
    assert got["To"] == "Ada Park"
