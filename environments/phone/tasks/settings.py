"""Settings tasks: toggles, dialogs, sub-pages, a stepper, a rename dialog."""

from __future__ import annotations

from environments.phone.tasks.base import TaskTemplate, norm

_APPS = {"Maps": "maps", "Shop": "shop", "Music": "music", "Mail": "mail", "Calendar": "calendar",
         "Messages": "messages", "Notes": "notes", "Contacts": "contacts"}
_DEVICE_NAMES = ("Kitchen phone", "Work phone", "Travel Pixel", "Sam's phone", "Demo device", "Blue phone")


def _settings(state) -> dict:
    return state["data"]["settings"]


def _toggle(key: str, label: str, where: tuple[str, ...], phrasings: tuple[str, ...]) -> TaskTemplate:
    def sample(rng, world):
        on = rng.random() < 0.5
        return {"on": on, "state": "on" if on else "off"}

    def setup(data, p):
        data["settings"][key] = not p["on"]

    def solve(d, p):
        d.open("Settings")
        for page in where:
            d.tap(page)
        d.tap(label)

    return TaskTemplate(id=f"settings.{key}", app="settings", phrasings=phrasings, sample=sample,
                        check=lambda s, p: _settings(s)[key] == p["on"], solve=solve, setup=setup)


def _airplane_solve(d, p):
    d.open("Settings")
    d.tap("Airplane mode")
    d.tap("Turn on")


def _font_sample(rng, world):
    return {"size": rng.choice(("Small", "Large", "Largest"))}


def _font_solve(d, p):
    d.open("Settings")
    d.tap("Display")
    d.tap("Font size")
    d.tap(p["size"])


def _ring_sample(rng, world):
    start = rng.randint(2, 8)
    target = min(10, max(0, start + rng.choice((-3, -2, -1, 1, 2, 3, 4))))
    return {"start": start, "level": target}


def _ring_setup(data, p):
    data["settings"]["ring_volume"] = p["start"]


def _ring_solve(d, p):
    d.open("Settings")
    d.tap("Sound & vibration")
    diff = p["level"] - p["start"]
    for _ in range(abs(diff)):
        d.tap("Ring louder" if diff > 0 else "Ring quieter")


def _rename_sample(rng, world):
    return {"name": rng.choice(_DEVICE_NAMES)}


def _rename_solve(d, p):
    d.open("Settings")
    d.tap("About phone")
    d.tap("Device name")
    d.fill("New device name", p["name"])
    d.tap("OK")


def _notif_sample(rng, world):
    return {"app": rng.choice(sorted(_APPS))}


def _notif_solve(d, p):
    d.open("Settings")
    d.tap("Apps")
    d.tap(p["app"])
    d.tap("Notifications")


TEMPLATES = [
    _toggle("wifi", "Wi-Fi", (), ("Turn Wi-Fi {state}", "Switch {state} Wi-Fi", "Can you turn the Wi-Fi {state}?",
                                  "Set Wi-Fi to {state} in Settings")),
    _toggle("bluetooth", "Bluetooth", (), ("Turn Bluetooth {state}", "Switch Bluetooth {state}",
                                           "Please turn {state} Bluetooth")),
    _toggle("dark", "Dark theme", ("Display",), ("Turn dark theme {state}", "Switch the display's dark theme {state}",
                                                  "I want dark mode {state}")),
    _toggle("dnd", "Do not disturb", ("Sound & vibration",), ("Turn Do not disturb {state}",
                                                              "Switch {state} Do Not Disturb",
                                                              "Set do-not-disturb {state}")),
    _toggle("battery_saver", "Battery saver", ("Battery",), ("Turn battery saver {state}",
                                                             "Switch the battery saver {state}",
                                                             "Set Battery saver to {state}")),
    TaskTemplate(
        id="settings.airplane_mode", app="settings",
        phrasings=("Turn on airplane mode", "Switch the phone to airplane mode", "Enable flight mode"),
        sample=lambda rng, w: {}, check=lambda s, p: _settings(s)["airplane"], solve=_airplane_solve),
    TaskTemplate(
        id="settings.font_size", app="settings",
        phrasings=("Set the font size to {size}", "Change the text size to {size}", "Make the font size {size}"),
        sample=_font_sample, check=lambda s, p: _settings(s)["font"] == p["size"], solve=_font_solve),
    TaskTemplate(
        id="settings.ring_volume", app="settings",
        phrasings=("Set the ring volume to {level}", "Change ring volume to {level} out of 10",
                   "Make the ringer volume {level}"),
        sample=_ring_sample, setup=_ring_setup, check=lambda s, p: _settings(s)["ring_volume"] == p["level"],
        solve=_ring_solve),
    TaskTemplate(
        id="settings.rename_device", app="settings",
        phrasings=("Rename this phone to \"{name}\"", "Change the device name to {name}",
                   "Set the phone's name to {name} in About phone"),
        sample=_rename_sample, check=lambda s, p: norm(_settings(s)["device_name"]) == norm(p["name"]),
        solve=_rename_solve),
    TaskTemplate(
        id="settings.app_notifications", app="settings",
        phrasings=("Turn off notifications for {app}", "Stop {app} from sending notifications",
                   "Disable {app} notifications in Settings"),
        sample=_notif_sample, check=lambda s, p: _settings(s)["notifications"].get(_APPS[p["app"]], True) is False,
        solve=_notif_solve),
]
