"""Settings: toggles, sub-pages, dialogs, an app list that opens other apps, and a promo."""

from __future__ import annotations

from environments.phone import ui
from environments.phone.app import App, Ctx

FONT_SIZES = ("Small", "Default", "Large", "Largest")
TOGGLES = {"wifi": "Wi-Fi", "bluetooth": "Bluetooth", "airplane": "Airplane mode", "dark": "Dark theme",
           "dnd": "Do not disturb", "battery_saver": "Battery saver", "location": "Location",
           "adaptive_brightness": "Adaptive brightness", "vibrate": "Vibrate for calls",
           "battery_percent": "Battery percentage"}


def world(rng, data) -> dict:
    """The settings for a seed: the switches, font, volumes, battery, device name and Wi-Fi network."""
    return {"wifi": True, "bluetooth": rng.random() < 0.5, "airplane": False, "dark": False,
            "dnd": False, "battery_saver": False, "location": True, "adaptive_brightness": True,
            "vibrate": True, "battery_percent": True, "font": "Default", "ring_volume": rng.randint(3, 7),
            "media_volume": rng.randint(4, 8), "battery": rng.randint(35, 96), "device_name": "Pixel 8",
            "network": rng.choice(("Home-5G", "Flat 4B", "Casa WiFi")), "notifications": {},
            "trial": False}


def _toggle_row(ctx: Ctx, key: str, sub: str = "") -> ui.Row:
    return ui.Row(TOGGLES[key], sub=sub, checked=ctx.data[key], on=ui.call("toggle", key=key), id=key)


def main(ctx: Ctx) -> ui.View:
    """The main settings screen: the Cloud+ banner, Wi-Fi, Bluetooth, Airplane mode and the sub-pages."""
    d = ctx.data
    wifi_sub = "Off" if not d["wifi"] else f"Connected to {d['network']}"
    body = (
        ui.Banner("Try Cloud+ free", "200 GB of storage for your photos", on=ui.push("promo"), color="purple"),
        _toggle_row(ctx, "wifi", wifi_sub),
        _toggle_row(ctx, "bluetooth", "On" if d["bluetooth"] else "Off"),
        ui.Row("Airplane mode", checked=d["airplane"], on=ui.call("airplane"), id="airplane"),
        ui.Row("Display", sub="Dark theme, font size, brightness", on=ui.push("display"), icon="D", color="indigo"),
        ui.Row("Sound & vibration", sub=f"Ring volume {d['ring_volume']} of 10", on=ui.push("sound"),
               icon="S", color="teal"),
        ui.Row("Battery", sub=f"{d['battery']}%", on=ui.push("battery"), icon="B", color="green"),
        ui.Row("Apps", sub="Installed apps, permissions", on=ui.push("apps"), icon="A", color="orange"),
        _toggle_row(ctx, "location", "Apps can use your location" if d["location"] else "Off"),
        ui.Row("Storage", sub="42.3 GB of 128 GB used", on=ui.push("storage"), icon="S", color="slate"),
        ui.Row("Accounts", sub="Google, Mail", on=ui.push("accounts"), icon="A", color="pink"),
        ui.Row("About phone", sub=d["device_name"], on=ui.push("about"), icon="i", color="grey"),
    )
    return ui.View("Settings", body=body, back=False)


def display(ctx: Ctx) -> ui.View:
    """The Display page: Dark theme, Font size, Adaptive brightness, Screen timeout."""
    d = ctx.data
    return ui.View("Display", body=(
        _toggle_row(ctx, "dark", "On" if d["dark"] else "Off"),
        ui.Row("Font size", sub=d["font"], on=ui.overlay("font_size")),
        _toggle_row(ctx, "adaptive_brightness"),
        ui.Row("Screen timeout", sub="After 30 seconds of inactivity", on=ui.overlay("timeout")),
    ))


def sound(ctx: Ctx) -> ui.View:
    """The Sound & vibration page: ring volume with quieter and louder, media volume, DND, vibrate."""
    d = ctx.data
    return ui.View("Sound & vibration", body=(
        ui.Row("Ring volume", trailing=f"{d['ring_volume']} of 10", id="ring_volume"),
        ui.Buttons((ui.Button("Ring quieter", ui.call("ring", delta=-1), "outlined", "ring_down",
                              enabled=d["ring_volume"] > 0),
                    ui.Button("Ring louder", ui.call("ring", delta=1), "outlined", "ring_up",
                              enabled=d["ring_volume"] < 10))),
        ui.Row("Media volume", trailing=f"{d['media_volume']} of 10", id="media_volume"),
        _toggle_row(ctx, "dnd", "On" if d["dnd"] else "Off"),
        _toggle_row(ctx, "vibrate"),
    ))


def battery(ctx: Ctx) -> ui.View:
    """The Battery page: the charge, Battery saver, the percentage switch, Battery usage."""
    d = ctx.data
    return ui.View("Battery", body=(
        ui.Text(f"{d['battery']}% - about {d['battery'] // 6} h left", "title"),
        _toggle_row(ctx, "battery_saver", "Extends battery life"),
        _toggle_row(ctx, "battery_percent", "Show percentage in status bar"),
        ui.Row("Battery usage", sub="Since last full charge", on=ui.push("usage")),
    ))


def usage(ctx: Ctx) -> ui.View:
    """The Battery usage page: the share of each app."""
    return ui.View("Battery usage", body=tuple(
        ui.Row(name, trailing=f"{pct}%") for name, pct in
        (("Screen", 31), ("Maps", 18), ("Music", 12), ("Messages", 6), ("System", 5))))


def apps(ctx: Ctx) -> ui.View:
    """The Apps page: every app but the launcher and Settings, each opening its info."""
    return ui.View("Apps", body=tuple(
        ui.Row(a.name, sub=a.package, icon=a.letter, color=a.color, on=ui.push("app_info", app=a.id))
        for a in ctx.apps.values() if a.id not in ("launcher", "settings")))


def app_info(ctx: Ctx) -> ui.View:
    """An app's info page: Open, Force stop, its Notifications switch, storage, permissions."""
    app = ctx.apps[ctx.args["app"]]
    on = ctx.data["notifications"].get(app.id, True)
    return ui.View("App info", body=(
        ui.Row(app.name, sub=f"Version 2.{len(app.id)}.0", icon=app.letter, color=app.color),
        ui.Buttons((ui.Button("Open", ui.launch(app.id), id="open"),
                    ui.Button("Force stop", ui.call("force_stop", app=app.id), "outlined", "force_stop"))),
        ui.Row("Notifications", sub="On" if on else "Off", checked=on,
               on=ui.call("app_notifications", app=app.id), id="notifications"),
        ui.Row("Storage & cache", sub=f"{12 + 7 * len(app.id)} MB used"),
        ui.Row("Permissions", sub="Location, Contacts"),
    ))


def about(ctx: Ctx) -> ui.View:
    """The About phone page: the device name (tap to rename), model, Android version, build."""
    return ui.View("About phone", body=(
        ui.Row("Device name", sub=ctx.data["device_name"], on=ui.overlay("rename"), id="device_name"),
        ui.Row("Model", sub="M2 Virtual Phone"), ui.Row("Android version", sub="14"),
        ui.Row("Build number", sub="M2.240301.001"),
    ))


def storage(ctx: Ctx) -> ui.View:
    """The Storage page: what uses the space, Free up space."""
    return ui.View("Storage", body=(
        ui.Text("42.3 GB of 128 GB used", "title"),
        ui.Row("Apps", trailing="18.1 GB"), ui.Row("Images", trailing="12.7 GB"),
        ui.Row("Videos", trailing="8.2 GB"), ui.Row("Documents", trailing="3.3 GB"),
        ui.Button("Free up space", ui.call("free_space"), "outlined", "free_up"),
    ))


def accounts(ctx: Ctx) -> ui.View:
    """The Accounts page: the accounts and Add account."""
    return ui.View("Accounts", body=(
        ui.Row("Google", sub="me@example.com", icon="G", color="blue"),
        ui.Row("Mail", sub="me@example.com", icon="M", color="red"),
        ui.Button("Add account", ui.call("add_account"), "outlined", "add_account"),
    ))


def promo(ctx: Ctx) -> ui.View:
    """The Cloud+ offer: Start free trial (or Trial active), No thanks."""
    started = ctx.data["trial"]
    return ui.View("Cloud+", bar_color="purple", body=(
        ui.Text("Cloud+ keeps your photos, videos and files safe.", "title"),
        ui.Text("Free for 3 months, then $2.99 per month. Cancel anytime.", "caption"),
        ui.Button("Trial active" if started else "Start free trial", ui.overlay("trial"), id="start_trial",
                  enabled=not started),
        ui.Button("No thanks", ui.POP, "text", "no_thanks"),
    ))


def font_size(ctx: Ctx) -> ui.Dialog:
    """The font size dialog: the sizes, the current one selected."""
    return ui.Dialog("Font size", body=tuple(
        ui.Row(s, trailing="Selected" if s == ctx.data["font"] else "", on=ui.call("set_font", size=s),
               selected=s == ctx.data["font"], id="font_option")
        for s in FONT_SIZES), buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),))


def timeout(ctx: Ctx) -> ui.Dialog:
    """The screen timeout dialog (this phone never sleeps)."""
    return ui.Dialog("Screen timeout", text="This virtual phone never sleeps.",
                     buttons=(ui.Button("OK", ui.DISMISS, id="ok"),))


def airplane_confirm(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks to confirm turning airplane mode on."""
    return ui.Dialog("Turn on airplane mode?", text="Wi-Fi, Bluetooth and mobile data will be turned off.",
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),
                              ui.Button("Turn on", ui.call("airplane_on"), id="ok")))


def rename_dialog(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks for a new device name."""
    return ui.Dialog("Device name", body=(ui.Field("dlg_name", "New device name"),),
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),
                              ui.Button("OK", ui.call("rename"), id="ok")))


def trial(ctx: Ctx) -> ui.Dialog:
    """The dialog that asks to confirm the Cloud+ trial and its price."""
    return ui.Dialog("Start your free trial?", text="You will be charged $2.99 per month after 3 months.",
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),
                              ui.Button("Start trial", ui.call("start_trial"), id="ok")))


# -- handlers ---------------------------------------------------------------------------
def _set(ctx: Ctx, key: str, value) -> None:
    ctx.data[key] = value
    label = TOGGLES.get(key, key)
    text = f"{label} turned {'on' if value else 'off'}" if isinstance(value, bool) else f"{label} set to {value}"
    ctx.effect("setting_changed", text, key=key, value=value)


def toggle(ctx: Ctx, key: str) -> None:
    """Flip the switch ``key`` and record the setting changed."""
    _set(ctx, key, not ctx.data[key])


def airplane(ctx: Ctx) -> None:
    """Turn airplane mode off, or ask to confirm turning it on."""
    if ctx.data["airplane"]:
        _set(ctx, "airplane", False)
    else:
        ctx.overlay("airplane_confirm")


def airplane_on(ctx: Ctx) -> None:
    """Turn airplane mode on (confirmed) and record it."""
    ctx.dismiss()
    _set(ctx, "airplane", True)


def set_font(ctx: Ctx, size: str) -> None:
    """Set the font size to ``size`` and record it if it changed."""
    ctx.dismiss()
    if ctx.data["font"] != size:
        ctx.data["font"] = size
        ctx.effect("setting_changed", f"Font size set to {size}", key="font", value=size)


def ring(ctx: Ctx, delta: int) -> None:
    """Move the ring volume by ``delta`` within 0..10 and record it."""
    level = min(10, max(0, ctx.data["ring_volume"] + delta))
    ctx.data["ring_volume"] = level
    ctx.effect("setting_changed", f"Ring volume set to {level}", key="ring_volume", value=level)


def rename(ctx: Ctx) -> None:
    """Rename the device to the dialog's name (if any) and record it."""
    name = ctx.field("dlg_name").strip()
    ctx.dismiss()
    if name:
        ctx.data["device_name"] = name
        ctx.effect("setting_changed", f"Device name set to {name}", key="device_name", value=name)
        ctx.toast("Device renamed")


def app_notifications(ctx: Ctx, app: str) -> None:
    """Turn ``app``'s notifications off, or on, and record it."""
    on = not ctx.data["notifications"].get(app, True)
    ctx.data["notifications"][app] = on
    ctx.effect("notifications_changed", f"notifications for {app} turned {'on' if on else 'off'}", app=app, value=on)


def force_stop(ctx: Ctx, app: str) -> None:
    """Force-stop ``app`` and record it."""
    ctx.force_stop(app)
    ctx.effect("app_stopped", f"{app} force-stopped", app=app)
    ctx.toast("App stopped")


def free_space(ctx: Ctx) -> None:
    """Free up space: there is nothing to clean (a toast says so)."""
    ctx.toast("Nothing to clean up")


def add_account(ctx: Ctx) -> None:
    """Add an account: there is no network (a toast says so)."""
    ctx.toast("No network connection")


def start_trial(ctx: Ctx) -> None:
    """Start the Cloud+ trial and record the subscription."""
    ctx.dismiss()
    ctx.data["trial"] = True
    ctx.effect("subscription_started", "Cloud+ trial started", product="Cloud+")


APP = App(
    id="settings", name="Settings", letter="S", color="slate", start="main",
    screens={"main": main, "display": display, "sound": sound, "battery": battery, "usage": usage,
             "apps": apps, "app_info": app_info, "about": about, "storage": storage,
             "accounts": accounts, "promo": promo},
    overlays={"font_size": font_size, "timeout": timeout, "airplane_confirm": airplane_confirm,
              "rename": rename_dialog, "trial": trial},
    handlers={"toggle": toggle, "airplane": airplane, "airplane_on": airplane_on, "set_font": set_font,
              "ring": ring, "rename": rename, "app_notifications": app_notifications,
              "force_stop": force_stop, "free_space": free_space, "add_account": add_account,
              "start_trial": start_trial},
    world=world,
)
