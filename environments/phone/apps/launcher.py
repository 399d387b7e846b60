"""The home screen: app icons (tap to open, long-press for a menu) and a promo card."""

from __future__ import annotations

from environments.phone import ui
from environments.phone.app import App, Ctx

APP_ID = "launcher"
ORDER = ("messages", "contacts", "maps", "shop", "calendar", "music", "notes", "mail", "settings")


def home(ctx: Ctx) -> ui.Home:
    """The home screen: the apps' icons in a fixed order, today's date and the Cloud+ promo card."""
    apps = ctx.apps
    shown = [a for a in ORDER if a in apps] + [a for a in apps if a not in ORDER and a != APP_ID]
    icons = tuple(
        ui.AppIcon(apps[a].name, apps[a].letter, apps[a].color, on=ui.launch(a), long=ui.overlay("icon_menu", app=a))
        for a in shown
    )
    promo = ui.Banner("Cloud+ free for 3 months", "Back up your photos automatically",
                      on=ui.launch("settings", "promo"), color="purple")
    return ui.Home(date=ctx.today, icons=icons, promo=promo)


def icon_menu(ctx: Ctx) -> ui.Menu:
    """An app icon's long-press menu: Open, App info."""
    app = ctx.args["app"]
    return ui.Menu((("Open", ui.launch(app)), ("App info", ui.launch("settings", "app_info", app=app))))


APP = App(id=APP_ID, name="Launcher", letter="L", color="slate", start="home",
          screens={"home": home}, overlays={"icon_menu": icon_menu}, needs=("calendar",))  # the date
