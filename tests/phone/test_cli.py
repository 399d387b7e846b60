"""``m2 sim`` through click's CliRunner."""

from __future__ import annotations

import json

from click.testing import CliRunner
from PIL import Image

from m2.cli import cli


def run(*args, input=None):
    return CliRunner().invoke(cli, ["sim", *args], input=input)


def test_apps_and_tasks():
    r = run("apps")
    assert r.exit_code == 0 and "Messages" in r.output and "com.m2.maps" in r.output
    r = run("tasks", "--app", "Maps", "--json")
    rows = json.loads(r.output)
    assert r.exit_code == 0 and {"maps.route", "cross.route_to_contact"} <= {x["template"] for x in rows}
    assert all(x["length"] >= 1 and x["intent"] for x in rows)


def test_unknown_app_and_task_list_choices():
    r = run("tasks", "--app", "photoshop")
    assert r.exit_code == 1 and "unknown app 'photoshop'; choose one of:" in r.output
    r = run("play", "nope", "--reference")
    assert r.exit_code == 1 and "unknown task template 'nope'; choose one of: launcher.open_app" in r.output
    assert len(r.output.strip().splitlines()) == 1


def test_shot_writes_a_png(tmp_path):
    out = tmp_path / "start.png"
    r = run("shot", "maps.route", "--seed", "2", "--out", str(out))
    assert r.exit_code == 0, r.output
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size == (1080, 2400)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".shot-")]


def test_play_reference_succeeds():
    r = run("play", "settings.wifi", "--seed", "1", "--reference")
    assert r.exit_code == 0, r.output
    assert "verdict: success" in r.output and "effect: Wi-Fi turned" in r.output


def test_play_actions_from_stdin_lines_and_json_list():
    lines = ('{"action": "open", "text": "Settings"}\n'
             '<tool_call>\n{"name": "mobile_use", "arguments": {"action": "system_button", "button": "Home"}}'
             '\n</tool_call>\n')
    r = run("play", "settings.wifi", "-", input=lines.replace("\n</tool_call>", "</tool_call>").replace(
        "<tool_call>\n", "<tool_call>"))
    assert r.exit_code == 0, r.output
    assert "verdict: fail" in r.output and "com.m2.settings" in r.output
    r = run("play", "settings.wifi", "-", input=json.dumps([{"action": "open", "text": "Settings"}]))
    assert r.exit_code == 0 and "step 1: open app Settings" in r.output


def test_bad_action_line_names_the_line():
    r = run("play", "settings.wifi", "-", input='{"action": "open", "text": "Settings"}\n{"action": "tap"}\n')
    assert r.exit_code == 1
    assert r.output.strip() == ("m2: line 2: unknown action type 'tap'; expected one of click, long_press, swipe, "
                                "type, key, wait, system_button, open, terminate")
    r = run("play", "settings.wifi", "-", input='{"action": "click", "coordinate": [5000, 1]}\n')
    assert r.exit_code == 1 and "line 1:" in r.output and "off the 1080x2400 screen" in r.output
    r = run("play", "settings.wifi")
    assert r.exit_code == 1 and "--reference" in r.output
