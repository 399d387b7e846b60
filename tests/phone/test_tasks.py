"""Every template: its reference solution passes its check; broken paths do not."""

from __future__ import annotations

import pytest

from environments.phone import TASKS, VirtualPhone, get_task, instantiate, list_templates, reference_solution
from environments.phone.tasks import UnknownTemplate
from m2core.actions import Action

SEEDS = (0, 1, 2)
ALL = [(t, s) for t in TASKS for s in SEEDS]


def _play(task, actions) -> VirtualPhone:
    phone = VirtualPhone()
    phone.reset_state(task)
    for a in actions:
        assert phone.execute(a).ok, a
    return phone


@pytest.mark.parametrize("template,seed", ALL)
def test_reference_solution_passes_and_broken_paths_fail(template, seed):
    task = instantiate(template, seed)
    actions = reference_solution(task)
    assert len(actions) == task.length >= 1
    assert all(a.action != "terminate" for a in actions)
    start = VirtualPhone()
    start.reset_state(task)
    assert not start.check(task), "the task is already done at its start"
    assert _play(task, actions).check(task)
    assert not _play(task, actions[:-1]).check(task), "the solution minus its last step passes"
    detour = actions[:-1] + [Action(action="system_button", button="Back")]
    assert not _play(task, detour).check(task), "a Back instead of the last step passes"


def test_catalogue_size_and_lengths():
    assert len(TASKS) >= 40
    lengths = {t: instantiate(t, 0).length for t in TASKS}
    assert min(lengths.values()) == 1
    assert max(lengths.values()) >= 15
    long = [t for t in TASKS if min(instantiate(t, s).length for s in SEEDS) >= 9]
    assert len(long) >= 10, long
    apps = {get_task(t).app for t in TASKS}
    assert {"shop", "maps", "messages", "contacts", "settings", "calendar", "music", "notes", "mail"} <= apps
    assert sum(1 for t in TASKS.values() if len(t.apps) >= 2) >= 5


def test_intents_are_varied_and_deterministic():
    for tid in TASKS:
        intents = {instantiate(tid, s).intent for s in range(12)}
        assert len(intents) >= 2, tid
        assert instantiate(tid, 5) == instantiate(tid, 5)
    t = instantiate("messages.send_message", 3)
    assert t.task_id == "messages.send_message#s3" and t.template == "messages.send_message" and t.seed == 3
    assert t.params["text"] in t.intent or t.params["name"] in t.intent


def test_reference_solution_follows_the_layout():
    task = instantiate("maps.book_ride", 1)
    small = VirtualPhone(720, 1600, 0)
    big = reference_solution(task)
    little = reference_solution(task, small)
    assert [a.action for a in big] == [a.action for a in little]
    assert any(a.coordinate != b.coordinate for a, b in zip(big, little) if a.coordinate)
    phone = VirtualPhone(720, 1600)
    phone.reset_state(task)
    for a in little:
        assert phone.execute(a).ok
    assert phone.check(task)


def test_distractor_path_leaves_the_task_undone_and_records_effects():
    task = instantiate("maps.route", 0)
    phone = VirtualPhone()
    phone.reset_state(task)
    steps = reference_solution(task)
    # replay up to the place page, then take the "Book a ride" side path instead of "Route"
    route_i = next(i for i, a in enumerate(steps) if a.action == "click" and _label_at(phone, steps, i) == "Route")
    for a in steps[:route_i]:
        phone.execute(a)
    ride = next(e for e in phone.elements() if e.text == "Book a ride")
    phone.execute(Action(action="click", coordinate=ride.center))
    assert phone.observe().screen_text().count("Loading…") == 1
    assert not phone.check(task)
    assert all(e["kind"] != "route_started" for e in phone.ground_truth.effects)


def _label_at(phone, steps, i):
    probe = VirtualPhone()
    probe.reset_state(phone.task)
    for a in steps[:i]:
        probe.execute(a)
    x, y = steps[i].coordinate
    hits = [e for e in probe.elements() if e.clickable and e.contains(x, y)]
    return min(hits, key=lambda e: (e.bounds[2] - e.bounds[0]) * (e.bounds[3] - e.bounds[1])).label


def test_effects_and_check_are_ground_truth_only(phone):
    task = instantiate("messages.send_message", 2)
    obs = phone.reset(task)
    for a in reference_solution(task, phone):
        phone.execute(a)
    eff = phone.ground_truth.effects
    assert eff[-1]["kind"] == "message_sent" and eff[-1]["to"] == task.params["name"]
    assert eff[-1]["text"] == task.params["text"]
    assert phone.ground_truth.log[-1].startswith(f"message sent to {task.params['name']}")
    assert phone.check(task)
    seen = " ".join(f"{e.text} {e.content_desc}" for e in phone.observe().elements) + obs.screen_text()
    assert "message sent to" not in seen


def test_unknown_template_lists_choices():
    with pytest.raises(UnknownTemplate, match="choose one of: launcher.open_app"):
        get_task("nope")
    assert all(t.app == "mail" or "mail" in t.apps for t in list_templates("mail"))


def test_nobodys_address_is_a_places_and_every_task_has_a_solution():
    """A person's, a home's or the shop's address is never a place's (searching it in Maps
    found the place at it instead, and ride_to_contact#s60, route_to_contact#s18 and seven more
    of seeds 0-399 had no reference solution); the rest of a world is what its seed made it."""
    from environments.phone import catalog
    from environments.phone.apps import APPS, build_world

    for seed in range(120):
        world = build_world(seed, APPS)
        addresses = [p["address"] for p in world["contacts"]["people"]]
        addresses += [world["maps"]["home"], world["shop"]["address"]]
        assert not set(addresses) & catalog.PLACE_ADDRESSES, seed
    for template, seed in (("cross.ride_to_contact", 60), ("cross.ride_to_contact", 61),
                           ("cross.route_to_contact", 18), ("cross.route_to_contact", 117)):
        task = instantiate(template, seed=seed)
        phone = VirtualPhone(seed=seed)
        phone.reset(task)
        for action in reference_solution(task, phone):
            phone.execute(action)
        assert phone.check(task), task.task_id
