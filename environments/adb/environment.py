"""``AdbEnvironment``: the Environment protocol over a real phone or emulator, through
adbutils and the adb server.

    from environments.adb import AdbEnvironment
    env = AdbEnvironment("emulator-5554", packages={"Clock": "com.google.android.deskclock"})
    obs = env.reset(Task(task_id="t1", intent="Set an alarm for 7", app="Clock"))
    env.execute(Action(action="click", coordinate=(540, 1200)))

What goes over the wire (all through ``adb shell``, plain ``shell:`` streams):

- observe: ``screencap -p`` (PNG, decoded to check it is one: never a black stand-in),
  ``uiautomator dump`` read back over the sync service and parsed with
  :func:`m2core.uitree.parse_uiautomator_xml`, ``dumpsys window windows`` for the
  foreground package.  The screen size comes from the screenshot, checked against
  ``wm size`` (read once) in either orientation.
- click ``input tap``; long press ``input swipe x y x y MS``; swipe ``input swipe``;
  system buttons ``input keyevent N``; ``key`` ``input keyboard keyevent N``; type
  ``input text`` with :mod:`environments.adb.keys`' escaping (printable ASCII), or the
  ADBKeyboard broadcast for anything else; open ``monkey -p PKG -c
  android.intent.category.LAUNCHER 1``; wait ``sleep S`` on the device (S scaled by
  ``wait_scale``), so the device's own clock is what waits.
- reset: ``am force-stop`` and (``clear_data``) ``pm clear`` of the task's app, HOME, then
  either the provisioning broadcast of a virtual-phone task template (see
  :mod:`environments.phone.adbd.device`) or starting the task's app.

Nothing a model writes runs as a shell command: typed text is quoted with
:func:`shlex.quote` after Android's ``%s`` encoding, app names go through the
``packages`` mapping (or must look like a package name), key names through a table.

Dropped connections: reads are retried (bounded, with reconnects); an action is retried
only when the adb server said the device was not there (so it was never delivered);
otherwise a :class:`~m2core.environment.DeviceError` says what failed, and the search
restores the node and tries again.  Exact restore needs an emulator: with
``emulator_snapshots`` (serial ``emulator-*``) ``snapshot()`` saves an AVD snapshot
(``adb emu avd snapshot save NAME``) and returns NAME; otherwise the search restores by
reset and replay.
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shlex
import socket
import struct
import subprocess
import time
import uuid
from typing import Any, Callable, Mapping, TypeVar

from environments.adb import keys
from environments.adb.keys import PROVISION_ACTION
from m2core.actions import Action, ActionError
from m2core.environment import DeviceError, Observation, StepResult, Task, UIElement
from m2core.uitree import UITreeError, parse_uiautomator_xml

_PACKAGE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*(\.[A-Za-z][A-Za-z0-9_]*)+$")
_FOCUS = re.compile(r"mCurrentFocus=Window\{\S+ \S+ ([A-Za-z][\w.]*)(?:/[^\s}]*)?\}")
_FOCUSED_APP = re.compile(r"mFocusedApp=.*?ActivityRecord\{\S+ \S+ ([A-Za-z][\w.]*)/")
_WM_SIZE = re.compile(r"(?:Override|Physical) size: (\d+)x(\d+)")
_ORIENTATION = re.compile(r"orientation=(\d)")
# what the adb server answers when the command never reached the device
_NOT_DELIVERED = ("not found", "offline", "no devices", "unauthorized", "connection refused",
                  "connect to adb server", "device still authorizing", "closed")
DUMP_PATH = "/data/local/tmp/uidump.xml"  # where adbutils dumps too
ADB_KEYBOARD_HINT = ("install ADBKeyboard (https://github.com/senzhk/ADBKeyBoard): `adb install ADBKeyboard.apk`, "
                     f"then `adb shell ime enable {keys.ADB_KEYBOARD_IME}`")
T = TypeVar("T")


def _key(name: str) -> str:
    return "".join(name.split()).casefold()


class AdbEnvironment:
    """An Android device reached through the adb server at ``host:port``.

    ``serial``: the device (``adb devices``); None takes the only one attached.
    ``port``: the adb server's port (default ``$ANDROID_ADB_SERVER_PORT`` or 5037).
    ``packages``: app name -> package, for ``open`` and for a task's ``app``.
    ``emulator_snapshots``: exact restore through AVD snapshots (emulators only).
    ``wait_scale``: multiplies the seconds a ``wait`` action sleeps on the device.
    ``settle_s``: host-side pause after each action and app start, for animations.
    ``clear_data``: ``pm clear`` the task's app on reset (wipes its data: use a test device).
    ``retries`` / ``retry_delay_s``: bounded reconnect-and-retry; ``timeout_s``: per command.
    """

    name = "adb"

    def __init__(self, serial: str | None = None, *, host: str = "127.0.0.1", port: int | None = None,
                 packages: Mapping[str, str] | None = None, emulator_snapshots: bool = False,
                 wait_scale: float = 1.0, settle_s: float = 0.0, clear_data: bool = True,
                 retries: int = 3, retry_delay_s: float = 0.25, timeout_s: float = 30.0, adb_path: str = "adb"):
        try:
            import adbutils

            from environments.adb.client import AdbClient
        except ImportError:
            raise DeviceError("the adb environment needs adbutils: pip install 'm2[adb]'") from None
        self._adbutils = adbutils
        if port is None:
            port = int(os.environ.get("ANDROID_ADB_SERVER_PORT", "5037"))
        if wait_scale < 0 or settle_s < 0 or retries < 0 or timeout_s <= 0:
            raise ValueError("wait_scale, settle_s and retries must be >= 0 and timeout_s > 0")
        self.host, self.port = host, int(port)
        self.packages = dict(packages or {})
        for app, pkg in self.packages.items():
            if not _PACKAGE.match(str(pkg)):
                raise ValueError(f"packages: {app!r} maps to {pkg!r}, which is not an Android package name")
        self.wait_scale, self.settle_s, self.clear_data = float(wait_scale), float(settle_s), bool(clear_data)
        self.retries, self.retry_delay_s, self.timeout_s = int(retries), float(retry_delay_s), float(timeout_s)
        self.adb_path = adb_path
        self._client = AdbClient(host, self.port, socket_timeout=timeout_s)
        self.serial = self._resolve(serial)
        self._device = self._client.device(self.serial)
        if emulator_snapshots and not self.serial.startswith("emulator-"):
            raise DeviceError(f"emulator_snapshots needs an emulator (serial emulator-NNNN), not {self.serial!r}")
        self.emulator_snapshots = bool(emulator_snapshots)
        self._physical: tuple[int, int] | None = None
        self._last: Observation | None = None
        self._size: tuple[int, int] | None = None
        self._adb_keyboard: bool | None = None
        self._failed = False
        self._physical_size()  # fails here, loudly, if the device cannot answer

    # -- connection ----------------------------------------------------------------------
    def _resolve(self, serial: str | None) -> str:
        try:
            listed = {d.serial: d.state for d in self._client.list()}
            if serial is not None and serial not in listed and ":" in serial:
                if "connected to" in self._client.connect(serial, timeout=self.timeout_s):
                    listed = self._wait_listed(serial)
        except (self._adbutils.AdbError, OSError) as err:
            raise DeviceError(f"cannot reach the adb server at {self.host}:{self.port}: {err}; "
                              "start it with `adb start-server`") from None
        if serial is None:
            ready = [s for s, st in listed.items() if st == "device"]
            if len(ready) != 1:
                raise DeviceError(f"{len(ready)} devices ready ({', '.join(ready) or 'none'}); "
                                  "set [environment] serial to the one to mine on (see `adb devices`)")
            return ready[0]
        state = listed.get(serial)
        if state != "device":
            why = "is not attached" if state is None else f"is {state}"
            raise DeviceError(f"device {serial} {why} (`adb devices` lists: {', '.join(listed) or 'nothing'}); "
                              "start the emulator, plug in and authorise the phone, or `adb connect HOST:PORT`")
        return serial

    def _wait_listed(self, serial: str, timeout: float = 5.0) -> dict[str, str]:
        deadline = time.monotonic() + timeout
        while True:
            listed = {d.serial: d.state for d in self._client.list()}
            if listed.get(serial) == "device" or time.monotonic() > deadline:
                return listed
            time.sleep(0.1)

    def _reconnect(self) -> None:
        self._client.forget_version()
        if ":" not in self.serial:
            return  # USB and emulators come back by themselves; the next try will tell
        try:
            if "connected to" in self._client.connect(self.serial, timeout=min(self.timeout_s, 5.0)):
                self._wait_listed(self.serial, timeout=min(self.timeout_s, 2.0))
        except (self._adbutils.AdbError, OSError):
            pass

    def _call(self, what: str, fn: Callable[[Any], T], *, idempotent: bool = True) -> T:
        """``fn(device)`` with bounded reconnect-and-retry; DeviceError when it keeps failing."""
        err: Exception | None = None
        if self._failed:  # the last call gave up: the transport may be gone, so the search's retry reconnects first
            self._failed = False
            self._reconnect()
        for attempt in range(self.retries + 1):
            try:
                return fn(self._device)
            # adbutils lets a cut transfer surface as EOFError, struct.error or a decoding error
            except (self._adbutils.AdbError, OSError, socket.timeout, EOFError, struct.error, UnicodeError,
                    _BadOutput) as e:
                err = e
                delivered = not any(s in str(e).lower() for s in _NOT_DELIVERED) and not isinstance(
                    e, ConnectionRefusedError)
                if attempt == self.retries or (delivered and not idempotent):
                    break
                time.sleep(self.retry_delay_s * (2 ** attempt))
                self._reconnect()
        self._failed = True
        raise DeviceError(f"{what} on {self.serial} failed ({_one_line(err)}) after {attempt + 1} "
                          f"attempt{'s' if attempt else ''}; check `adb devices`")

    def shell(self, command: str, what: str | None = None, *, idempotent: bool = True,
              timeout: float | None = None) -> str:
        """Run one shell command line on the device (the caller quotes its arguments)."""
        return self._call(what or " ".join(command.split()[:2]),
                          lambda d: d.shell(command, timeout=timeout or self.timeout_s), idempotent=idempotent)

    # -- Environment ---------------------------------------------------------------------
    def reset(self, task: Task) -> Observation:
        """Stop (and clear) the task's app, go home, provision or launch the task, and observe."""
        packages = []
        if task.app:
            pkg = self._package(task.app)
            if pkg is None and task.template is None:
                raise DeviceError(f"task {task.task_id}: no package for app {task.app!r}; add it to "
                                  "[environment] packages, e.g. "
                                  "packages = {\"Clock\" = \"com.google.android.deskclock\"}")
            if pkg is not None:
                packages.append(pkg)
        for pkg in packages:
            self.shell(f"am force-stop {shlex.quote(pkg)}")
            if self.clear_data:
                self.shell(f"pm clear {shlex.quote(pkg)}")
        self.shell(f"input keyevent {keys.SYSTEM_BUTTONS['Home']}")
        if task.template is not None:
            # a virtual-phone task: the virtual ADB device provisions it; a real device has no
            # receiver for the broadcast and simply starts from its home screen
            blob = base64.b64encode(json.dumps(task.to_dict(), sort_keys=True).encode()).decode()
            self.shell(f"am broadcast -a {PROVISION_ACTION} --es task {shlex.quote(blob)}", "provisioning broadcast")
        elif packages:
            error = self._launch(packages[0])
            if error:
                raise DeviceError(f"task {task.task_id}: {error}")
        self._settle()
        return self.observe()

    def health_check(self) -> None:
        """What mining needs of the device (a pool's health check): its state is ``device``,
        and a screencap and a UI dump come back.  Raises DeviceError otherwise."""
        state = self._call("get-state", lambda d: d.get_state())
        if state != "device":
            raise DeviceError(f"device {self.serial} is {state}, not ready; check `adb devices`")
        self.observe()

    def observe(self) -> Observation:
        """A screenshot and the UI dump of the device, with the foreground app."""
        png, size = self._call("screencap", self._screencap)
        elements = self._call("uiautomator dump", self._ui_tree)
        fg = self.foreground_app(elements)
        obs = Observation(width=size[0], height=size[1], elements=elements, foreground_app=fg,
                          screenshot=png, image_format="png")
        self._last, self._size = obs, size
        return obs

    def execute(self, action: Action) -> StepResult:
        """Perform ``action`` on the device (checked against the last screen's size) and let it settle."""
        if not isinstance(action, Action):
            return StepResult(ok=False, error=f"not an Action: {type(action).__name__}")
        if self._size is None:
            self._size = self.screen_size()
        width, height = self._size  # as last observed: the screen an agent's coordinates refer to
        try:
            action.check_on_screen(width, height)
        except ActionError as err:
            return StepResult(ok=False, error=str(err))
        t0 = time.monotonic()
        error = getattr(self, f"_do_{action.action}")(action)
        self._last = None if action.action != "terminate" else self._last
        if error:
            return StepResult(ok=False, error=error, cost_s=time.monotonic() - t0)
        if action.action not in ("terminate", "wait"):
            self._settle()
        return StepResult(ok=True, cost_s=time.monotonic() - t0)

    @property
    def supports_snapshot(self) -> bool:
        """Whether snapshots work here (an emulator with emulator_snapshots = true)."""
        return self.emulator_snapshots

    def snapshot(self) -> bytes:
        """Save an emulator snapshot under a fresh name; the name is the snapshot."""
        if not self.emulator_snapshots:
            raise DeviceError("snapshots need an emulator and emulator_snapshots = true")
        name = f"m2-{uuid.uuid4().hex[:12]}"
        self._emu("avd", "snapshot", "save", name)
        return name.encode()

    def restore(self, snapshot: bytes) -> None:
        """Load the emulator snapshot :meth:`snapshot` named and wait for the device."""
        if not self.emulator_snapshots:
            raise DeviceError("snapshots need an emulator and emulator_snapshots = true")
        name = bytes(snapshot).decode("ascii", "replace")
        if not re.fullmatch(r"m2-[0-9a-f]{12}", name):
            raise DeviceError(f"not an m2 emulator snapshot name: {name!r}")
        self._emu("avd", "snapshot", "load", name)
        self._last = None
        self._call("waiting for the emulator after loading a snapshot", lambda d: d.shell("echo ready"))

    def close(self) -> None:
        """Drop the last observation (the device itself stays as it is)."""
        self._last = None

    # -- what the device says ------------------------------------------------------------
    def screen_size(self) -> tuple[int, int]:
        """(width, height) as the screen is now: ``wm size`` swapped when rotated by 90/270."""
        w, h = self._physical_size()
        return (h, w) if self.rotation() % 2 else (w, h)

    def rotation(self) -> int:
        """The display's orientation (0–3) from ``dumpsys display``."""
        out = self.shell("dumpsys display", "dumpsys display")
        m = _ORIENTATION.search(out)
        if m is None:
            raise DeviceError(f"`dumpsys display` on {self.serial} has no orientation= line")
        return int(m.group(1))

    def foreground_app(self, elements: tuple[UIElement, ...] = ()) -> str:
        """The package of the focused window (``dumpsys window``), else of the UI tree."""
        out = self.shell("dumpsys window windows", "dumpsys window")
        m = _FOCUS.search(out) or _FOCUSED_APP.search(out)
        if m:
            return m.group(1)
        counts: dict[str, int] = {}
        for e in elements:
            if e.package and e.package != "com.android.systemui":
                counts[e.package] = counts.get(e.package, 0) + 1
        return max(counts, key=counts.get) if counts else ""

    def adb_keyboard_installed(self) -> bool:
        """Whether the ADB keyboard IME is installed (asked once)."""
        if self._adb_keyboard is None:
            self._adb_keyboard = keys.ADB_KEYBOARD_IME in self.shell("ime list -a -s", "ime list").split()
        return self._adb_keyboard

    def _physical_size(self) -> tuple[int, int]:
        if self._physical is None:
            out = self.shell("wm size", "wm size")
            sizes = _WM_SIZE.findall(out)
            if not sizes:
                raise DeviceError(f"`wm size` on {self.serial} said {out.strip()[:80]!r}; is it an Android device?")
            override = re.search(r"Override size: (\d+)x(\d+)", out)
            w, h = (override.groups() if override else sizes[0])
            self._physical = (int(w), int(h))
        return self._physical

    def _screencap(self, d) -> tuple[bytes, tuple[int, int]]:
        from PIL import Image, UnidentifiedImageError

        png = d.shell(["screencap", "-p"], encoding=None, timeout=self.timeout_s)
        if not png.startswith(b"\x89PNG\r\n\x1a\n"):
            raise _BadOutput(f"screencap gave {len(png)} bytes that are not a PNG: {png[:60]!r}")
        try:
            with Image.open(io.BytesIO(png)) as im:
                im.load()
                size = im.size
        except (UnidentifiedImageError, OSError, SyntaxError) as err:
            raise _BadOutput(f"screencap PNG does not decode ({err})") from None
        w, h = self._physical_size()
        if size not in ((w, h), (h, w)):
            raise DeviceError(f"screenshot is {size[0]}x{size[1]} but `wm size` says {w}x{h}; "
                              "reset an override with `adb shell wm size reset`")
        return png, size

    def _ui_tree(self, d) -> tuple[UIElement, ...]:
        """``uiautomator dump`` read back over sync and parsed, within ``timeout_s`` (adbutils'
        own ``dump_hierarchy`` waits up to 10 minutes); a damaged dump is retried like a cut PNG."""
        out = d.shell(f"rm -f {DUMP_PATH}; uiautomator dump {DUMP_PATH} && echo success", timeout=self.timeout_s)
        if "ERROR" in out or "success" not in out:
            raise _BadOutput(f"uiautomator dump said {_one_line(out)!r}")
        raw = d.sync.read_bytes(DUMP_PATH)
        try:
            return parse_uiautomator_xml(raw.decode("utf-8"))
        except (UnicodeDecodeError, UITreeError) as err:
            raise _BadOutput(f"uiautomator dump is unreadable ({_one_line(err)}, {len(raw)} bytes)") from None

    # -- actions -------------------------------------------------------------------------
    def _act(self, command: str, what: str) -> str:
        return self.shell(command, what, idempotent=False)

    def _do_click(self, a: Action) -> None:
        self._act(f"input tap {a.coordinate[0]} {a.coordinate[1]}", "tap")

    def _do_long_press(self, a: Action) -> None:
        (x, y), ms = a.coordinate, int(round((a.time or 0.0) * 1000))
        self._act(f"input swipe {x} {y} {x} {y} {ms}", "long press")

    def _do_swipe(self, a: Action) -> None:
        (x1, y1), (x2, y2) = a.coordinate, a.coordinate2
        self._act(f"input swipe {x1} {y1} {x2} {y2} 300", "swipe")

    def _do_type(self, a: Action) -> str | None:
        text = a.text or ""
        last = self._last.elements if self._last is not None else self._call("uiautomator dump", self._ui_tree)
        if not any(e.focused for e in last):
            return "type: no text field is focused (click a field first)"
        if set(text) <= keys.TYPABLE:
            for command in keys.input_text_commands(text):
                self._act(command, "input text")
            return None
        if not self.adb_keyboard_installed():
            bad = sorted({c for c in text if c not in keys.TYPABLE})[:5]
            raise DeviceError(f"cannot type {''.join(bad)!r} on {self.serial}: `input text` types printable ASCII "
                              f"only; {ADB_KEYBOARD_HINT}")
        ime = self.shell("settings get secure default_input_method", "settings get").strip()
        if ime != keys.ADB_KEYBOARD_IME:
            self.shell(f"ime enable {keys.ADB_KEYBOARD_IME}", "ime enable")
            self.shell(f"ime set {keys.ADB_KEYBOARD_IME}", "ime set")
        out = self._act(keys.adb_keyboard_command(text), "ADBKeyboard broadcast")
        if "Broadcast completed" not in out:
            raise DeviceError(f"the ADBKeyboard broadcast on {self.serial} failed: {_one_line(out)}")
        return None

    def _do_key(self, a: Action) -> str | None:
        text = a.text or ""
        if len(text) == 1 and not (text in "abcdefghijklmnopqrstuvwxyz0123456789" or text in keys.CHAR_KEYS):
            self._act(f"input keyboard text {shlex.quote(text)}", "key")
            return None
        code = keys.keycode(text)
        if code is None:
            known = ", ".join(sorted(n for n in keys.KEYCODES if len(n) > 1))
            return f"key: unknown key {text!r}; known keys: {known}"
        self._act(f"input keyboard keyevent {code}", "key")
        return None

    def _do_system_button(self, a: Action) -> None:
        self._act(f"input keyevent {keys.SYSTEM_BUTTONS[a.button]}", a.button)

    def _do_open(self, a: Action) -> str | None:
        pkg = self._package(a.text or "")
        if pkg is None:
            names = ", ".join(self.packages) or "none configured"
            return f"open: no app named {a.text!r}; installed apps: {names}"
        return self._launch(pkg)

    def _do_wait(self, a: Action) -> None:
        seconds = (a.time or 0.0) * self.wait_scale
        self._act(f"sleep {seconds!r}", "wait")

    def _do_terminate(self, a: Action) -> None:
        return None

    def _launch(self, pkg: str) -> str | None:
        out = self._act(f"monkey -p {shlex.quote(pkg)} -c android.intent.category.LAUNCHER 1", "open")
        if "No activities found" in out or "monkey aborted" in out:
            return f"open: {pkg} is not installed on {self.serial} (or has no launcher activity)"
        return None

    def _package(self, name: str) -> str | None:
        want = _key(name)
        for app, pkg in self.packages.items():
            if want in (_key(app), pkg.casefold()):
                return pkg
        return name.strip() if _PACKAGE.match(name.strip()) else None

    def _settle(self) -> None:
        if self.settle_s:
            time.sleep(self.settle_s)

    def _emu(self, *args: str) -> str:
        cmd = [self.adb_path, "-H", self.host, "-P", str(self.port), "-s", self.serial, "emu", *args]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=max(self.timeout_s, 120.0))
        except FileNotFoundError:
            raise DeviceError(f"emulator snapshots need the adb binary ({self.adb_path!r} not found)") from None
        except subprocess.TimeoutExpired:
            raise DeviceError(f"`adb emu {' '.join(args)}` on {self.serial} timed out") from None
        out = (done.stdout + done.stderr).strip()
        if done.returncode != 0 or re.search(r"^KO\b", out, re.M):
            raise DeviceError(f"`adb emu {' '.join(args)}` on {self.serial} failed: {_one_line(out)}")
        return out


class _BadOutput(Exception):
    """The device answered, but not with what the command produces (retryable)."""


def _one_line(err: object) -> str:
    text = str(err).strip() or type(err).__name__
    return text.splitlines()[0][:200]


__all__ = ["ADB_KEYBOARD_HINT", "AdbEnvironment", "PROVISION_ACTION"]
