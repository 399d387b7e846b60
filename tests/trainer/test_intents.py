"""Intent generation: from observations only, tasks without templates, deterministic."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def views():
    from trainer.intents import app_views

    return app_views()


def test_basic_and_complex_intents(views):
    from environments.phone import list_apps
    from trainer.intents import basic_intents, complex_intents

    basic = basic_intents(views, 12, seed=0)
    assert len(basic) == 12 and len({t.intent for t in basic}) == 12
    assert all(t.template is None and t.app in list_apps() for t in basic)  # mined like any intent, no ground truth
    assert len({t.app for t in basic}) >= 6  # spread over the apps
    labels = {label for v in views for label in v.labels}
    # built from what the home screens show
    assert all(any(label.casefold() in t.intent.casefold() for label in labels) for t in basic)
    assert basic == basic_intents(views, 12, seed=0)
    cx = complex_intents(basic, 5, seed=1, views=views)
    assert len(cx) == 5 and all(len(c.intent) > min(len(b.intent) for b in basic) for c in cx)
    assert all(any(c.intent.startswith(b.intent) for b in basic) for c in cx)


class FakeDescriber:
    """An MLLM stand-in answering the intent prompts (the prompt text is what it checks)."""

    def __init__(self):
        self.prompts = []

    def ask(self, text, observation=None, *, max_tokens=None):
        self.prompts.append((text, observation))
        return '["Book a table for 2 at Cafe Roma on Friday", "Find parks nearby"]', None


def test_mllm_backend_uses_the_prompts(views):
    from trainer.intents import IntentError, basic_intents, complex_intents

    d = FakeDescriber()
    tasks = basic_intents(views[:1], 2, describer=d)
    assert [t.intent for t in tasks] == ["Book a table for 2 at Cafe Roma on Friday", "Find parks nearby"]
    assert views[0].app in d.prompts[0][0] and d.prompts[0][1] is views[0].home
    cx = complex_intents(tasks, 1, describer=d)
    assert "Find parks nearby" in d.prompts[-1][0] and len(cx) == 1

    class Bad(FakeDescriber):
        def ask(self, text, observation=None, *, max_tokens=None):
            return "I cannot help", None

    with pytest.raises(IntentError, match="not a JSON list"):
        basic_intents(views[:1], 2, describer=Bad())
