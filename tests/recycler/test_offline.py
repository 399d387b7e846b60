"""The offline filter and describer on real virtual-phone paths, the correctness rule, and
the diversity figures."""

from __future__ import annotations

import numpy as np
import pytest

from environments.phone import VirtualPhone, instantiate, list_templates, reference_solution
from evaluation.diversity import IntentSets, dispersion, tsne_plot
from evaluation.recycling import judge_intent, judge_on
from m2agents.offline import OfflineJudgeAgent, element_label
from m2core.actions import Action
from m2core.agents import Step
from m2core.environment import element_at
from recycler.agents import OfflineDescriber, OfflineFilter, make_filter
from recycler.path_reading import CandidatePath, PathStep


def _describe(action, obs) -> str:
    """A step description as the miner writes it ("click 'Wi-Fi'")."""
    if action.action in ("click", "long_press"):
        el = element_at(obs.elements, *action.coordinate)
        lab = (el.label or element_label(el, obs.elements)) if el else ""
        return f"{action.action.replace('_', ' ')} '{lab}'"
    if action.action == "type":
        return f"type '{action.text}'"
    return action.describe()


def reference_path(template: str, seed: int = 0):
    """The reference solution of a task as a trajectory, and the phone after it."""
    task = instantiate(template, seed=seed)
    phone = VirtualPhone()
    obs = [phone.reset(task)]
    steps = []
    for a in reference_solution(task, phone):
        steps.append(PathStep(a, _describe(a, obs[-1])))
        phone.execute(a)
        obs.append(phone.observe())
    return CandidatePath(tuple(steps), tuple(obs)), phone


def tap_path(*labels: str, template: str = "settings.wifi"):
    """From a task's first screen, tap each label in turn (the first tappable element whose label
    is, or starts with, it; "wait" waits 2 s): the trajectory and the phone after it."""
    phone = VirtualPhone()
    obs = [phone.reset(instantiate(template, seed=0))]
    steps = []
    for lab in labels:
        if lab == "wait":
            a = Action(action="wait", time=2.0)
        else:
            hits = [e for e in obs[-1].elements if e.clickable and e.label]
            el = next((e for e in hits if e.label == lab), None) or next(e for e in hits if e.label.startswith(lab))
            a = Action(action="click", coordinate=el.center)
        steps.append(PathStep(a, _describe(a, obs[-1])))
        phone.execute(a)
        obs.append(phone.observe())
    return CandidatePath(tuple(steps), tuple(obs)), phone


@pytest.mark.parametrize("template,intent", [
    ("launcher.open_app", "Open Music"),
    ("settings.bluetooth", "Turn on Bluetooth"),
    ("settings.battery_saver", "Turn off Battery saver for Battery"),
    ("settings.font_size", "Set the font size to Large"),
    ("messages.send_message", 'Send "Don\'t forget the tickets" to David'),
    ("messages.delete_conversation", "Delete the conversation with Priya"),
    ("shop.add_to_cart", "Add Yoga mat to the cart"),
    ("music.like_song", "Like Silver Lining"),
    ("notes.delete_note", "Delete the note Packing list"),
    ("contacts.favourite", "Turn on Favourite for Grace Liu"),
])
def test_the_describer_names_what_a_path_did(template, intent):
    traj, _ = reference_path(template)
    assert OfflineDescriber().describe(traj).intent == intent
    assert OfflineFilter().score(traj).score >= 0.5


@pytest.mark.slow  # fast siblings stay in the fast tier
def test_described_reference_paths_are_correct_by_the_ground_truth_rule():
    """Every template's reference solution: the intents the filter lets through name what the
    phone's ground truth says happened."""
    passed = correct = 0
    wrong = []
    for t in list_templates():
        traj, phone = reference_path(t.id)
        if OfflineFilter().score(traj).score < 0.5:
            continue
        intent = OfflineDescriber().describe(traj).intent
        v = judge_on(phone, intent)
        passed += 1
        correct += v.correct
        if not v.correct:
            wrong.append((t.id, intent, v.why))
    assert passed >= 45
    assert correct / passed >= 0.95, wrong


def test_the_filter_scores_down_what_is_not_worth_keeping():
    traj, _ = reference_path("messages.send_message")
    # stop before the Send: a form still being filled in
    part = CandidatePath(traj.steps[:-1], traj.observations[:-1])
    v = OfflineFilter().score(part)
    assert v.score < 0.5 and "form" in v.rationale
    # a path whose last screen is one it was already on: a loop
    t2, _ = reference_path("settings.wifi")
    assert OfflineFilter().score(t2).score == 0.9
    home = CandidatePath(t2.steps[:1] + (PathStep(t2.steps[0].action, "click 'Settings'"),),
                      (t2.observations[0], t2.observations[1], t2.observations[1]))
    v = OfflineFilter().score(home)
    assert v.score <= 0.15 and "loop" in v.rationale


@pytest.mark.parametrize("labels,passes,why,intent", [
    # a page of an app, named: kept
    (("Settings", "Display"), True, "reaches a page", "Open Display in Settings"),
    (("Shop", "Books"), True, "reaches a page", "Open Books in Shop"),
    # an app brought to the front on a deep page (a banner on the home screen) is named by it
    (("Cloud+",), True, "opens", "Open Cloud+ in Settings"),
    # a dialog waiting for a choice: the action it leads to is not done
    (("Settings", "Display", "Font size"), False, "waits for a choice", None),
    # a field tapped: still the page the shorter path reached
    (("Mail", "Compose", "To"), False, "stayed on the page", None),
    # a "Create …" button that opened its form is no commit: the form is the page reached
    (("Contacts", "Create contact"), True, "reaches a page", "Open Create contact in Contacts"),
    # "Buy now" committed something no screen confirms (the item went into the cart)
    (("Shop", "Throw pillow", "Buy now", "wait"), False, "no screen shows what it did", None),
    # a control that showed a done state, tapped again: the tap undid it (right after the save it
    # would be a loop: the page as it was)
    (("Shop", "Throw pillow", "Save to wishlist", "Add to cart", "Saved to wishlist"), True, "effect",
     "Add Throw pillow to the cart, then remove Throw pillow from wishlist"),
    # a bar saying what already plays opens its page: no effect (a task that starts with a song on)
    (("music.pause", "Music", "Playing:"), True, "reaches a page", "Open Now playing in Music"),
])
def test_the_filter_keeps_what_a_path_reached_and_no_unfinished_or_unseen_action(labels, passes, why, intent):
    template = labels[0] if "." in labels[0] else "settings.wifi"
    traj, phone = tap_path(*labels[template == labels[0]:], template=template)
    v = OfflineFilter().score(traj)
    assert (v.score >= 0.5) == passes and why in v.rationale, v.rationale
    if intent is not None:
        got = OfflineDescriber().describe(traj).intent
        assert got == intent
        assert judge_on(phone, got).correct


def test_model_filter_needs_a_model_backend():
    from miner.config import ConfigError

    with pytest.raises(ConfigError, match="takes no option"):
        make_filter({"backend": "offline", "model": "x"})
    with pytest.raises(ConfigError, match="unknown backend"):
        make_filter({"backend": "nope"})


@pytest.mark.parametrize("intent,effects,screen,ok", [
    ("Turn on Wi-Fi", [{"kind": "setting_changed", "key": "wifi", "value": True}], None, True),
    ("Turn off Wi-Fi", [{"kind": "setting_changed", "key": "wifi", "value": True}], None, False),
    ("Turn on Bluetooth", [{"kind": "setting_changed", "key": "wifi", "value": True}], None, False),
    ('Send "hi" to Rick', [{"kind": "message_sent", "to": "Rick", "text": "hi"}], None, True),
    ('Send "hello" to Rick', [{"kind": "message_sent", "to": "Rick", "text": "hi"}], None, False),
    ("Call Alice", [{"kind": "call_started", "name": "Alice Nguyen"}], None, True),
    ("Like Golden Hour", [{"kind": "song_played", "song": "Golden Hour"},
                          {"kind": "song_liked", "song": "Golden Hour"}], None, True),
    ("Like Golden Hour", [{"kind": "song_played", "song": "Wild Heart"},
                          {"kind": "song_liked", "song": "Golden Hour"}], None, False),
    ("Open Music", [], {"app_name": "Music", "start": True}, True),
    ("Open Music", [], {"app_name": "Mail", "start": True}, False),
    ("Turn on Bluetooth", [], {"app_name": "Settings", "start": True}, False),
    ("Open Alice in Messages", [], {"app_name": "Messages", "start": False, "args": {"name": "Alice"}}, True),
    ("Open Messages", [], {"app_name": "Messages", "start": False, "args": {"name": "Alice"}, "title": "Alice"}, False),
])
def test_the_correctness_rule(intent, effects, screen, ok):
    assert judge_intent(intent, effects, screen).correct is ok


def test_dispersion_and_the_tsne_picture(tmp_path):
    a = np.array([[1.0, 0.0], [1.0, 0.0]])
    b = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    assert dispersion(a) == pytest.approx(0.0) and dispersion(a[:1]) == 0.0
    assert dispersion(b) == pytest.approx((1 + 2 + 1) / 3)
    sets = IntentSets(["Turn on Wi-Fi", "Text David: Don't forget the tickets", "Put on Last Dance by Lumen"],
                      ["Open Music", "Like Golden Hour", "Add Yoga mat to the cart"])
    out = tmp_path / "t.png"
    d = tsne_plot(sets, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert d.original == 3 and d.recycled == 3 and 0 < d.dispersion_original <= 2 and 0 < d.dispersion_all <= 2
    with pytest.raises(ValueError, match="at least 3"):
        tsne_plot(IntentSets(["a"], ["b"]), tmp_path / "u.png")


@pytest.mark.parametrize("labels,intent,status", [
    (("Settings", "Display"), "Open Display in Settings", "success"),
    (("Settings", "Display"), "Show the Display in the Settings app", "success"),
    (("Settings",), "Open Display in Settings", "intermediate"),  # not there yet
    (("Settings", "Display"), "Open Display in Mail", "intermediate"),  # another app
    (("Settings", "Display", "Font size"), "Open Font size in Settings", "intermediate"),  # a dialog covers it
    (("Settings", "Display"), "Open Display in Settings and turn on Dark theme", "intermediate"),  # more asked
])
def test_the_judge_verifies_a_navigation_intent_on_the_page_it_names(labels, intent, status):
    traj, _ = tap_path(*labels)
    history = [Step(action=s.action, description=s.description, observation=traj.observations[i])
               for i, s in enumerate(traj.steps)]
    assert OfflineJudgeAgent().outcome(intent, traj.observations[-1], history).status == status
