"""The offline agents on hand-built screens, with the real all-MiniLM-L6-v2 embedder."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from m2agents import offline  # noqa: E402
from m2agents.embedding import get_embedder  # noqa: E402
from m2core.actions import Action, equivalent, parse_action  # noqa: E402
from m2core.agents import Candidate, Step  # noqa: E402
from m2core.environment import Observation, UIElement  # noqa: E402

W, H = 1080, 2400


@pytest.fixture(scope="session")
def embedder():
    emb = get_embedder()
    emb.vector("warm up")  # the one model load of the test session
    return emb


def el(bounds, text="", **kw) -> UIElement:
    return UIElement(bounds=bounds, text=text, **kw)


def screen(*elements: UIElement, app: str = "com.m2.maps") -> Observation:
    return Observation(W, H, tuple(elements), app, b"")


def maps_home() -> Observation:
    return screen(
        el((0, 0, 1080, 160), "Maps"),
        el((40, 200, 1040, 320), content_desc="Search here", resource_id="maps:id/search", editable=True,
           clickable=True),
        el((40, 400, 520, 520), "Route", clickable=True),
        el((560, 400, 1040, 520), "Book a ride", clickable=True),
        el((40, 600, 1040, 720), "Saved places", clickable=True),
        el((0, 800, 1080, 2200), scrollable=True, resource_id="maps:id/list"),
        el((40, 820, 1040, 940), "Restaurants nearby", clickable=True),
        el((40, 960, 1040, 1080), "Settings", clickable=True),
    )


def compose_screen(focused: str) -> Observation:
    return screen(
        el((0, 0, 1080, 160), "New message"),
        el((40, 200, 1040, 320), content_desc="To", resource_id="sms:id/to", editable=True, clickable=True,
           focused=focused == "to"),
        el((40, 400, 1040, 900), content_desc="Message", resource_id="sms:id/body", editable=True, clickable=True,
           focused=focused == "body"),
        el((800, 950, 1040, 1070), "Send", clickable=True),
        app="com.m2.messages",
    )


def propose_k(agent, intent, obs, k, history=()):
    prev: list[Candidate] = []
    for _ in range(k):
        prev.append(agent.propose(intent, obs, list(history), prev))
    return prev


# -- InferAgent -------------------------------------------------------------------------
def test_element_matching_the_intent_ranks_first(embedder):
    agent = offline.OfflineInferAgent(embedder=embedder)
    c = agent.propose("Book a ride to the airport", maps_home(), [], [])
    assert c.action is not None and c.action.action == "click"
    assert c.description == "click 'Book a ride'"
    c = agent.propose("Open the Settings of Maps", maps_home(), [], [])
    assert c.description == "click 'Settings'"


def test_candidate_is_a_model_like_tool_call(embedder):
    c = offline.OfflineInferAgent(embedder=embedder).propose("Get a route home", maps_home(), [], [])
    first, *rest = c.raw.splitlines()
    assert first.startswith("Thought: ") and c.thought in first
    assert parse_action(c.raw) == c.action
    assert c.backend == "offline-infer" and c.valid
    assert c.usage.calls == 1 and c.usage.prompt_tokens == 0 and c.usage.latency_s >= 0


def test_k_proposals_are_pairwise_distinct_and_never_repeat_previous(embedder):
    agent = offline.OfflineInferAgent(embedder=embedder)
    obs = maps_home()
    cands = propose_k(agent, "Find a restaurant nearby", obs, 10)
    actions = [c.action for c in cands if c.action is not None]
    assert len(actions) == 10
    for i, a in enumerate(actions):
        for b in actions[:i]:
            assert not equivalent(a, b, obs.elements)


def test_previous_candidates_from_other_backends_are_respected(embedder):
    obs = maps_home()
    # another model proposed tapping "Book a ride" slightly off-centre
    other = Candidate(raw="", action=Action(action="click", coordinate=(600, 410)), backend="qwen")
    c = offline.OfflineInferAgent(embedder=embedder).propose("Book a ride to the airport", obs, [], [other])
    assert c.action is not None and not equivalent(c.action, other.action, obs.elements)


def test_exhausted_screen_gives_an_invalid_candidate(embedder):
    obs = screen(el((0, 0, 1080, 200), "OK", clickable=True), app="com.m2.launcher")
    cands = propose_k(offline.OfflineInferAgent(embedder=embedder), "Press OK", obs, 8)
    assert cands[-1].action is None and cands[-1].error
    valid = [c.action for c in cands if c.action is not None]
    assert all(not equivalent(a, b, obs.elements) for i, a in enumerate(valid) for b in valid[:i])


@pytest.mark.parametrize("policy", ["scored", "random"])
def test_deterministic_given_seed(embedder, policy):
    intent, obs = "Find a restaurant nearby", maps_home()
    a = propose_k(offline.OfflineInferAgent(7, policy=policy, embedder=embedder), intent, obs, 5)
    b = propose_k(offline.OfflineInferAgent(7, policy=policy, embedder=embedder), intent, obs, 5)
    assert [c.raw for c in a] == [c.raw for c in b]


def test_random_policy_seeds_differ_and_cover_several_action_types(embedder):
    obs = compose_screen("body")
    obs = Observation(W, H, obs.elements + (el((0, 1200, 1080, 2200), scrollable=True),), obs.foreground_app, b"")
    kinds: set[str] = set()
    firsts = set()
    for seed in range(12):
        agent = offline.OfflineInferAgent(seed, policy="random", embedder=embedder)
        assert agent.name == "offline-random"
        cands = propose_k(agent, "Send 'hello' to Alice", obs, 3)
        firsts.add(cands[0].raw)
        kinds |= {c.action.action for c in cands if c.action}
    assert {"click", "swipe", "type", "system_button"} <= kinds
    assert len(firsts) > 1


@pytest.mark.parametrize(
    ("focused", "expected"),
    [("to", "Alice Smith"), ("body", "see you at 5")],
)
def test_typing_puts_the_right_value_in_the_focused_field(embedder, focused, expected):
    intent = "Send a message to Alice Smith saying 'see you at 5'"
    c = offline.OfflineInferAgent(embedder=embedder).propose(intent, compose_screen(focused), [], [])
    assert c.action == Action(action="type", text=expected)


def test_typing_extracts_dates_emails_and_numbers():
    intent = offline.parse_intent("Email bob@example.com the invoice for $120 due March 5 at 10:30 am")
    kinds = {v.kind: v.text for v in intent.values}
    assert kinds["email"] == "bob@example.com"
    assert kinds["date"] == "March 5"
    assert kinds["time"] == "10:30 am"
    assert kinds["number"] == "$120"


def test_does_not_retype_text_already_in_the_field(embedder):
    obs = screen(
        el((40, 200, 1040, 320), "pizza", content_desc="Search", editable=True, clickable=True, focused=True),
        el((40, 400, 1040, 520), "Pizza Palace", clickable=True),
    )
    agent = offline.OfflineInferAgent(embedder=embedder)
    for c in propose_k(agent, "Search for 'pizza'", obs, 6):
        assert c.action is None or c.action != Action(action="type", text="pizza")


def test_waits_on_a_loading_screen(embedder):
    obs = screen(el((0, 0, 1080, 160), "Flights"), el((300, 1100, 780, 1200), "Loading…"),
                 el((40, 200, 400, 300), "Deals", clickable=True))
    c = offline.OfflineInferAgent(embedder=embedder).propose("Find flights to Rome", obs, [], [])
    assert c.action is not None and c.action.action == "wait"


def test_opens_a_named_app_missing_from_the_home_screen(embedder):
    obs = screen(el((40, 200, 240, 400), "Clock", clickable=True), el((300, 200, 500, 400), "Photos", clickable=True),
                 app="com.m2.launcher")
    c = offline.OfflineInferAgent(embedder=embedder).propose("Check my balance in the Wallet app", obs, [], [])
    assert c.action == Action(action="open", text="Wallet")
    c = offline.OfflineInferAgent(embedder=embedder).propose("Set an alarm in Clock", obs, [], [])
    assert c.description == "click 'Clock'"


def test_scrolls_when_the_wanted_item_is_not_visible(embedder):
    obs = screen(
        el((0, 0, 1080, 160), "Contacts"),
        el((0, 160, 1080, 2200), scrollable=True, resource_id="contacts:id/list"),
        el((0, 160, 1080, 300), "Aaron Abbot", clickable=True),
        el((0, 300, 1080, 440), "Abby Adams", clickable=True),
        app="com.m2.contacts",
    )
    c = offline.OfflineInferAgent(embedder=embedder).propose("Call Zoe Zimmerman", obs, [], [])
    assert c.action is not None and c.action.action == "swipe"


def test_an_action_that_led_nowhere_is_not_repeated(embedder):
    agent = offline.OfflineInferAgent(embedder=embedder)
    obs, intent = maps_home(), "Book a ride to the airport"
    first = agent.propose(intent, obs, [], [])
    # the tap did nothing: the child node shows the very same screen the step was taken on
    again = agent.propose(intent, obs, [Step(first.action, first.description, observation=obs)], [])
    assert again.action is not None and not equivalent(again.action, first.action, obs.elements)


def test_answers_do_not_depend_on_earlier_calls(embedder):
    """No memory: a step without its screen tells nothing, whatever the agent was asked before."""
    obs, intent = maps_home(), "Book a ride to the airport"
    used = offline.OfflineInferAgent(embedder=embedder)
    first = used.propose(intent, obs, [], [])
    step = Step(first.action, first.description)
    fresh = offline.OfflineInferAgent(embedder=embedder)
    assert used.propose(intent, obs, [step], []).raw == fresh.propose(intent, obs, [step], []).raw


def test_steps_with_observations_make_answers_pure(embedder):
    obs, intent = maps_home(), "Book a ride to the airport"
    first = offline.OfflineInferAgent(embedder=embedder).propose(intent, obs, [], [])
    step = Step(first.action, first.description, observation=obs)
    # two fresh agents, no shared memory: the step's screen alone shows the tap led nowhere
    a = offline.OfflineInferAgent(embedder=embedder).propose(intent, obs, [step], [])
    b = offline.OfflineInferAgent(embedder=embedder).propose(intent, obs, [step], [])
    assert a.raw == b.raw and not equivalent(a.action, first.action, obs.elements)


def test_linear_scorer_and_its_torch_module_agree():
    x = np.random.default_rng(0).normal(size=(5, len(offline.FEATURES))).astype(np.float32)
    lin = offline.LinearScorer()
    np.testing.assert_allclose(offline.TorchScorer(lin.to_torch())(x), lin(x), rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError):
        offline.LinearScorer({"no_such_feature": 1.0})


# -- OrchestraAgent ----------------------------------------------------------------------
def cand(action: Action | None, desc: str = "") -> Candidate:
    return Candidate(raw=desc or "?", action=action, backend="t", description=desc,
                     error=None if action else "did not parse")


def test_merge_groups_equivalent_candidates_and_keeps_invalid_apart(embedder):
    obs = maps_home()
    cands = [
        cand(Action(action="click", coordinate=(200, 450)), "click Route"),
        cand(None),
        cand(Action(action="click", coordinate=(700, 450)), "click Book a ride"),
        cand(Action(action="click", coordinate=(300, 500)), "click Route again"),
        cand(None),
        cand(Action(action="wait", time=1.0)),
        cand(Action(action="wait", time=3.0)),
    ]
    res = offline.OfflineOrchestraAgent(embedder=embedder).merge("Get a route", obs, cands)
    assert res.groups == ((0, 3), (1,), (2,), (4,), (5, 6))
    assert res.usage.calls == 1


def test_choose_picks_the_best_option(embedder):
    obs = maps_home()
    options = [
        cand(Action(action="click", coordinate=(300, 650)), "click 'Saved places'"),
        cand(None),
        cand(Action(action="system_button", button="Back"), "press Back"),
        cand(Action(action="click", coordinate=(700, 450)), "click 'Book a ride'"),
        cand(Action(action="click", coordinate=(5, 2300)), "tap nothing"),
    ]
    orch = offline.OfflineOrchestraAgent(embedder=embedder)
    choice = orch.choose("Book a ride to the airport", obs, [], options)
    assert choice.index == 3 and choice.usage.calls == 1
    # the search ranks by asking again without the winner
    rest = options[:3] + options[4:]
    assert orch.choose("Book a ride to the airport", obs, [], rest).index in (0, 2)


# -- JudgeAgent ---------------------------------------------------------------------------
def sent_screen() -> Observation:
    return screen(
        el((0, 0, 1080, 160), "Messages"),
        el((40, 300, 1040, 420), "Message sent", class_name="android.widget.Toast", package="com.android.systemui"),
        el((40, 450, 1040, 560), "To: Alice Smith"),
        el((40, 600, 1040, 700), "see you at 5"),
        app="com.m2.messages",
    )


def test_judge_recognises_a_confirmation_screen(embedder):
    intent = "Send a message to Alice Smith saying 'see you at 5'"
    history = [Step(Action(action="type", text="see you at 5"), "type 'see you at 5' into 'Message'"),
               Step(Action(action="click", coordinate=(900, 1000)), "click 'Send'")]
    out = offline.OfflineJudgeAgent(embedder=embedder).outcome(intent, sent_screen(), history)
    assert out.status == "success" and out.rationale and out.usage.calls == 1


def test_judge_fails_a_confirmed_form_with_wrong_values(embedder):
    intent = "Send a message to Alice Smith saying 'see you at 5'"
    history = [Step(Action(action="type", text="see you at 6"), "type 'see you at 6' into 'Message'"),
               Step(Action(action="click", coordinate=(900, 1000)), "click 'Send'")]
    obs = screen(el((40, 300, 1040, 420), "Message sent", class_name="android.widget.Toast"),
                 el((40, 450, 1040, 560), "To: Alice Smith"),
                 el((40, 600, 1040, 700), "see you at 6"), app="com.m2.messages")
    assert offline.OfflineJudgeAgent(embedder=embedder).outcome(intent, obs, history).status == "failure"


def test_judge_sees_what_the_last_step_changed(embedder):
    judge = offline.OfflineJudgeAgent(embedder=embedder)
    intent = "Set the font size to Large"
    # (a page of the settings app: an effect in an app the intent does not point at is no success)
    before = screen(el((0, 0, 1080, 160), "Display"), el((0, 200, 1080, 340), "Font size", clickable=True),
                    el((40, 300, 600, 340), "Default"), el((0, 400, 1080, 540), "Dark theme", clickable=True),
                    app="com.android.settings")
    after = screen(*before.elements[:2], el((40, 300, 600, 340), "Large"), before.elements[3],
                   app="com.android.settings")
    tap = Step(Action(action="click", coordinate=(500, 270)), "click 'Large'")
    in_maps = screen(*after.elements)
    assert judge.outcome(intent, in_maps, [Step(tap.action, tap.description, observation=screen(*before.elements))]
                         ).status == "intermediate"
    assert judge.outcome(intent, before, []).status == "intermediate"
    assert judge.outcome(intent, before, [tap]).status == "intermediate"
    # the step's own observation shows what changed …
    with_screen = Step(tap.action, tap.description, observation=before)
    assert judge.outcome(intent, after, [with_screen]).status == "success"
    # … and without it the same screen is not enough (nothing is remembered between calls)
    assert judge.outcome(intent, after, [tap]).status == "intermediate"
    assert offline.OfflineJudgeAgent(embedder=embedder).outcome(intent, after, [with_screen]).status == "success"


def test_judge_calls_an_unrelated_screen_intermediate(embedder):
    judge = offline.OfflineJudgeAgent(embedder=embedder)
    out = judge.outcome("Send a message to Alice Smith saying 'see you at 5'", maps_home(), [])
    assert out.status == "intermediate"


def test_process_reward_is_higher_closer_to_the_intent(embedder):
    judge = offline.OfflineJudgeAgent(embedder=embedder)
    intent = "Send a message to Alice Smith saying 'see you at 5'"
    near = judge.process(intent, compose_screen("body"), [])
    far = judge.process(intent, maps_home(), [])
    assert 0.0 < far.reward < near.reward < 1.0
    assert judge.process(intent, compose_screen("body"), []).logit_valid == near.logit_valid


# -- on the virtual phone ----------------------------------------------------------------------
@pytest.mark.parametrize("template", ["settings.wifi", "settings.dnd", "launcher.open_app"])
def test_greedy_offline_agents_solve_short_phone_tasks(embedder, template):
    tasks = pytest.importorskip("environments.phone.solutions")
    from environments.phone.phone import VirtualPhone

    infer, orchestra, judge = offline.offline_agents()
    task = tasks.instantiate(template, 0)
    phone = VirtualPhone(seed=0)
    obs = phone.reset(task)
    history: list[Step] = []
    for _ in range(2 * task.length + 2):
        if judge.outcome(task.intent, obs, history).status == "success":
            break
        options = propose_k(infer, task.intent, obs, 3, history)
        assert len({c.raw for c in options}) == 3
        pick = options[orchestra.choose(task.intent, obs, history, options).index]
        assert phone.execute(pick.action).ok
        history.append(Step(pick.action, pick.description, observation=obs))
        obs = phone.observe()
    assert judge.outcome(task.intent, obs, history).status == "success"
    assert phone.check(task)


# -- the outcome model's rules on constructed screens ---------------------------------------
def click_at(obs: Observation, label: str) -> Action:
    e = next(e for e in obs.elements if e.clickable and label in (e.text, e.content_desc))
    return Action(action="click", coordinate=e.center)


def songs_list() -> Observation:
    return screen(el((0, 100, 1080, 200), "Music"),
                  el((0, 300, 1080, 440), "Last Dance", clickable=True), el((0, 440, 1080, 500), "Lumen"),
                  el((0, 520, 1080, 660), "City Lights", clickable=True), el((0, 660, 1080, 720), "Nova"),
                  app="com.m2.music")


def player(song: str, artist: str, button: str = "Pause") -> Observation:
    return screen(el((160, 135, 465, 201), "Now playing"), el((48, 524, 332, 592), song),
                  el((48, 634, 400, 675), f"{artist} - 3:50"),
                  el((384, 708, 696, 830), button, clickable=True, resource_id="m:id/play_pause"),
                  app="com.m2.music")


def test_judge_sees_a_song_now_playing(embedder):
    judge = offline.OfflineJudgeAgent(embedder=embedder)
    before = songs_list()
    step = Step(click_at(before, "Last Dance"), "click 'Last Dance'", observation=before)
    assert judge.outcome("Put on Last Dance by Lumen", player("Last Dance", "Lumen"), [step]).status == "success"
    # another song playing is not the intent's effect
    other = Step(click_at(before, "City Lights"), "click 'City Lights'", observation=before)
    assert judge.outcome("Put on Last Dance by Lumen", player("City Lights", "Nova"), [other]).status == "intermediate"
    # pausing is the opposite of playing: "now playing" does not confirm it, Pause → Play does
    playing = player("Last Dance", "Lumen")
    pause = Step(click_at(playing, "Pause"), "click 'Pause'", observation=playing)
    assert judge.outcome("Stop playing Last Dance", playing, [other]).status == "intermediate"
    assert judge.outcome("Stop playing Last Dance", player("Last Dance", "Lumen", "Play"), [pause]).status == "success"


def app_info(on: bool) -> Observation:
    return screen(el((0, 100, 1080, 200), "App info"), el((0, 220, 1080, 300), "Messages"),
                  el((0, 600, 1080, 760), "Notifications", clickable=True, checkable=True, checked=on),
                  el((0, 1000, 1080, 1100), "Force stop", clickable=True), app="com.m2.settings")


def test_judge_sees_a_switch_flipped_along_the_path(embedder):
    judge = offline.OfflineJudgeAgent(embedder=embedder)
    intent = "Stop Messages from sending notifications"
    tap = Step(click_at(app_info(True), "Notifications"), "click 'Notifications'", observation=app_info(True))
    assert judge.outcome(intent, app_info(False), [tap]).status == "success"
    # already off before the path: nothing the path did shows
    idle = Step(click_at(app_info(False), "Force stop"), "click 'Force stop'", observation=app_info(False))
    assert judge.outcome(intent, app_info(False), [idle]).status == "intermediate"
    # the wrong app's switch
    assert judge.outcome("Turn off notifications for Mail", app_info(False), [tap]).status == "intermediate"


def chat(field: str, bubbles: tuple[str, ...]) -> Observation:
    els = [el((0, 100, 1080, 200), "David"), el((900, 2100, 1060, 2220), "Send", clickable=True),
           el((20, 2100, 880, 2220), field, content_desc="Text message", editable=True, clickable=True, focused=True)]
    els += [el((40, 300 + 120 * i, 1040, 400 + 120 * i), b) for i, b in enumerate(bubbles)]
    return screen(*els, app="com.m2.messages")


def test_judge_sees_a_message_delivered_after_send(embedder):
    judge = offline.OfflineJudgeAgent(embedder=embedder)
    intent = "Text David: Don't forget the tickets"
    before = chat("Don't forget the tickets", ("Got the tickets",))
    send = Step(click_at(before, "Send"), "click 'Send'", observation=before)
    after = chat("", ("Got the tickets", "Don't forget the tickets"))
    assert judge.outcome(intent, after, [send]).status == "success"
    # the bubble was there before the path sent anything
    old = chat("Don't forget the tickets", ("Don't forget the tickets",))
    assert judge.outcome(intent, after, [Step(send.action, send.description, observation=old)]).status == "intermediate"
    # a different text sent is not the intent's message
    wrong = chat("Forget the tickets", ("Got the tickets",))
    assert judge.outcome(intent, chat("", ("Got the tickets", "Forget the tickets")),
                         [Step(send.action, send.description, observation=wrong)]).status != "success"


def test_judge_sees_an_item_deleted_from_its_page(embedder):
    judge = offline.OfflineJudgeAgent(embedder=embedder)
    listing = screen(el((0, 100, 1080, 200), "Notes"), el((0, 300, 1080, 440), "Packing list", clickable=True),
                     el((0, 460, 1080, 600), "Workout plan", clickable=True),
                     el((0, 620, 1080, 760), "Gift ideas", clickable=True),
                     app="com.m2.notes")
    dialog = screen(el((100, 1000, 900, 1060), "Delete note?", resource_id="android:id/alertTitle"),
                    el((100, 1080, 900, 1140), "\"Packing list\" will be deleted.", resource_id="android:id/message"),
                    el((600, 1200, 900, 1300), "Delete", clickable=True),
                    el((100, 1200, 400, 1300), "Cancel", clickable=True),
                    app="com.m2.notes")
    after = screen(*(e for e in listing.elements if e.text != "Packing list"), app="com.m2.notes")
    hist = [Step(Action(action="long_press", coordinate=(540, 370), time=1.0), "long press 'Packing list'",
                 observation=listing),
            Step(click_at(dialog, "Delete"), "click 'Delete'", observation=dialog)]
    assert judge.outcome('Throw away the "Packing list" note', after, hist).status == "success"
    # dismissing the dialog deletes nothing
    cancel = hist[:1] + [Step(click_at(dialog, "Cancel"), "click 'Cancel'", observation=dialog)]
    assert judge.outcome('Throw away the "Packing list" note', listing, cancel).status == "intermediate"


def test_judge_wants_the_named_choice_selected(embedder):
    judge = offline.OfflineJudgeAgent(embedder=embedder)

    def route(mode: str) -> Observation:
        return screen(el((0, 100, 1080, 200), "To Lakeside Gym"), el((40, 2130, 1040, 2250), "Start", clickable=True),
                      *(el((40 + 250 * i, 400, 260 + 250 * i, 500), m, clickable=True, checkable=True,
                           checked=m == mode)
                        for i, m in enumerate(("Drive", "Transit", "Walk", "Bike"))), app="com.m2.maps")

    nav = screen(el((0, 100, 1080, 200), "Navigating"), el((0, 300, 1080, 400), "Head north to Lakeside Gym"),
                 el((40, 2130, 1040, 2250), "End navigation", clickable=True), app="com.m2.maps")
    intent = "Start bike directions to Lakeside Gym"
    for mode, want in (("Bike", "success"), ("Drive", "intermediate")):
        start = Step(click_at(route(mode), "Start"), "click 'Start'", observation=route(mode))
        assert judge.outcome(intent, nav, [start]).status == want


def test_process_reward_separates_progress_from_dead_ends(embedder):
    judge = offline.OfflineJudgeAgent(embedder=embedder)
    intent = "Put on Last Dance by Lumen"
    home = screen(el((40, 600, 240, 840), "Music", clickable=True), el((300, 600, 500, 840), "Notes", clickable=True),
                  app="com.m2.launcher")
    good = judge.process(intent, songs_list(),
                         [Step(click_at(home, "Music"), "click 'Music'", observation=home)]).reward
    off = screen(el((0, 100, 1080, 200), "Notes"), el((0, 300, 1080, 440), "Packing list", clickable=True),
                 app="com.m2.notes")
    bad = judge.process(intent, off, [Step(click_at(home, "Notes"), "click 'Notes'", observation=home)]).reward
    nowhere = judge.process(intent, songs_list(), [Step(Action(action="click", coordinate=(540, 150)), "click 'Music'",
                                                        observation=songs_list())]).reward
    assert good > 0.6 and bad < 0.35 and nowhere < 0.35


# -- general GUI patterns, on screens of apps the phone does not have ---------------------------
def _library_card() -> Observation:
    """A member page of a library app: values in rows, captions under them."""
    return screen(el((0, 100, 1080, 200), "Rosa Marin"),
                  el((0, 300, 1080, 480), "Card 77-2031", clickable=True), el((40, 400, 400, 460), "Library card"),
                  el((0, 480, 1080, 660), "12 Quay Road", clickable=True), el((40, 580, 400, 640), "Postal address"),
                  el((0, 660, 1080, 840), "Loans", clickable=True), app="org.example.library")


def _courier_form(text: str = "") -> Observation:
    return screen(el((0, 100, 1080, 200), "New delivery"),
                  el((40, 300, 1040, 420), text, content_desc="Deliver to", resource_id="courier:id/dest",
                     editable=True, clickable=True, focused=True),
                  el((700, 500, 1040, 620), "Order", clickable=True), app="org.example.courier")


def test_a_text_the_intent_asks_to_carry_is_typed_on_another_app(embedder):
    """"Rosa Marin's postal address" names a caption, not a value: the text by that caption on an
    earlier screen is what goes into the courier's field."""
    intent = "Send a parcel to Rosa Marin's postal address with the courier app"
    card = _library_card()
    hist = [Step(Action(action="click", coordinate=(540, 560)), "click 'Rosa Marin'", observation=card),
            Step(Action(action="open", text="Courier"), "open Courier", observation=card)]
    cands = propose_k(offline.OfflineInferAgent(embedder=embedder), intent, _courier_form(), 4, hist)
    typed = [c.action.text for c in cands if c.action is not None and c.action.action == "type"]
    assert "12 Quay Road" in typed
    assert "Card 77-2031" not in typed[:1]  # the other caption is not what the intent names


def test_k_proposals_are_not_all_one_kind_of_move(embedder):
    """Typing each of the intent's values into the one focused field is one kind of move: the K
    proposals keep room for the screen's other moves."""
    obs = screen(el((0, 100, 1080, 200), "Add a plant"),
                 el((40, 300, 1040, 420), "", content_desc="Plant name", editable=True, clickable=True, focused=True),
                 el((40, 450, 1040, 570), "", content_desc="Watering time", editable=True, clickable=True),
                 el((700, 650, 1040, 770), "Save", clickable=True), app="org.example.garden")
    cands = propose_k(offline.OfflineInferAgent(embedder=embedder),
                      "Add a plant named Fern, water it at 7:30 on Monday", obs, 4)
    kinds = [c.action.action for c in cands if c.action is not None]
    assert kinds.count("type") <= 2 and "click" in kinds


def test_the_confirmation_of_what_was_just_asked_ranks_above_dismissing_it(embedder):
    listing = screen(el((0, 100, 1080, 200), "Recipes"), el((0, 300, 1080, 440), "Lemon tart", clickable=True),
                     el((800, 2100, 1040, 2220), "Discard", clickable=True), app="org.example.recipes")
    dialog = screen(el((100, 1000, 900, 1060), "Discard recipe?", resource_id="android:id/alertTitle"),
                    el((600, 1200, 900, 1300), "Discard", clickable=True),
                    el((100, 1200, 400, 1300), "Keep", clickable=True),
                    app="org.example.recipes")
    hist = [Step(click_at(listing, "Discard"), "click 'Discard'", observation=listing)]
    ranked = offline.OfflineInferAgent(embedder=embedder).rank("Discard the Lemon tart recipe", dialog, hist)
    order = [o.target for o, _ in ranked if o.action.action == "click"]
    assert order.index("Discard") < order.index("Keep")


def test_sending_a_form_without_the_intent_s_text_is_a_worse_step(embedder):
    judge = offline.OfflineJudgeAgent(embedder=embedder)
    intent = 'Send a delivery to 12 Quay Road with the note "Leave at the door"'
    sent = screen(el((0, 100, 1080, 200), "Deliveries"), el((0, 300, 1080, 440), "12 Quay Road", clickable=True),
                  app="org.example.courier")
    form = lambda note: screen(el((0, 100, 1080, 200), "New delivery"),  # noqa: E731
                               el((40, 300, 1040, 420), "12 Quay Road", content_desc="Deliver to", editable=True,
                                  clickable=True),
                               el((40, 450, 1040, 570), note, content_desc="Note", editable=True, clickable=True),
                               el((700, 650, 1040, 770), "Send", clickable=True), app="org.example.courier")
    early = [Step(click_at(form(""), "Send"), "click 'Send'", observation=form(""))]
    full = [Step(Action(action="type", text="Leave at the door"), "type 'Leave at the door' into 'Note'",
                 observation=form("")),
            Step(click_at(form("Leave at the door"), "Send"), "click 'Send'", observation=form("Leave at the door"))]
    assert judge.features(intent, sent, early)[offline.JUDGE_FEATURES.index("premature")] > 0  # the note is missing
    assert judge.features(intent, sent, full)[offline.JUDGE_FEATURES.index("premature")] == 0.0


def test_an_intent_naming_a_detail_is_done_only_with_that_detail(embedder):
    """"Rosa Marin's postal address" is done by sending the address the path read, not her name."""
    judge = offline.OfflineJudgeAgent(embedder=embedder)
    intent = "Send Rosa Marin's postal address to Ben"
    card = _library_card()

    def chat(body: str, sent: bool) -> Observation:
        return screen(el((0, 100, 1080, 200), "Ben"),
                      *((el((40, 300, 1040, 400), body),) if sent else ()),
                      el((40, 2000, 800, 2120), "" if sent else body, content_desc="Message", editable=True,
                         clickable=True),
                      el((820, 2000, 1040, 2120), "Send", clickable=True), app="org.example.chat")

    def path(body: str) -> list[Step]:
        return [Step(Action(action="click", coordinate=(540, 560)), "click 'Rosa Marin'", observation=card),
                Step(Action(action="open", text="Chat"), "open Chat", observation=card),
                Step(Action(action="type", text=body), f"type '{body}' into 'Message'", observation=chat("", False)),
                Step(click_at(chat(body, False), "Send"), "click 'Send'", observation=chat(body, False))]

    assert judge.outcome(intent, chat("12 Quay Road", True), path("12 Quay Road")).status == "success"
    assert judge.outcome(intent, chat("Rosa Marin", True), path("Rosa Marin")).status != "success"
