"""The virtual ADB device's shell commands: what adbd's ``sh`` runs on the virtual phone.

Each ``cmd_NAME(device, args, stdin) -> Result`` answers one command as Android's does
(output, error text, exit status): ``input tap/swipe/text/keyevent``, ``screencap -p``,
``wm size``, ``dumpsys display|window|activity``, ``uiautomator dump``, ``am
start|force-stop|broadcast``, ``monkey``, ``pm clear|list|path``, ``ime``, ``settings``,
``getprop``, ``echo``, ``cat``, ``rm``, ``ls``, ``sleep``.  :data:`COMMANDS` maps the names;
the command line itself is parsed by :mod:`environments.phone.adbd.sh`.
"""

from __future__ import annotations

import base64
import binascii
import json
import struct
import time
from typing import Callable

from environments.adb import keys
from environments.adb.keys import PROVISION_ACTION
from environments.phone.adbd.interfaces import ShellDevice
from environments.phone.adbd.sh import Result
from m2core.actions import Action, ActionError
from m2core.environment import Task
from m2core.uitree import to_uiautomator_xml

SOURCES = {"keyboard", "dpad", "touchscreen", "mouse", "touchpad", "stylus", "trackball", "joystick", "gamepad",
           "touchnavigation", "rotaryencoder"}
DEFAULT_DUMP = "/sdcard/window_dump.xml"


def answer(text: str, status: int = 0) -> Result:
    """A command's answer on stdout, with its exit status."""
    return Result(stdout=text.encode("utf-8"), status=status)


def failure(text: str, status: int = 1) -> Result:
    """A command's error on stderr, with its exit status."""
    return Result(stderr=text.encode("utf-8"), status=status)


class Usage(Exception):
    """A command used wrongly: its message goes to stderr, exit status 1."""


# -- commands ---------------------------------------------------------------------------
def _int(v: str, what: str) -> int:
    try:
        return int(round(float(v)))
    except ValueError:
        raise Usage(f"Error: {what} {v!r} is not a number") from None


def cmd_input(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``input [SOURCE] tap|swipe|draganddrop|text|keyevent|press ...``: a touch, a swipe or keys on the phone."""
    source = None
    if args and args[0] in SOURCES:
        source, args = args[0], args[1:]
    if len(args) >= 2 and args[0] == "-d":
        args = args[2:]
    if not args:
        raise Usage("Usage: input [<source>] [-d DISPLAY_ID] <command> [<arg>...]")
    cmd, rest = args[0], args[1:]
    if cmd == "tap" and len(rest) == 2:
        dev.act(Action(action="click", coordinate=(_int(rest[0], "x"), _int(rest[1], "y"))))
    elif cmd in ("swipe", "draganddrop") and len(rest) in (4, 5):
        x1, y1, x2, y2 = (_int(v, "coordinate") for v in rest[:4])
        ms = _int(rest[4], "duration") if len(rest) == 5 else 300
        if (x1, y1) == (x2, y2):  # how a long press is said over adb
            dev.act(Action(action="long_press", coordinate=(x1, y1), time=min(ms, 60000) / 1000))
        else:
            dev.act(Action(action="swipe", coordinate=(x1, y1), coordinate2=(x2, y2)))
    elif cmd == "text" and rest:
        text = keys.decode_input_text(rest[0])
        if source == "keyboard" and len(text) == 1:
            dev.act(Action(action="key", text=text))
        elif text.strip():
            dev.act(Action(action="type", text=text))
    elif cmd in ("keyevent", "press") and (rest or cmd == "press"):
        codes = [a for a in rest if not a.startswith("--")] or (["23"] if cmd == "press" else [])
        for code in codes:
            _keyevent(dev, code, source)
    elif cmd in ("roll", "motionevent", "keycombination", "scroll"):
        pass  # accepted; nothing on the virtual phone responds to these
    else:
        raise Usage(f"Error: Unknown command: {cmd}" if cmd not in ("tap", "swipe", "text", "keyevent")
                     else f"Error: Invalid arguments for command: {cmd}")
    return Result()


def _keyevent(dev: ShellDevice, code_text: str, source: str | None) -> None:
    code = int(code_text) if code_text.isdigit() else keys.keycode(code_text)
    if code is None:
        raise Usage(f"Error: Unknown keycode: {code_text}")
    if source is None and code in keys.BUTTONS_BY_CODE:
        dev.act(Action(action="system_button", button=keys.BUTTONS_BY_CODE[code]))
        return
    name = keys.NAMES_BY_CODE.get(code)
    if name is not None and name.strip():
        dev.act(Action(action="key", text=name))


def cmd_screencap(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``screencap [-p] [FILE]``: the screen as PNG (or raw RGBA), on stdout or into a file."""
    png = "-p" in args
    paths = [a for a in args if not a.startswith("-")]
    lay = dev.phone.layout()
    if png or (paths and paths[-1].endswith(".png")):
        data = dev.phone.renderer.encode(lay.ops)
        if dev.faults.take("truncated_png", " ".join(["screencap", *args])):
            data = data[: len(data) // 2]
    else:  # raw: width, height, format (RGBA_8888), colour space, then pixels
        im = dev.phone.renderer.paint(lay.ops).convert("RGBA")
        data = struct.pack("<4I", im.width, im.height, 1, 0) + im.tobytes()
    if paths:
        dev.files[paths[-1]] = data
        return Result()
    return Result(stdout=data)


def cmd_wm(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``wm size|density``: the display's size and density."""
    if args[:1] == ["size"]:
        return answer(f"Physical size: {dev.phone.width}x{dev.phone.height}\n")
    if args[:1] == ["density"]:
        return answer("Physical density: 420\n")
    raise Usage("usage: wm [size|density] ...")


def cmd_dumpsys(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``dumpsys display|window|activity|input_method``: what Android's services report, for the phone now."""
    w, h = dev.phone.width, dev.phone.height
    what = args[0] if args else ""
    if what == "display":
        return answer(
            "DISPLAY MANAGER (dumpsys display)\n  mOnlyCode=false\n  mDefaultDisplayDefaultColorMode=0\n"
            "  mViewports=[DisplayViewport{type=INTERNAL, valid=true, isActive=true, displayId=0, uniqueId='local:0', "
            f"physicalPort=0, orientation=0, logicalFrame=Rect(0, 0 - {w}, {h}), physicalFrame=Rect(0, 0 - {w}, {h}), "
            f"deviceWidth={w}, deviceHeight={h}}}]\n"
            f"  DisplayDeviceInfo{{\"Built-in Screen\": uniqueId=\"local:0\", {w} x {h}, modeId 1, density 420, "
            "rotation 0}\n    mCurrentOrientation=0\n")
    activity = dev.activity_of(dev.phone.foreground)
    if what == "window":
        return answer(
            "WINDOW MANAGER WINDOWS (dumpsys window windows)\n"
            f"  Window #0 Window{{7f3a2c1 u0 {activity}}}:\n    mDisplayId=0 rootTaskId=1 mSession=Session{{}}\n"
            f"  mCurrentFocus=Window{{7f3a2c1 u0 {activity}}}\n"
            f"  mFocusedApp=ActivityRecord{{5b1e9d0 u0 {activity} t7}}\n")
    if what == "activity":
        return answer(
            "ACTIVITY MANAGER ACTIVITIES (dumpsys activity activities)\n"
            f"    mResumedActivity: ActivityRecord{{5b1e9d0 u0 {activity} t7}}\n"
            f"  ACTIVITY {activity} 5b1e9d0 pid=4242\n")
    if what == "input_method":
        return answer(f"  mCurMethodId={dev.ime}\n")
    return answer(f"Can't find service: {what}\n")


def cmd_uiautomator(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``uiautomator dump [FILE]``: the UI tree as uiautomator's XML, into a file (or /dev/tty)."""
    if not args or args[0] != "dump":
        raise Usage("Usage: uiautomator <subcommand> [options]\n    dump [--compressed] [file]")
    paths = [a for a in args[1:] if not a.startswith("--")]
    path = paths[0] if paths else DEFAULT_DUMP
    xml = to_uiautomator_xml(dev.phone.elements()).encode("utf-8")
    if dev.faults.take("malformed_xml", " ".join(["uiautomator", *args])):
        xml = xml[: len(xml) // 2] + b"\xff\xfe<node text=\""
    done = f"UI hierchary dumped to: {path}\n".encode()
    if path in ("/dev/tty", "/dev/stdout"):
        return Result(stdout=xml + done)
    dev.files[path] = xml
    return Result(stdout=done)


def _open(dev: ShellDevice, package: str) -> bool:
    app_id = dev.app_of(package)
    if app_id is None or app_id == "launcher":
        return False
    dev.act(Action(action="open", text=package))
    return True


def _extras(args: list[str]) -> tuple[dict[str, str], dict[str, str]]:
    opts, extras, i = {}, {}, 0
    while i < len(args):
        a = args[i]
        if a in ("--es", "--ei", "--ez", "--el", "--ef") and i + 2 < len(args):
            extras[args[i + 1]] = args[i + 2]
            i += 3
        elif a.startswith("-") and i + 1 < len(args) and a in ("-a", "-n", "-c", "-d", "-t", "-f", "--user"):
            opts[a] = args[i + 1]
            i += 2
        else:
            opts.setdefault("flags", "")
            opts["flags"] += a + " "
            i += 1
    return opts, extras


def cmd_am(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``am start|force-stop|broadcast``: open an app, stop one, or deliver a broadcast (typing, provisioning)."""
    if not args:
        raise Usage("usage: am [subcommand] [options]")
    sub, rest = args[0], args[1:]
    if sub in ("start", "start-activity"):
        opts, _ = _extras(rest)
        if "-n" in opts:
            pkg = opts["-n"].split("/", 1)[0]
            if "-S" in opts.get("flags", ""):
                _force_stop(dev, pkg)
            if not _open(dev, pkg):
                return answer(f"Starting: Intent {{ cmp={opts['-n']} }}\n"
                            f"Error type 3\nError: Activity class {{{opts['-n']}}} does not exist.\n", 1)
            return answer(f"Starting: Intent {{ cmp={opts['-n']} }}\n")
        if opts.get("-c") == "android.intent.category.HOME":
            dev.act(Action(action="system_button", button="Home"))
            return answer("Starting: Intent { act=android.intent.action.MAIN cat=[android.intent.category.HOME] }\n")
        act = opts.get("-a", "")
        return answer(f"Starting: Intent {{ act={act} }}\nError: Activity not started, unable to resolve Intent "
                    f"{{ act={act} flg=0x10000000 }}\n", 1)
    if sub == "force-stop" and rest:
        _force_stop(dev, rest[-1])
        return Result()
    if sub == "broadcast":
        return _broadcast(dev, rest)
    return failure(f"Unknown command: {sub}\n", 1)


def _broadcast(dev: ShellDevice, args: list[str]) -> Result:
    opts, extras = _extras(args)
    action = opts.get("-a", "")
    head = f"Broadcasting: Intent {{ act={action} flg=0x400000{' (has extras)' if extras else ''} }}\n"
    result = "Broadcast completed: result=0\n"
    adb_keyboard = keys.ADB_KEYBOARD_IME in dev.imes and dev.ime == keys.ADB_KEYBOARD_IME
    if action in (keys.INPUT_B64, "ADB_INPUT_TEXT") and adb_keyboard:
        msg = extras.get("msg", "")
        try:
            text = base64.b64decode(msg, validate=True).decode("utf-8") if action == keys.INPUT_B64 else msg
        except (binascii.Error, UnicodeDecodeError):
            text = ""
        if text.strip():
            dev.act(Action(action="type", text=text))
    elif action == PROVISION_ACTION:
        try:
            task = Task.from_dict(json.loads(base64.b64decode(extras.get("task", ""), validate=True)))
            dev.provision(task)
            result = "Broadcast completed: result=-1\n"
        except Exception as err:  # a bad task is the sender's error: say so, as a receiver would
            result = f'Broadcast completed: result=1, data="cannot provision: {err}"\n'
    return answer(head + result)


def _force_stop(dev: ShellDevice, package: str) -> None:
    app_id = dev.app_of(package)
    if app_id is None:
        return
    dev.phone.force_stop(app_id)


def cmd_monkey(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``monkey -p PACKAGE ...``: open an app, as ``monkey -p PKG -c LAUNCHER 1`` does."""
    pkg = args[args.index("-p") + 1] if "-p" in args and args.index("-p") + 1 < len(args) else None
    if pkg is None:
        raise Usage("usage: monkey [-p ALLOWED_PACKAGE] [-c MAIN_CATEGORY] COUNT")
    echo = "".join(f"  bash arg: {a}\n" for a in args)
    if not _open(dev, pkg):
        return answer(echo + "** No activities found to run, monkey aborted.\n", 252)
    return answer(echo + "args: " + str(args) + "\n arg: \"-p\"\n data=\"" + pkg + "\"\nEvents injected: 1\n"
                "## Network stats: elapsed time=9ms (0ms mobile, 0ms wifi, 9ms not connected)\n")


def cmd_pm(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``pm clear|list packages|path``: an app's data back to the task's start, or the installed packages."""
    sub, rest = (args[0], args[1:]) if args else ("", [])
    if sub == "clear" and rest:
        app_id = dev.app_of(rest[-1])
        if app_id is None:
            return answer("Failed\n", 1)
        _force_stop(dev, rest[-1])
        if app_id in dev.provisioned["data"]:
            dev.phone.restore_app_data(app_id, dev.provisioned["data"][app_id])
        return answer("Success\n")
    if sub == "list" and rest[:1] == ["packages"]:
        pkgs = sorted(dev.packages) + ([keys.ADB_KEYBOARD_PACKAGE] if keys.ADB_KEYBOARD_IME in dev.imes else [])
        words = [a for a in rest[1:] if not a.startswith("-")]
        return answer("".join(f"package:{p}\n" for p in pkgs if not words or words[0] in p))
    if sub == "path" and rest:
        keyboard = rest[-1] == keys.ADB_KEYBOARD_PACKAGE and keys.ADB_KEYBOARD_IME in dev.imes
        known = rest[-1] in dev.packages or keyboard
        return answer(f"package:/data/app/{rest[-1]}/base.apk\n") if known else Result(status=1)
    raise Usage(f"Unknown command: {sub}" if sub else "usage: pm [list|path|clear] ...")


def cmd_ime(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``ime list|enable|set``: the input methods."""
    sub = args[0] if args else ""
    if sub == "list":
        return answer("".join(f"{i}\n" for i in dev.imes))
    if sub in ("enable", "set") and len(args) == 2:
        if args[1] not in dev.imes:
            return failure(f"Unknown input method {args[1]} cannot be {'selected' if sub == 'set' else 'enabled'}"
                        " for user #0\n", 255)
        if sub == "set":
            dev.ime = args[1]
            return answer(f"Input method {args[1]} selected for user #0\n")
        return answer(f"Input method {args[1]}: already enabled for user #0\n")
    raise Usage("ime <command>:\n  list [-a] [-s]\n  enable ID\n  set ID")


def cmd_settings(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``settings get|put secure default_input_method``; any other setting reads as null."""
    if args[:3] == ["get", "secure", "default_input_method"]:
        return answer(dev.ime + "\n")
    if args[:3] == ["put", "secure", "default_input_method"] and len(args) == 4:
        if args[3] in dev.imes:
            dev.ime = args[3]
        return Result()
    if args[:1] == ["get"] and len(args) == 3:
        return answer("null\n")
    raise Usage("usage: settings [get|put] NAMESPACE KEY [VALUE]")


def _props(dev: ShellDevice) -> dict[str, str]:
    return {"ro.product.model": dev.model, "ro.product.name": "m2vp", "ro.product.device": "m2vp",
            "ro.product.manufacturer": "m2", "ro.product.brand": "m2", "ro.build.version.sdk": "33",
            "ro.build.version.release": "13", "ro.product.cpu.abi": "x86_64", "ro.serialno": "m2virtual",
            "ro.kernel.qemu": "0", "sys.boot_completed": "1", "ro.sf.lcd_density": "420"}


def cmd_getprop(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``getprop [NAME [DEFAULT]]``: the device's properties."""
    props = _props(dev)
    if args:
        return answer(props.get(args[0], args[1] if len(args) > 1 else "") + "\n")
    return answer("".join(f"[{k}]: [{v}]\n" for k, v in sorted(props.items())))


def cmd_echo(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``echo [-n] WORDS``."""
    newline = True
    if args[:1] == ["-n"]:
        newline, args = False, args[1:]
    return answer(" ".join(args) + ("\n" if newline else ""))


def cmd_cat(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``cat [FILE...]``: files, or stdin."""
    if not args:
        return Result(stdout=stdin)
    out, err, status = bytearray(), bytearray(), 0
    for p in args:
        if p in dev.files:
            out += dev.files[p]
        else:
            err += f"cat: {p}: No such file or directory\n".encode()
            status = 1
    return Result(bytes(out), bytes(err), status)


def cmd_rm(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``rm [-rf] PATH...``: remove files."""
    flags = "".join(a[1:] for a in args if a.startswith("-"))
    err, status = bytearray(), 0
    for p in (a for a in args if not a.startswith("-")):
        if p in dev.files:
            del dev.files[p]
        elif "r" in flags and any(f.startswith(p.rstrip("/") + "/") for f in dev.files):
            for f in [f for f in dev.files if f.startswith(p.rstrip("/") + "/")]:
                del dev.files[f]
        elif "f" not in flags:
            err += f"rm: {p}: No such file or directory\n".encode()
            status = 1
    return Result(stderr=bytes(err), status=status)


def cmd_ls(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``ls [PATH...]``: files and directory entries."""
    paths = [a for a in args if not a.startswith("-")] or ["/data/local/tmp"]
    out, err = [], []
    for p in paths:
        if p in dev.files:
            out.append(p)
        elif dev.stat(p)[0]:
            d = p.rstrip("/") + "/"
            out.extend(sorted({f[len(d):].split("/")[0] for f in dev.files if f.startswith(d)}))
        else:
            err.append(f"ls: {p}: No such file or directory")
    return Result("".join(x + "\n" for x in out).encode(), "".join(x + "\n" for x in err).encode(), 1 if err else 0)


def cmd_sleep(dev: ShellDevice, args: list[str], stdin: bytes) -> Result:
    """``sleep S``: the phone's clock moves S seconds on (real time too with ``real_sleep``)."""
    try:
        seconds = float(args[0])
    except (IndexError, ValueError):
        raise Usage("usage: sleep DURATION") from None
    if seconds < 0:
        raise Usage(f"sleep: invalid number '{args[0]}'")
    try:
        dev.act(Action(action="wait", time=seconds))
    except ActionError:  # longer than an action may wait: the phone waits its longest
        dev.act(Action(action="wait", time=60.0))
    if dev.real_sleep:
        time.sleep(min(seconds, 60.0))
    return Result()


COMMANDS: dict[str, Callable[[ShellDevice, list[str], bytes], Result]] = {
    "input": cmd_input, "screencap": cmd_screencap, "wm": cmd_wm, "dumpsys": cmd_dumpsys,
    "uiautomator": cmd_uiautomator, "am": cmd_am, "monkey": cmd_monkey, "pm": cmd_pm, "ime": cmd_ime,
    "settings": cmd_settings, "getprop": cmd_getprop, "echo": cmd_echo, "cat": cmd_cat, "rm": cmd_rm,
    "ls": cmd_ls, "sleep": cmd_sleep,
    "true": lambda d, a, s: Result(), "false": lambda d, a, s: Result(status=1),
    "mkdir": lambda d, a, s: Result(), "sync": lambda d, a, s: Result(),
}


__all__ = ["COMMANDS", "DEFAULT_DUMP", "SOURCES", "Usage", "answer", "failure"]
