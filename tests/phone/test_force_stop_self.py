"""Settings force-stopping itself from its own App info page (found by the simulated agents'
random detours): the phone falls back to the home screen instead of losing its foreground."""

from environments.phone import VirtualPhone, instantiate
from m2core.actions import Action


def _tap(phone, label, want="clickable"):
    el = next(e for e in phone.elements() if getattr(e, want) and e.label == label)
    action = "long_press" if want == "long_clickable" else "click"
    assert phone.execute(Action(action=action, coordinate=el.center,
                                **({"time": 1.0} if want != "clickable" else {}))).ok


def test_settings_force_stopping_itself_returns_home():
    phone = VirtualPhone(render=False)
    phone.reset(instantiate("settings.dark", seed=0))
    _tap(phone, "Settings", "long_clickable")
    _tap(phone, "App info")
    assert phone.foreground == "settings"
    _tap(phone, "Force stop")
    assert phone.foreground == "launcher"
    assert phone.invariants() == []
    assert phone.observe().elements
