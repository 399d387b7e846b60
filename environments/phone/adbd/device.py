"""The virtual ADB device's lifecycle: a :class:`~environments.phone.VirtualPhone` served over the ADB
device-side transport on loopback, so the real adb server and adbutils drive it exactly as
they drive a phone (``adb connect 127.0.0.1:PORT``).

    from environments.phone.adbd import VirtualAdbDevice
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
parsed by :mod:`environments.phone.adbd.sh`, so quoting mistakes have their real effect; the
commands are :mod:`environments.phone.adbd.shell`, the transport :mod:`environments.phone.adbd.protocol`.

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

import contextlib
import ipaddress
import socket
import stat as statmod
import threading
import time
from typing import Callable, Iterator

from environments.adb import keys
from environments.phone import VirtualPhone
from environments.phone.adbd import protocol, shell
from environments.phone.adbd.faults import Faults
from environments.phone.adbd.sh import Result, Shell
from m2core.actions import Action
from m2core.environment import Task


def _loopback(host: str) -> None:
    try:
        ok = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"the virtual ADB device listens on loopback only, not on {host!r}")


class VirtualAdbDevice:
    """A virtual phone behind an ADB transport on ``host:port`` (port 0 picks a free one).

    Its connections see it as an :class:`~environments.phone.adbd.interfaces.WireDevice`, its
    shell commands as a :class:`~environments.phone.adbd.interfaces.ShellDevice`."""

    def __init__(self, phone=None, *, task: Task | None = None, host: str = "127.0.0.1", port: int = 0,
                 seed: int = 0, width: int = 1080, height: int = 2400, idle_timeout: float | None = 600.0,
                 adb_keyboard: bool = False, real_sleep: bool = False, console_port: int | None = None,
                 model: str = "M2 Virtual Phone", on_command: Callable[[str], None] | None = None):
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
            self.imes.append(keys.ADB_KEYBOARD_IME)
        self.task = task
        self.lock = threading.RLock()  # the phone, the files and the logs
        self._shell = Shell(self._command, self.files)
        self._sock: socket.socket | None = None
        self.stopping = threading.Event()
        self._stopped = threading.Event()
        self._threads: list[threading.Thread] = []
        self.connections: list[protocol.Connection] = []
        self._last_activity = time.monotonic()
        self._busy = 0
        self._busy_lock = threading.Lock()
        self.provisioned = None
        self.console_port = console_port
        self._console: socket.socket | None = None
        self.avd_snapshots: dict[str, bytes] = {}
        # armed fault modes (environments.phone.adbd.faults): truncated PNG, bad XML, drops, hangs
        self.faults = Faults()
        for app in phone.apps.values():
            self.packages[app.package] = app.id
        self.provision(task)

    # -- lifecycle -------------------------------------------------------------------
    def start(self) -> "VirtualAdbDevice":
        """Listen on HOST:PORT (a free port for 0) and serve connections from threads; returns the device."""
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
        self.touch()
        t = threading.Thread(target=self._accept_loop, name=f"adbd-{self.port}", daemon=True)
        self._threads.append(t)
        t.start()
        if self.console_port is not None:
            self._start_console()
        return self

    @property
    def port(self) -> int:
        """The TCP port the device listens on (after start())."""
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
        self.stopping.set()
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
        for c in list(self.connections):
            c.close()

    def wait_stopped(self, timeout: float) -> bool:
        """Wait up to ``timeout`` seconds for the device to stop; whether it did."""
        return self._stopped.wait(timeout)

    @property
    def stopped(self) -> bool:
        """Whether the device was told to stop (or stopped itself when idle)."""
        return self.stopping.is_set()

    def __enter__(self) -> "VirtualAdbDevice":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @contextlib.contextmanager
    def phone_access(self) -> Iterator:
        """The phone, with the device's lock held (for tests that look at ground truth)."""
        with self.lock:
            yield self.phone

    def provision(self, task: Task | None) -> None:
        """Put the phone at ``task``'s start (a fresh device prepared for it)."""
        with self.lock:
            self.task = task
            self.phone.reset_state(task)
            self.provisioned = self.phone.ground_truth.state()

    # -- the server ------------------------------------------------------------------
    def touch(self) -> None:
        """Note ADB traffic now (the idle timeout counts from the last one)."""
        self._last_activity = time.monotonic()

    def busy_delta(self, d: int) -> None:
        """Count a stream in progress (+1) or ended (-1): an idle device is one with none."""
        with self._busy_lock:
            self._busy += d

    def _accept_loop(self) -> None:
        assert self._sock is not None
        while not self.stopping.is_set():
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
            self.touch()
            c = protocol.Connection(self, conn)
            self.connections.append(c)
            t = threading.Thread(target=c.run, name=f"adbd-conn-{self.port}", daemon=True)
            self._threads = [x for x in self._threads if x.is_alive()] + [t]
            t.start()

    def banner(self) -> bytes:
        """The CNXN banner adbd sends: the device's properties and the features it offers."""
        props = f"ro.product.name=m2vp;ro.product.model={self.model};ro.product.device=m2vp;"
        return f"device::{props}features=fixed_push_mkdir".encode()

    # -- the shell -------------------------------------------------------------------
    def run_shell(self, line: str) -> bytes:
        """Run one ``shell:`` command line; the merged stdout and stderr, as adbd sends them."""
        with self.lock:
            self.commands.append(line)
            if self.on_command is not None:
                self.on_command(line)
            res = self._shell.run(line)
        return res.stdout + res.stderr

    def _command(self, argv: list[str], stdin: bytes) -> Result:
        handler = shell.COMMANDS.get(argv[0])
        if handler is None:
            return shell.failure(f"/system/bin/sh: {argv[0]}: not found\n", 127)
        try:
            return handler(self, argv[1:], stdin)
        except shell.Usage as err:
            return shell.failure(f"{err}\n", 1)

    def act(self, action: Action) -> str | None:
        """Execute an action on the phone for the shell (input, am, monkey); the phone's error, or None."""
        self.actions.append(action)
        return self.phone.execute(action).error

    def app_of(self, package: str) -> str | None:
        """The virtual phone's app id for an Android package name (None: not installed)."""
        return self.packages.get(package)

    def activity_of(self, app_id: str) -> str:
        """The component name (package/activity) Android shows for an app's main activity."""
        pkg = self.phone.apps[app_id].package
        return f"{pkg}/.Launcher" if app_id == "launcher" else f"{pkg}/{pkg}.MainActivity"

    # -- sync ------------------------------------------------------------------------
    def stat(self, path: str) -> tuple[int, int, int]:
        """(mode, size, mtime) of a path for sync STAT: a pushed file, a directory, or zeros where nothing is."""
        with self.lock:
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
        while not self.stopping.is_set():
            try:
                conn, _ = self._console.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            self.touch()
            threading.Thread(target=self._console_session, args=(conn,), daemon=True).start()

    def _console_session(self, conn: socket.socket) -> None:
        with conn:
            conn.settimeout(protocol.OKAY_TIMEOUT_S)
            conn.sendall(b"Android Console: type 'help' for a list of commands\r\nOK\r\n")
            buf = b""
            try:
                while not self.stopping.is_set():
                    chunk = conn.recv(4096)
                    if not chunk:
                        return
                    buf += chunk
                    while b"\n" in buf:
                        line, buf = buf.split(b"\n", 1)
                        words = line.decode("utf-8", "replace").split()
                        if words[:1] in (["quit"], ["exit"]):
                            return
                        self.touch()
                        conn.sendall(self._console_command(words).encode())
            except OSError:
                return

    def _console_command(self, words: list[str]) -> str:
        with self.lock:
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
                return ("Android console commands:\r\n    avd snapshot save|load|delete NAME\r\n"
                        "    avd snapshot list\r\nOK\r\n")
            return "KO: unknown command, try 'help'\r\n"


__all__ = ["VirtualAdbDevice"]
