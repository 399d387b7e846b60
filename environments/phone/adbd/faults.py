"""Fault modes of the virtual ADB device: what a real phone, cable or adbd does wrong.

    dev = VirtualAdbDevice(...)
    dev.faults.add("truncated_png")                          # the next screencap is cut short
    dev.faults.add("malformed_xml", times=None, after=2)     # every uiautomator dump after two good ones
    dev.faults.add("drop", command="screencap")              # the connection dies mid-answer
    dev.faults.add("hang", command="input tap", times=2)     # two taps that never answer

``m2 sim adbd --fault KIND[:times=N,after=N,command=PREFIX]`` does the same from the
command line.  A fault fires on a shell command line (or ``sync:RECV PATH``) that contains
its ``command``; ``after`` lets that many matching commands through first; ``times`` is how
often it fires (None: every time).  The ADB environment must turn each into a
:class:`~m2core.environment.DeviceError` after bounded retries — never a crash, never a hang.
"""

from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass

from m2core.errors import UsageError

KINDS: dict[str, str] = {
    "truncated_png": "screencap answers only the first half of its PNG",
    "malformed_xml": "uiautomator dump writes an XML file cut short, with a byte that is not UTF-8",
    "drop": "the connection drops in the middle of a transfer (a shell answer or a sync RECV)",
    "hang": "a shell command never answers, until the host gives up on it",
}
# what each fault applies to when no command is given
DEFAULT_COMMAND = {"truncated_png": "screencap", "malformed_xml": "uiautomator dump", "drop": "", "hang": ""}
HANG_LIMIT_S = 120.0  # a hung command's thread gives up by itself after this long


class FaultError(UsageError):
    """A fault specification that cannot be used; the message says what is wrong."""


@dataclass
class Fault:
    """One armed fault: its kind, how often it still fires, how many matching commands it lets through first."""

    kind: str
    times: int | None = 1  # None: every time
    after: int = 0
    command: str | None = None

    @property
    def matches(self) -> str:
        """The text a command line must contain for this fault to fire."""
        return DEFAULT_COMMAND[self.kind] if self.command is None else self.command


class Faults:
    """The faults armed on one device (thread-safe: streams run in their own threads)."""

    def __init__(self) -> None:
        self._armed: list[Fault] = []
        self._lock = threading.Lock()
        self.fired: Counter = Counter()  # kind -> how often it fired

    def add(self, kind: str, *, times: int | None = 1, after: int = 0, command: str | None = None) -> Fault:
        """Arm a fault (see the module's docstring); FaultError for an unknown kind or a bad count."""
        if kind not in KINDS:
            raise FaultError(f"unknown fault {kind!r}; choose one of: {', '.join(KINDS)}")
        if (times is not None and times < 1) or after < 0:
            raise FaultError("a fault fires at least once (times >= 1) after zero or more commands (after >= 0)")
        fault = Fault(kind, times, after, command)
        with self._lock:
            self._armed.append(fault)
        return fault

    def clear(self) -> None:
        """Disarm every fault."""
        with self._lock:
            self._armed.clear()

    def take(self, kind: str, line: str) -> bool:
        """Whether ``kind`` fires for this command line (and count it if so)."""
        with self._lock:
            for fault in self._armed:
                if fault.kind != kind or fault.matches not in line:
                    continue
                if fault.after:
                    fault.after -= 1
                    return False
                if fault.times is not None:
                    fault.times -= 1
                    if fault.times == 0:
                        self._armed.remove(fault)
                self.fired[kind] += 1
                return True
        return False


def parse_spec(spec: str) -> Fault:
    """``KIND[:times=N|always,after=N,command=PREFIX]`` as the :class:`Fault` it names (arm it with
    :meth:`Faults.add`)."""
    kind, _, rest = spec.partition(":")
    fault = Fault(kind.strip())
    if fault.kind not in KINDS:
        raise FaultError(f"unknown fault {fault.kind!r} in {spec!r}; choose one of: {', '.join(KINDS)}")
    for part in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, value = part.partition("=")
        if not eq or key not in ("times", "after", "command"):
            raise FaultError(f"fault option {part!r} in {spec!r}: use times=N|always, after=N or command=PREFIX")
        if key == "command":
            fault.command = value
        elif key == "times" and value == "always":
            fault.times = None
        else:
            try:
                number = int(value)
            except ValueError:
                raise FaultError(f"fault option {part!r} in {spec!r}: {key} must be a whole number") from None
            if key == "times":
                fault.times = number
            else:
                fault.after = number
    return fault


__all__ = ["DEFAULT_COMMAND", "Fault", "FaultError", "Faults", "HANG_LIMIT_S", "KINDS", "parse_spec"]
