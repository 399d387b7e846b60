"""Music tasks: play, like, add to a playlist, create a playlist, pause."""

from __future__ import annotations

from environments.phone import catalog
from environments.phone.tasks.base import TaskTemplate

PLAYLIST_NAMES = ("Road trip", "Focus", "Party mix", "Sunday", "Running", "Dinner")


def music(state) -> dict:
    """The music app's data in ``state``."""
    return state["data"]["music"]


def _song_sample(rng, world):
    title, artist, _ = rng.choice(catalog.SONGS)
    playlists = sorted(world["music"]["playlists"])
    return {"song": title, "artist": artist, "playlist": rng.choice(playlists), "new": rng.choice(PLAYLIST_NAMES),
            "query": rng.choice((title, title.split()[0]))}


def search_song(d, p) -> None:
    """Search for ``p["query"]`` and open ``p["song"]`` among the results."""
    d.tap("Search")
    d.fill("Search songs or artists", p["query"])
    d.tap(p["song"])


def _play_solve(d, p):
    d.open("Music")
    d.tap(p["song"])


def _like_solve(d, p):
    d.open("Music")
    search_song(d, p)
    d.tap("Like")


def _add_sample(rng, world):
    p = _song_sample(rng, world)
    while p["song"] in world["music"]["playlists"][p["playlist"]]:
        p = _song_sample(rng, world)
    return p


def _add_solve(d, p):
    d.open("Music")
    d.long_press(p["song"])
    d.tap("Add to playlist")
    d.tap(p["playlist"])


def _create_solve(d, p):
    d.open("Music")
    d.tap("Playlists")
    d.tap("New playlist")
    d.fill("Playlist name", p["new"])
    d.tap("Create")
    d.tap("Songs")
    d.long_press(p["song"])
    d.tap("Add to playlist")
    d.tap(p["new"])


def _pause_setup(data, p):
    data["music"]["now"], data["music"]["playing"] = p["song"], True


def _pause_solve(d, p):
    d.open("Music")
    d.tap(f"Playing: {p['song']}")
    d.tap("Pause")


TEMPLATES = [
    TaskTemplate(
        id="music.play_song", app="music",
        phrasings=("Play {song}", "Put on {song} by {artist}", "I want to listen to {song}"),
        sample=_song_sample, check=lambda s, p: music(s)["now"] == p["song"] and music(s)["playing"],
        solve=_play_solve),
    TaskTemplate(
        id="music.like_song", app="music",
        phrasings=("Like the song {song}", "Search for {song} and like it", "Add {song} by {artist} to my liked songs"),
        sample=_song_sample, check=lambda s, p: p["song"] in music(s)["liked"], solve=_like_solve),
    TaskTemplate(
        id="music.add_to_playlist", app="music",
        phrasings=("Add {song} to my {playlist} playlist", "Put {song} in the playlist {playlist}",
                   "Save {song} by {artist} to {playlist}"),
        sample=_add_sample, check=lambda s, p: p["song"] in music(s)["playlists"].get(p["playlist"], []),
        solve=_add_solve),
    TaskTemplate(
        id="music.new_playlist_with_song", app="music",
        phrasings=("Create a playlist called {new} and add {song} to it",
                   "Make a new playlist \"{new}\" with {song} in it",
                   "Start a {new} playlist and put {song} by {artist} on it"),
        sample=_song_sample, check=lambda s, p: p["song"] in music(s)["playlists"].get(p["new"], []),
        solve=_create_solve),
    TaskTemplate(
        id="music.pause", app="music",
        phrasings=("Pause the music", "Stop playing {song}", "Pause what's playing in Music"),
        sample=_song_sample, setup=_pause_setup,
        check=lambda s, p: music(s)["now"] == p["song"] and not music(s)["playing"], solve=_pause_solve),
]
