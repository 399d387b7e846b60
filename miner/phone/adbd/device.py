"""The virtual ADB device: a :class:`~miner.phone.VirtualPhone` served over the ADB
device-side transport on loopback, so the real adb server and adbutils drive it exactly as
they drive a phone (``adb connect 127.0.0.1:PORT``).

    from miner.adb.device import VirtualAdbDevice
    with VirtualAdbDevice(task=instantiate("settings.wifi", seed=1)) as dev:   # port 0: any free one
        subprocess.run(["adb", "connect", dev.serial])
        ...
        dev.commands   # every shell command line received, verbatim
        dev.executed   # every simple command the device's sh ran (argv tuples)

It answers what the ADB environment and adbutils send: ``input tap/swipe/text/keyevent``,
``screencap -p``, ``wm size``, ``dumpsys display|window|activity``, ``uiautomator dump``,
``am start|force-stop|broadcast``, ``monkey``, ``pm clear|list|path``, ``ime``,
``settings``, ``getprop``, ``echo``, ``cat``, ``rm``, ``sleep``; and the ``sync:`` service
(STAT, RECV, SEND, LIST).  Unknown commands answer as Android's sh does.  Command lines are
parsed by :mod:`miner.adb.sh`, so quoting mistakes have their real effect.

Phone access is serialised (one lock); each stream runs in its own thread.  Screenshots
are the phone's PNG encoding (``screencap -p`` is PNG), so an in-process
``VirtualPhone(image_format="png")`` gives byte-identical images.  The server stops by
itself after ``idle_timeout`` seconds without traffic, or on :meth:`stop`.

Time is simulated: ``sleep S`` advances the phone's clock by S seconds (the phone's own
``wait`` action) and returns at once unless ``real_sleep`` is set.  Provisioning: a
broadcast of ``com.m2.intent.action.PROVISION`` with ``--es task <base64 JSON task>`` puts
the phone at that task's start, as a test harness prepares a real device for a task.
"""

from __future__ import annotations

import base64
import binascii
import contextlib
import ipaddress
import json
import queue
import socket
import stat as statmod
import struct
import threading
import time
from typing import Callable, Iterator

from miner.actions import Action, ActionError
from miner.adb import keys as K
from miner.adb import transport as T
from miner.adb.faults import HANG_LIMIT_S, Faults
from miner.adb.sh import Result, Shell
from miner.environment import Task
from miner.uitree import to_uiautomator_xml

PROVISION_ACTION = "com.m2.intent.action.PROVISION"
SOURCES = {"keyboard", "dpad", "touchscreen", "mouse", "touchpad", "stylus", "trackball", "joystick", "gamepad",
           "touchnavigation", "rotaryencoder"}
DEFAULT_DUMP = "/sdcard/window_dump.xml"
SYNC_CHUNK = 64 * 1024
OKAY_TIMEOUT_S = 30.0


def _out(text: str, status: int = 0) -> Result:
    return Result(stdout=text.encode("utf-8"), status=status)


def _err(text: str, status: int = 1) -> Result:
    return Result(stderr=text.encode("utf-8"), status=status)


def _loopback(host: str) -> None:
    try:
        ok = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"the virtual ADB device listens on loopback only, not on {host!r}")


class VirtualAdbDevice:
    """A virtual phone behind an ADB transport on ``host:port`` (port 0 picks a free one)."""

    def __init__(self, phone=None, *, task: Task | None = None, host: str = "127.0.0.1", port: int = 0,
                 seed: int = 0, width: int = 1080, height: int = 2400, idle_timeout: float | None = 600.0,
                 adb_keyboard: bool = False, real_sleep: bool = False, console_port: int | None = None,
                 model: str = "M2 Virtual Phone", on_command: Callable[[str], None] | None = None):
        from miner.phone import VirtualPhone

        _loopback(host)
        if phone is None:
            phone = VirtualPhone(width, height, seed, image_format="png")
        elif phone.renderer.image_format != "png":
            raise ValueError("the virtual ADB device serves PNG screenshots: build the phone with image_format='png'")
        self.phone = phone
        self.host, self._want_port = host, port
        self.idle_timeout = idle_timeout
        self.real_sleep = real_sleep
        self.model = model
        self.on_command = on_command
        self.commands: list[str] = []  # every shell command line, verbatim, in arrival order
        self.actions: list[Action] = []  # every phone action the commands caused
        self.files: dict[str, bytes] = {}
        self.packages: dict[str, str] = {}  # package -> app id
        self.ime = "com.m2.keyboard/.LatinIME"
        self.imes = ["com.m2.keyboard/.LatinIME"]
        if adb_keyboard:
            self.imes.append(K.ADB_KEYBOARD_IME)
        self.task = task
        self._lock = threading.RLock()  # the phone, the files and the logs
        self._shell = Shell(self._command, self.files)
        self._sock: socket.socket | None = None
        self._stopping = threading.Event()
        self._stopped = threading.Event()
        self._threads: list[threading.Thread] = []
        self._connections: list[_Connection] = []
        self._last_activity = time.monotonic()
        self._busy = 0
        self._busy_lock = threading.Lock()
        self._provisioned = None
        self.console_port = console_port
        self._console: socket.socket | None = None
        self.avd_snapshots: dict[str, bytes] = {}
        self.faults = Faults()  # armed fault modes (miner.adb.faults): truncated PNG, bad XML, drops, hangs
        for app in phone.apps.values():
            self.packages[app.package] = app.id
        self.provision(task)

    # -- lifecycle -------------------------------------------------------------------
    def start(self) -> "VirtualAdbDevice":
        if self._sock is not None:
            return self
        sock = socket.socket(socket.AF_INET6 if ":" in self.host else socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self._want_port))
        except OSError as err:
            sock.close()
            raise OSError(f"cannot listen on {self.host}:{self._want_port}: {err.strerror}") from None
        sock.listen(4)
        sock.settimeout(0.2)
        self._sock = sock
        self._port = sock.getsockname()[1]
        self._touch()
        t = threading.Thread(target=self._accept_loop, name=f"adbd-{self.port}", daemon=True)
        self._threads.append(t)
        t.start()
        if self.console_port is not None:
            self._start_console()
        return self

    @property
    def port(self) -> int:
        assert self._sock is not None, "start() the device first"
        return self._port

    @property
    def serial(self) -> str:
        """What ``adb connect`` calls this device: ``127.0.0.1:PORT``."""
        return f"{self.host}:{self.port}"

    @property
    def executed(self) -> list[tuple[str, ...]]:
        """Every simple command the device's shell ran, as argv tuples (substitutions included)."""
        return self._shell.executed

    def stop(self, timeout: float = 5.0) -> None:
        """Close the listening socket and every connection; wait (bounded) for the threads."""
        self._stopping.set()
        self.drop_connections()
        for sock in (self._sock, self._console):
            if sock is not None:
                with contextlib.suppress(OSError):
                    sock.close()
        deadline = time.monotonic() + timeout
        for t in list(self._threads):
            if t is not threading.current_thread():
                t.join(max(0.0, deadline - time.monotonic()))
        self._stopped.set()

    def drop_connections(self) -> None:
        """Cut every open transport (the adb server sees the device go away); keep listening."""
        for c in list(self._connections):
            c.close()

    def wait_stopped(self, timeout: float) -> bool:
        return self._stopped.wait(timeout)

    @property
    def stopped(self) -> bool:
        return self._stopping.is_set()

    def __enter__(self) -> "VirtualAdbDevice":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @contextlib.contextmanager
    def phone_access(self) -> Iterator:
        """The phone, with the device's lock held (for tests that look at ground truth)."""
        with self._lock:
            yield self.phone

    def provision(self, task: Task | None) -> None:
        """Put the phone at ``task``'s start (a fresh device prepared for it)."""
        with self._lock:
            self.task = task
            self.phone.reset_state(task)
            self._provisioned = self.phone.ground_truth.state()

    # -- the server ------------------------------------------------------------------
    def _touch(self) -> None:
        self._last_activity = time.monotonic()

    def _busy_delta(self, d: int) -> None:
        with self._busy_lock:
            self._busy += d

    def _accept_loop(self) -> None:
        assert self._sock is not None
        while not self._stopping.is_set():
            if (self.idle_timeout is not None and self._busy == 0
                    and time.monotonic() - self._last_activity > self.idle_timeout):
                threading.Thread(target=self.stop, daemon=True).start()
                return
            try:
                conn, _ = self._sock.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            self._touch()
            c = _Connection(self, conn)
            self._connections.append(c)
            t = threading.Thread(target=c.run, name=f"adbd-conn-{self.port}", daemon=True)
            self._threads = [x for x in self._threads if x.is_alive()] + [t]
            t.start()

    def banner(self) -> bytes:
        props = f"ro.product.name=m2vp;ro.product.model={self.model};ro.product.device=m2vp;"
        return f"device::{props}features=fixed_push_mkdir".encode()

    # -- the shell -------------------------------------------------------------------
    def run_shell(self, line: str) -> bytes:
        """Run one ``shell:`` command line; the merged stdout and stderr, as adbd sends them."""
        with self._lock:
            self.commands.append(line)
            if self.on_command is not None:
                self.on_command(line)
            res = self._shell.run(line)
        return res.stdout + res.stderr

    def _command(self, argv: list[str], stdin: bytes) -> Result:
        handler = _COMMANDS.get(argv[0])
        if handler is None:
            return _err(f"/system/bin/sh: {argv[0]}: not found\n", 127)
        try:
            return handler(self, argv[1:], stdin)
        except _Usage as err:
            return _err(f"{err}\n", 1)

    def _act(self, action: Action) -> str | None:
        self.actions.append(action)
        return self.phone.execute(action).error

    def _app(self, package: str) -> str | None:
        return self.packages.get(package)

    def _activity(self, app_id: str) -> str:
        pkg = self.phone.apps[app_id].package
        return f"{pkg}/.Launcher" if app_id == "launcher" else f"{pkg}/{pkg}.MainActivity"

    # -- sync ------------------------------------------------------------------------
    def stat(self, path: str) -> tuple[int, int, int]:
        with self._lock:
            if path in self.files:
                return statmod.S_IFREG | 0o644, len(self.files[path]), int(time.time())
            d = path.rstrip("/") + "/"
            if path in ("/", "/sdcard", "/data", "/data/local", "/data/local/tmp") or any(
                    f.startswith(d) for f in self.files):
                return statmod.S_IFDIR | 0o771, 4096, int(time.time())
        return 0, 0, 0


    # -- the emulator console (what `adb emu ...` talks to) ---------------------------------
    def _start_console(self) -> None:
        """Listen on ``console_port`` like an emulator's console: with the adb transport on
        console_port + 1 inside 5555..5585, a freshly started adb server lists this device as
        ``emulator-<console_port>`` and ``adb emu avd snapshot save|load NAME`` reach it."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self.console_port))
        except OSError as err:
            sock.close()
            self.stop()
            raise OSError(f"cannot listen on {self.host}:{self.console_port}: {err.strerror}") from None
        sock.listen(2)
        sock.settimeout(0.2)
        self._console = sock
        t = threading.Thread(target=self._console_loop, name=f"console-{self.console_port}", daemon=True)
        self._threads.append(t)
        t.start()

    def _console_loop(self) -> None:
        assert self._console is not None
        while not self._stopping.is_set():
            try:
                conn, _ = self._console.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            self._touch()
            threading.Thread(target=self._console_session, args=(conn,), daemon=True).start()

    def _console_session(self, conn: socket.socket) -> None:
        with conn:
            conn.settimeout(OKAY_TIMEOUT_S)
            conn.sendall(b"Android Console: type 'help' for a list of commands\r\nOK\r\n")
            buf = b""
            try:
                while not self._stopping.is_set():
                    chunk = conn.recv(4096)
                    if not chunk:
                        return
                    buf += chunk
                    while b"\n" in buf:
                        line, buf = buf.split(b"\n", 1)
                        words = line.decode("utf-8", "replace").split()
                        if words[:1] in (["quit"], ["exit"]):
                            return
                        self._touch()
                        conn.sendall(self._console_command(words).encode())
            except OSError:
                return

    def _console_command(self, words: list[str]) -> str:
        with self._lock:
            if words[:2] == ["avd", "snapshot"] and len(words) == 4 and words[2] in ("save", "load", "delete"):
                op, name = words[2], words[3]
                if op == "save":
                    self.avd_snapshots[name] = self.phone.snapshot()
                    return "OK\r\n"
                if name not in self.avd_snapshots:
                    return f"KO: snapshot '{name}' does not exist\r\n"
                if op == "load":
                    self.phone.restore(self.avd_snapshots[name])
                else:
                    del self.avd_snapshots[name]
                return "OK\r\n"
            if words[:3] == ["avd", "snapshot", "list"]:
                return "".join(f"{n}\r\n" for n in self.avd_snapshots) + "OK\r\n"
            if words[:1] == ["help"]:
                return "Android console commands:\r\n    avd snapshot save|load|delete NAME\r\n    avd snapshot list\r\nOK\r\n"
            return "KO: unknown command, try 'help'\r\n"


class _Usage(Exception):
    pass


# -- commands ---------------------------------------------------------------------------
def _int(v: str, what: str) -> int:
    try:
        return int(round(float(v)))
    except ValueError:
        raise _Usage(f"Error: {what} {v!r} is not a number") from None


def cmd_input(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
    source = None
    if args and args[0] in SOURCES:
        source, args = args[0], args[1:]
    if len(args) >= 2 and args[0] == "-d":
        args = args[2:]
    if not args:
        raise _Usage("Usage: input [<source>] [-d DISPLAY_ID] <command> [<arg>...]")
    cmd, rest = args[0], args[1:]
    if cmd == "tap" and len(rest) == 2:
        dev._act(Action(action="click", coordinate=(_int(rest[0], "x"), _int(rest[1], "y"))))
    elif cmd in ("swipe", "draganddrop") and len(rest) in (4, 5):
        x1, y1, x2, y2 = (_int(v, "coordinate") for v in rest[:4])
        ms = _int(rest[4], "duration") if len(rest) == 5 else 300
        if (x1, y1) == (x2, y2):  # how a long press is said over adb
            dev._act(Action(action="long_press", coordinate=(x1, y1), time=min(ms, 60000) / 1000))
        else:
            dev._act(Action(action="swipe", coordinate=(x1, y1), coordinate2=(x2, y2)))
    elif cmd == "text" and rest:
        text = K.decode_input_text(rest[0])
        if source == "keyboard" and len(text) == 1:
            dev._act(Action(action="key", text=text))
        elif text.strip():
            dev._act(Action(action="type", text=text))
    elif cmd in ("keyevent", "press") and (rest or cmd == "press"):
        codes = [a for a in rest if not a.startswith("--")] or (["23"] if cmd == "press" else [])
        for code in codes:
            _keyevent(dev, code, source)
    elif cmd in ("roll", "motionevent", "keycombination", "scroll"):
        pass  # accepted; nothing on the virtual phone responds to these
    else:
        raise _Usage(f"Error: Unknown command: {cmd}" if cmd not in ("tap", "swipe", "text", "keyevent")
                     else f"Error: Invalid arguments for command: {cmd}")
    return Result()


def _keyevent(dev: VirtualAdbDevice, code_text: str, source: str | None) -> None:
    code = int(code_text) if code_text.isdigit() else K.keycode(code_text)
    if code is None:
        raise _Usage(f"Error: Unknown keycode: {code_text}")
    if source is None and code in K.BUTTONS_BY_CODE:
        dev._act(Action(action="system_button", button=K.BUTTONS_BY_CODE[code]))
        return
    name = K.NAMES_BY_CODE.get(code)
    if name is not None and name.strip():
        dev._act(Action(action="key", text=name))


def cmd_screencap(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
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


def cmd_wm(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
    if args[:1] == ["size"]:
        return _out(f"Physical size: {dev.phone.width}x{dev.phone.height}\n")
    if args[:1] == ["density"]:
        return _out("Physical density: 420\n")
    raise _Usage("usage: wm [size|density] ...")


def cmd_dumpsys(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
    w, h = dev.phone.width, dev.phone.height
    what = args[0] if args else ""
    if what == "display":
        return _out(
            "DISPLAY MANAGER (dumpsys display)\n  mOnlyCode=false\n  mDefaultDisplayDefaultColorMode=0\n"
            f"  mViewports=[DisplayViewport{{type=INTERNAL, valid=true, isActive=true, displayId=0, uniqueId='local:0', "
            f"physicalPort=0, orientation=0, logicalFrame=Rect(0, 0 - {w}, {h}), physicalFrame=Rect(0, 0 - {w}, {h}), "
            f"deviceWidth={w}, deviceHeight={h}}}]\n"
            f"  DisplayDeviceInfo{{\"Built-in Screen\": uniqueId=\"local:0\", {w} x {h}, modeId 1, density 420, "
            "rotation 0}\n    mCurrentOrientation=0\n")
    activity = dev._activity(dev.phone.foreground)
    if what == "window":
        return _out(
            "WINDOW MANAGER WINDOWS (dumpsys window windows)\n"
            f"  Window #0 Window{{7f3a2c1 u0 {activity}}}:\n    mDisplayId=0 rootTaskId=1 mSession=Session{{}}\n"
            f"  mCurrentFocus=Window{{7f3a2c1 u0 {activity}}}\n"
            f"  mFocusedApp=ActivityRecord{{5b1e9d0 u0 {activity} t7}}\n")
    if what == "activity":
        return _out(
            "ACTIVITY MANAGER ACTIVITIES (dumpsys activity activities)\n"
            f"    mResumedActivity: ActivityRecord{{5b1e9d0 u0 {activity} t7}}\n"
            f"  ACTIVITY {activity} 5b1e9d0 pid=4242\n")
    if what == "input_method":
        return _out(f"  mCurMethodId={dev.ime}\n")
    return _out(f"Can't find service: {what}\n")


def cmd_uiautomator(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
    if not args or args[0] != "dump":
        raise _Usage("Usage: uiautomator <subcommand> [options]\n    dump [--compressed] [file]")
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


def _open(dev: VirtualAdbDevice, package: str) -> bool:
    app_id = dev._app(package)
    if app_id is None or app_id == "launcher":
        return False
    dev._act(Action(action="open", text=package))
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


def cmd_am(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
    if not args:
        raise _Usage("usage: am [subcommand] [options]")
    sub, rest = args[0], args[1:]
    if sub in ("start", "start-activity"):
        opts, _ = _extras(rest)
        if "-n" in opts:
            pkg = opts["-n"].split("/", 1)[0]
            if "-S" in opts.get("flags", ""):
                _force_stop(dev, pkg)
            if not _open(dev, pkg):
                return _out(f"Starting: Intent {{ cmp={opts['-n']} }}\n"
                            f"Error type 3\nError: Activity class {{{opts['-n']}}} does not exist.\n", 1)
            return _out(f"Starting: Intent {{ cmp={opts['-n']} }}\n")
        if opts.get("-c") == "android.intent.category.HOME":
            dev._act(Action(action="system_button", button="Home"))
            return _out("Starting: Intent { act=android.intent.action.MAIN cat=[android.intent.category.HOME] }\n")
        act = opts.get("-a", "")
        return _out(f"Starting: Intent {{ act={act} }}\nError: Activity not started, unable to resolve Intent "
                    f"{{ act={act} flg=0x10000000 }}\n", 1)
    if sub == "force-stop" and rest:
        _force_stop(dev, rest[-1])
        return Result()
    if sub == "broadcast":
        return _broadcast(dev, rest)
    return _err(f"Unknown command: {sub}\n", 1)


def _broadcast(dev: VirtualAdbDevice, args: list[str]) -> Result:
    opts, extras = _extras(args)
    action = opts.get("-a", "")
    head = f"Broadcasting: Intent {{ act={action} flg=0x400000{' (has extras)' if extras else ''} }}\n"
    result = "Broadcast completed: result=0\n"
    if action in (K.INPUT_B64, "ADB_INPUT_TEXT") and K.ADB_KEYBOARD_IME in dev.imes and dev.ime == K.ADB_KEYBOARD_IME:
        msg = extras.get("msg", "")
        try:
            text = base64.b64decode(msg, validate=True).decode("utf-8") if action == K.INPUT_B64 else msg
        except (binascii.Error, UnicodeDecodeError):
            text = ""
        if text.strip():
            dev._act(Action(action="type", text=text))
    elif action == PROVISION_ACTION:
        try:
            task = Task.from_dict(json.loads(base64.b64decode(extras.get("task", ""), validate=True)))
            dev.provision(task)
            result = "Broadcast completed: result=-1\n"
        except Exception as err:  # a bad task is the sender's error: say so, as a receiver would
            result = f'Broadcast completed: result=1, data="cannot provision: {err}"\n'
    return _out(head + result)


def _force_stop(dev: VirtualAdbDevice, package: str) -> None:
    from miner.phone import state as S

    app_id = dev._app(package)
    if app_id is None:
        return
    S.stop_app(dev.phone._state, app_id)  # the device owns its phone: the phone's own force-stop
    dev.phone._layout = None
    dev.phone._settle()


def cmd_monkey(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
    pkg = args[args.index("-p") + 1] if "-p" in args and args.index("-p") + 1 < len(args) else None
    if pkg is None:
        raise _Usage("usage: monkey [-p ALLOWED_PACKAGE] [-c MAIN_CATEGORY] COUNT")
    echo = "".join(f"  bash arg: {a}\n" for a in args)
    if not _open(dev, pkg):
        return _out(echo + "** No activities found to run, monkey aborted.\n", 252)
    return _out(echo + "args: " + str(args) + "\n arg: \"-p\"\n data=\"" + pkg + "\"\nEvents injected: 1\n"
                "## Network stats: elapsed time=9ms (0ms mobile, 0ms wifi, 9ms not connected)\n")


def cmd_pm(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
    import copy

    sub, rest = (args[0], args[1:]) if args else ("", [])
    if sub == "clear" and rest:
        app_id = dev._app(rest[-1])
        if app_id is None:
            return _out("Failed\n", 1)
        _force_stop(dev, rest[-1])
        if app_id in dev._provisioned["data"]:
            dev.phone._state["data"][app_id] = copy.deepcopy(dev._provisioned["data"][app_id])
            dev.phone._layout = None
            dev.phone._settle()
        return _out("Success\n")
    if sub == "list" and rest[:1] == ["packages"]:
        pkgs = sorted(dev.packages) + ([K.ADB_KEYBOARD_PACKAGE] if K.ADB_KEYBOARD_IME in dev.imes else [])
        words = [a for a in rest[1:] if not a.startswith("-")]
        return _out("".join(f"package:{p}\n" for p in pkgs if not words or words[0] in p))
    if sub == "path" and rest:
        known = rest[-1] in dev.packages or (rest[-1] == K.ADB_KEYBOARD_PACKAGE and K.ADB_KEYBOARD_IME in dev.imes)
        return _out(f"package:/data/app/{rest[-1]}/base.apk\n") if known else Result(status=1)
    raise _Usage(f"Unknown command: {sub}" if sub else "usage: pm [list|path|clear] ...")


def cmd_ime(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
    sub = args[0] if args else ""
    if sub == "list":
        return _out("".join(f"{i}\n" for i in dev.imes))
    if sub in ("enable", "set") and len(args) == 2:
        if args[1] not in dev.imes:
            return _err(f"Unknown input method {args[1]} cannot be {'selected' if sub == 'set' else 'enabled'}"
                        " for user #0\n", 255)
        if sub == "set":
            dev.ime = args[1]
            return _out(f"Input method {args[1]} selected for user #0\n")
        return _out(f"Input method {args[1]}: already enabled for user #0\n")
    raise _Usage("ime <command>:\n  list [-a] [-s]\n  enable ID\n  set ID")


def cmd_settings(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
    if args[:3] == ["get", "secure", "default_input_method"]:
        return _out(dev.ime + "\n")
    if args[:3] == ["put", "secure", "default_input_method"] and len(args) == 4:
        if args[3] in dev.imes:
            dev.ime = args[3]
        return Result()
    if args[:1] == ["get"] and len(args) == 3:
        return _out("null\n")
    raise _Usage("usage: settings [get|put] NAMESPACE KEY [VALUE]")


def _props(dev: VirtualAdbDevice) -> dict[str, str]:
    return {"ro.product.model": dev.model, "ro.product.name": "m2vp", "ro.product.device": "m2vp",
            "ro.product.manufacturer": "m2", "ro.product.brand": "m2", "ro.build.version.sdk": "33",
            "ro.build.version.release": "13", "ro.product.cpu.abi": "x86_64", "ro.serialno": "m2virtual",
            "ro.kernel.qemu": "0", "sys.boot_completed": "1", "ro.sf.lcd_density": "420"}


def cmd_getprop(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
    props = _props(dev)
    if args:
        return _out(props.get(args[0], args[1] if len(args) > 1 else "") + "\n")
    return _out("".join(f"[{k}]: [{v}]\n" for k, v in sorted(props.items())))


def cmd_echo(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
    newline = True
    if args[:1] == ["-n"]:
        newline, args = False, args[1:]
    return _out(" ".join(args) + ("\n" if newline else ""))


def cmd_cat(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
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


def cmd_rm(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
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


def cmd_ls(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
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


def cmd_sleep(dev: VirtualAdbDevice, args: list[str], stdin: bytes) -> Result:
    try:
        seconds = float(args[0])
    except (IndexError, ValueError):
        raise _Usage("usage: sleep DURATION") from None
    if seconds < 0:
        raise _Usage(f"sleep: invalid number '{args[0]}'")
    try:
        dev._act(Action(action="wait", time=seconds))
    except ActionError:  # longer than an action may wait: the phone waits its longest
        dev._act(Action(action="wait", time=60.0))
    if dev.real_sleep:
        time.sleep(min(seconds, 60.0))
    return Result()


_COMMANDS: dict[str, Callable[[VirtualAdbDevice, list[str], bytes], Result]] = {
    "input": cmd_input, "screencap": cmd_screencap, "wm": cmd_wm, "dumpsys": cmd_dumpsys,
    "uiautomator": cmd_uiautomator, "am": cmd_am, "monkey": cmd_monkey, "pm": cmd_pm, "ime": cmd_ime,
    "settings": cmd_settings, "getprop": cmd_getprop, "echo": cmd_echo, "cat": cmd_cat, "rm": cmd_rm,
    "ls": cmd_ls, "sleep": cmd_sleep,
    "true": lambda d, a, s: Result(), "false": lambda d, a, s: Result(status=1),
    "mkdir": lambda d, a, s: Result(), "sync": lambda d, a, s: Result(),
}


# -- the transport ----------------------------------------------------------------------
class _Stream:
    """One OPENed service: incoming data, and credit to send the next WRTE."""

    def __init__(self, conn: "_Connection", local_id: int, remote_id: int):
        self.conn, self.local_id, self.remote_id = conn, local_id, remote_id
        self.inbox: queue.Queue[bytes | None] = queue.Queue()
        self.credit = threading.Event()
        self.credit.set()
        self.closed = False
        self.drop = False  # the "drop" fault: the connection dies halfway through the next write
        self._buf = bytearray()

    def write(self, data: bytes) -> None:
        step = self.conn.max_payload
        if self.drop:
            data = data[: len(data) // 2]
        for i in range(0, len(data), step):
            if not self.credit.wait(OKAY_TIMEOUT_S) or self.closed:
                raise ConnectionError("the host stopped reading")
            self.credit.clear()
            if self.closed:
                raise ConnectionError("stream closed by the host")
            self.conn.send(T.A_WRTE, self.local_id, self.remote_id, data[i:i + step])
        if self.drop:
            self.conn.close()
            raise ConnectionError("the connection dropped in the middle of a transfer (fault)")
        # the last WRTE's OKAY may still be in flight: wait for it, so CLSE comes after it
        self.credit.wait(OKAY_TIMEOUT_S)

    def hang(self, stopping: threading.Event) -> None:
        """Answer nothing until the host closes the stream (its timeout) or the device stops."""
        deadline = time.monotonic() + HANG_LIMIT_S
        while not self.closed and not stopping.is_set() and time.monotonic() < deadline:
            time.sleep(0.05)

    def read_exact(self, n: int) -> bytes:
        while len(self._buf) < n:
            chunk = self.inbox.get(timeout=OKAY_TIMEOUT_S)
            if chunk is None:
                raise ConnectionError("stream closed by the host")
            self._buf += chunk
        out = bytes(self._buf[:n])
        del self._buf[:n]
        return out

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.conn.send(T.A_CLSE, self.local_id, self.remote_id)
        self.conn.streams.pop(self.local_id, None)


class _Connection:
    """One TCP connection from an adb server: reads packets, runs each stream in a thread."""

    def __init__(self, device: VirtualAdbDevice, sock: socket.socket):
        self.device, self.sock = device, sock
        self.sock.settimeout(None)  # blocking reads; close() wakes them
        with contextlib.suppress(OSError):  # small packets (OKAY, headers) must not wait for Nagle
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.max_payload = 4096
        self.streams: dict[int, _Stream] = {}
        self._next_id = 1
        self._send_lock = threading.Lock()
        self._closed = False

    def send(self, command: int, arg0: int, arg1: int, data: bytes = b"") -> None:
        with self._send_lock:
            if self._closed:
                raise ConnectionError("transport closed")
            self.sock.sendall(T.pack(command, arg0, arg1, data))

    def close(self) -> None:
        self._closed = True
        for s in list(self.streams.values()):
            s.closed = True
            s.inbox.put(None)
            s.credit.set()
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            self.sock.close()

    def run(self) -> None:
        dev = self.device
        try:
            while not dev._stopping.is_set() and not self._closed:
                command, arg0, arg1, data = T.read_packet(self.sock)
                dev._touch()
                self._handle(command, arg0, arg1, data)
        except (OSError, T.ProtocolError):
            pass
        finally:
            self.close()
            with contextlib.suppress(ValueError):
                dev._connections.remove(self)

    def _handle(self, command: int, arg0: int, arg1: int, data: bytes) -> None:
        if command == T.A_CNXN:
            self.max_payload = max(1024, min(arg1 or 4096, T.MAX_PAYLOAD))
            self.send(T.A_CNXN, min(arg0, T.A_VERSION), T.MAX_PAYLOAD, self.device.banner())
        elif command == T.A_OPEN:
            service = data.rstrip(b"\0").decode("utf-8", "replace")
            handler = self._service(service)
            if handler is None:
                self.send(T.A_CLSE, 0, arg0)
                return
            local = self._next_id
            self._next_id += 1
            stream = _Stream(self, local, arg0)
            self.streams[local] = stream
            self.send(T.A_OKAY, local, arg0)
            t = threading.Thread(target=self._serve, args=(stream, handler), daemon=True,
                                 name=f"adbd-stream-{service[:16]}")
            t.start()
        elif command == T.A_OKAY:
            s = self.streams.get(arg1)
            if s is not None:
                s.credit.set()
        elif command == T.A_WRTE:
            s = self.streams.get(arg1)
            if s is not None:
                s.inbox.put(data)
                self.send(T.A_OKAY, s.local_id, s.remote_id)
        elif command == T.A_CLSE:
            s = self.streams.pop(arg1, None)
            if s is not None:
                s.closed = True
                s.inbox.put(None)
                s.credit.set()
        # AUTH/STLS never come: this device does not ask for them

    def _service(self, service: str) -> Callable[[_Stream], None] | None:
        for prefix in ("shell:", "exec:"):
            if service.startswith(prefix):
                line = service[len(prefix):]
                return (lambda s: s.write(b"interactive shells are not supported by the virtual device; "
                                          b"run: adb shell COMMAND\n")) if not line.strip() else \
                    (lambda s: self._shell(s, line))
        if service == "sync:":
            return self._sync
        return None

    def _shell(self, s: _Stream, line: str) -> None:
        dev = self.device
        if dev.faults.take("hang", line):
            with dev._lock:
                dev.commands.append(line)  # received, never answered
            s.hang(dev._stopping)
            return
        out = dev.run_shell(line)
        s.drop = dev.faults.take("drop", line)
        s.write(out)

    def _serve(self, stream: _Stream, handler: Callable[[_Stream], None]) -> None:
        self.device._busy_delta(1)
        try:
            handler(stream)
        except (ConnectionError, OSError, queue.Empty):
            pass
        finally:
            self.device._busy_delta(-1)
            self.device._touch()
            with contextlib.suppress(ConnectionError, OSError):
                stream.close()

    # -- sync: STAT / RECV / SEND / LIST / QUIT (v1) --------------------------------------
    def _sync(self, s: _Stream) -> None:
        dev = self.device
        while True:
            head = s.read_exact(8)
            cmd, n = head[:4], struct.unpack("<I", head[4:])[0]
            if cmd == b"QUIT":
                return
            if n > 4096:
                s.write(_sync_fail("path too long"))
                return
            path = s.read_exact(n).decode("utf-8", "replace")
            if cmd == b"STAT":
                s.write(b"STAT" + struct.pack("<3I", *dev.stat(path)))
            elif cmd == b"RECV":
                with dev._lock:
                    data = dev.files.get(path)
                if data is None:
                    s.write(_sync_fail("No such file or directory"))
                    continue
                s.drop = dev.faults.take("drop", f"sync:RECV {path}")
                out = bytearray()
                for i in range(0, len(data), SYNC_CHUNK):
                    out += b"DATA" + struct.pack("<I", len(data[i:i + SYNC_CHUNK])) + data[i:i + SYNC_CHUNK]
                s.write(bytes(out) + b"DONE" + struct.pack("<I", 0))
            elif cmd == b"SEND":
                target = path.rsplit(",", 1)[0]
                buf = bytearray()
                while True:
                    h = s.read_exact(8)
                    kind, m = h[:4], struct.unpack("<I", h[4:])[0]
                    if kind == b"DATA":
                        buf += s.read_exact(m)
                    elif kind == b"DONE":
                        break
                    else:
                        s.write(_sync_fail(f"unexpected {kind!r} in SEND"))
                        return
                with dev._lock:
                    dev.files[target] = bytes(buf)
                s.write(b"OKAY" + struct.pack("<I", 0))
            elif cmd == b"LIST":
                d = path.rstrip("/") + "/"
                out = bytearray()
                with dev._lock:
                    names = sorted({f[len(d):].split("/")[0] for f in dev.files if f.startswith(d)})
                for name in names:
                    mode, size, mtime = dev.stat(d + name)
                    raw = name.encode()
                    out += b"DENT" + struct.pack("<4I", mode, size, mtime, len(raw)) + raw
                s.write(bytes(out) + b"DONE" + struct.pack("<4I", 0, 0, 0, 0))
            else:
                s.write(_sync_fail(f"unknown sync command {cmd!r}"))
                return


def _sync_fail(msg: str) -> bytes:
    raw = msg.encode()
    return b"FAIL" + struct.pack("<I", len(raw)) + raw


__all__ = ["PROVISION_ACTION", "VirtualAdbDevice"]
