"""Music: a song library, live search, a player, likes, playlists (created in a dialog),
sharing a song to Messages or Mail, and a premium upsell."""

from __future__ import annotations

from environments.phone import catalog, ui
from environments.phone.app import App, Ctx

SONGS = {s[0]: {"title": s[0], "artist": s[1], "length": s[2]} for s in catalog.SONGS}


def world(rng, data) -> dict:
    """The music data for a seed: the catalog's songs shuffled, the Workout and Chill playlists, nothing playing."""
    order = sorted(SONGS)
    rng.shuffle(order)
    return {"library": order, "liked": [],
            "playlists": {"Workout": rng.sample(order, 3), "Chill": rng.sample(order, 2)},
            "now": None, "playing": False, "premium": False}


def _song_row(ctx: Ctx, title: str) -> ui.Row:
    s = SONGS[title]
    return ui.Row(title, sub=s["artist"], trailing=s["length"], icon=title[:1], color="pink",
                  on=ui.call("play", song=title), long=ui.overlay("song_menu", song=title), id="song")


def _tabs(selected: str) -> tuple[ui.Tab, ...]:
    return (ui.Tab("Songs", ui.replace("library"), selected == "Songs"),
            ui.Tab("Playlists", ui.replace("playlists"), selected == "Playlists"))


def _mini_player(ctx: Ctx) -> tuple:
    now = ctx.data["now"]
    if not now:
        return ()
    state = "Playing" if ctx.data["playing"] else "Paused"
    return (ui.Row(f"{state}: {now}", sub=SONGS[now]["artist"], icon=">", color="pink", on=ui.push("player"),
                   id="mini_player"),)


def library(ctx: Ctx) -> ui.View:
    """The Songs tab: the Premium banner, every song, the mini player, Search."""
    body = (ui.Banner("Music Premium: no ads", "Try 1 month free", on=ui.push("premium"), color="purple"),
            *(_song_row(ctx, t) for t in ctx.data["library"]))
    return ui.View("Music", body=body, back=False, tabs=_tabs("Songs"), footer=_mini_player(ctx),
                   actions=(ui.IconButton("Search", "S", ui.push("search")),))


def playlists(ctx: Ctx) -> ui.View:
    """The Playlists tab: each playlist, Liked songs, New playlist."""
    rows = tuple(ui.Row(name, sub=f"{len(songs)} songs", icon=name[:1], color="purple",
                        on=ui.push("playlist", name=name), id="playlist")
                 for name, songs in ctx.data["playlists"].items())
    rows += (ui.Row("Liked songs", sub=f"{len(ctx.data['liked'])} songs", icon="L", color="red",
                    on=ui.push("playlist", name="Liked songs"), id="liked"),)
    return ui.View("Playlists", body=rows, back=False, tabs=_tabs("Playlists"), footer=_mini_player(ctx),
                   fab=ui.Button("New playlist", ui.overlay("new_playlist")))


def playlist(ctx: Ctx) -> ui.View:
    """A playlist's songs (or the liked songs)."""
    name = ctx.args["name"]
    songs = ctx.data["liked"] if name == "Liked songs" else ctx.data["playlists"].get(name, [])
    rows = tuple(_song_row(ctx, t) for t in songs)
    return ui.View(name, body=rows or (ui.Text("No songs yet", "caption"),))


def search(ctx: Ctx) -> ui.View:
    """The search screen: the songs whose title or artist contains the query."""
    q = ctx.field("q").strip().casefold()
    hits = [t for t in ctx.data["library"] if q and (q in t.casefold() or q in SONGS[t]["artist"].casefold())]
    return ui.View("Search", header=(ui.Field("q", "Search songs or artists"),),
                   body=tuple(_song_row(ctx, t) for t in hits))


def player(ctx: Ctx) -> ui.View:
    """The player: the song, Previous, Play or Pause, Next, Like, Add to playlist, Share."""
    d = ctx.data
    now = d["now"]
    if now is None:
        return ui.View("Now playing", body=(ui.Text("Nothing is playing", "caption"),))
    s = SONGS[now]
    liked = now in d["liked"]
    return ui.View("Now playing", body=(
        ui.Banner(now, s["artist"], color="pink", id="artwork"),
        ui.Text(now, "title"), ui.Text(f"{s['artist']} - {s['length']}", "caption"),
        ui.Buttons((ui.Button("Previous", ui.call("skip", delta=-1), "outlined", "previous"),
                    ui.Button("Pause" if d["playing"] else "Play", ui.call("toggle_play"), id="play_pause"),
                    ui.Button("Next", ui.call("skip", delta=1), "outlined", "next"))),
        ui.Buttons((ui.Button("Liked" if liked else "Like", ui.call("like", song=now), "outlined", "like"),
                    ui.Button("Add to playlist", ui.overlay("add_to_playlist", song=now), "outlined",
                              "add_to_playlist"),
                    ui.Button("Share", ui.overlay("share", song=now), "outlined", "share"))),
    ))


def premium(ctx: Ctx) -> ui.View:
    """The Music Premium offer: Try it free (or Premium active), Not now."""
    return ui.View("Music Premium", bar_color="purple", body=(
        ui.Text("Ad-free music, offline listening.", "title"),
        ui.Text("1 month free, then $9.99 per month.", "caption"),
        ui.Button("Premium active" if ctx.data["premium"] else "Try it free", ui.call("premium"), id="try_free",
                  enabled=not ctx.data["premium"]),
        ui.Button("Not now", ui.POP, "text", "not_now"),
    ))


def song_menu(ctx: Ctx) -> ui.Menu:
    """A song's long-press menu: Play, (un)like, Add to playlist, Share."""
    s = ctx.args["song"]
    like = "Remove from liked" if s in ctx.data["liked"] else "Like"
    return ui.Menu((("Play", ui.call("play", song=s)), (like, ui.call("like", song=s)),
                    ("Add to playlist", ui.overlay("add_to_playlist", song=s)), ("Share", ui.overlay("share", song=s))))


def add_to_playlist(ctx: Ctx) -> ui.Dialog:
    """The dialog of the playlists to add the song to."""
    s = ctx.args["song"]
    return ui.Dialog("Add to playlist", body=tuple(
        ui.Row(name, sub=f"{len(songs)} songs", on=ui.call("add", song=s, playlist=name), id="playlist_choice")
        for name, songs in ctx.data["playlists"].items()),
        buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),))


def new_playlist(ctx: Ctx) -> ui.Dialog:
    """The dialog that names a new playlist."""
    return ui.Dialog("New playlist", body=(ui.Field("dlg_name", "Playlist name"),),
                     buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"), ui.Button("Create", ui.call("create"),
                                                                                      id="create")))


def share(ctx: Ctx) -> ui.Dialog:
    """The Share via dialog: Messages or Mail."""
    s = ctx.args["song"]
    return ui.Dialog("Share via", body=(
        ui.Row("Messages", icon="M", color="blue", on=ui.call("share_to", song=s, app="messages"), id="share_messages"),
        ui.Row("Mail", icon="M", color="red", on=ui.call("share_to", song=s, app="mail"), id="share_mail")),
        buttons=(ui.Button("Cancel", ui.DISMISS, id="cancel"),))


# -- handlers ---------------------------------------------------------------------------
def play(ctx: Ctx, song: str) -> None:
    """Play ``song``, record it, and open the player."""
    ctx.dismiss()
    ctx.data["now"], ctx.data["playing"] = song, True
    ctx.effect("song_played", f"playing {song}", song=song)
    ctx.push("player")


def toggle_play(ctx: Ctx) -> None:
    """Pause or resume the song playing and record it."""
    d = ctx.data
    d["playing"] = not d["playing"]
    ctx.effect("playback", f"{'resumed' if d['playing'] else 'paused'} {d['now']}", song=d["now"], playing=d["playing"])


def skip(ctx: Ctx, delta: int) -> None:
    """Play the song ``delta`` places away in the library (wrapping round) and record it."""
    d = ctx.data
    lib = d["library"]
    i = (lib.index(d["now"]) + delta) % len(lib) if d["now"] in lib else 0
    d["now"], d["playing"] = lib[i], True
    ctx.effect("song_played", f"playing {lib[i]}", song=lib[i])


def like(ctx: Ctx, song: str) -> None:
    """Like ``song``, or unlike it if liked, and record the effect."""
    ctx.dismiss()
    liked = ctx.data["liked"]
    if song in liked:
        liked.remove(song)
        ctx.effect("song_unliked", f"{song} removed from liked songs", song=song)
    else:
        liked.append(song)
        ctx.effect("song_liked", f"{song} liked", song=song)


def add(ctx: Ctx, song: str, playlist: str) -> None:
    """Add ``song`` to ``playlist`` (recorded unless it is there already)."""
    ctx.dismiss()
    songs = ctx.data["playlists"].setdefault(playlist, [])
    if song not in songs:
        songs.append(song)
        ctx.effect("playlist_add", f"{song} added to {playlist}", song=song, playlist=playlist)
    ctx.toast(f"Added to {playlist}")


def create(ctx: Ctx) -> None:
    """Create the playlist named in the dialog (unless it exists) and record it."""
    name = ctx.field("dlg_name").strip()
    ctx.dismiss()
    if name and name not in ctx.data["playlists"]:
        ctx.data["playlists"][name] = []
        ctx.effect("playlist_created", f"playlist {name} created", playlist=name)


def share_to(ctx: Ctx, song: str, app: str) -> None:
    """Open the compose screen of Messages or Mail with "Listen to … by …"."""
    ctx.dismiss()
    text = f"Listen to {song} by {SONGS[song]['artist']}"
    if app == "messages":
        ctx.launch("messages", "compose", fields={"body": text})
    else:
        ctx.launch("mail", "compose", fields={"subject": song, "body": text})


def premium_handler(ctx: Ctx) -> None:
    """Start the Music Premium trial and record the subscription."""
    ctx.data["premium"] = True
    ctx.effect("subscription_started", "Music Premium trial started", product="Music Premium")


APP = App(
    id="music", name="Music", letter="M", color="pink", start="library",
    screens={"library": library, "playlists": playlists, "playlist": playlist, "search": search, "player": player,
             "premium": premium},
    overlays={"song_menu": song_menu, "add_to_playlist": add_to_playlist, "new_playlist": new_playlist, "share": share},
    handlers={"play": play, "toggle_play": toggle_play, "skip": skip, "like": like, "add": add, "create": create,
              "share_to": share_to, "premium": premium_handler},
    world=world,
)
