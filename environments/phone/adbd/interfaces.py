"""The virtual ADB device as its two halves see it.

:mod:`~environments.phone.adbd.protocol` (the wire protocol) types against :class:`WireDevice`,
:mod:`~environments.phone.adbd.shell` (the shell commands) against :class:`ShellDevice`;
:class:`~environments.phone.adbd.device.VirtualAdbDevice` satisfies both.  So neither half
imports the device's module, and the device imports both: no import circle, type-only
imports included.

    device.py ──> protocol.py ──> interfaces.py
        └───────> shell.py ─────────┘
"""

from __future__ import annotations

import threading
from typing import Any, Protocol, runtime_checkable

from environments.phone import VirtualPhone
from environments.phone.adbd.faults import Faults
from m2core.actions import Action
from m2core.environment import Task


@runtime_checkable
class WireDevice(Protocol):
    """What a connection and its streams use of the device: its state, its shell, its files."""

    stopping: threading.Event  # set when the device stops: connections and hung commands end
    lock: threading.RLock  # the phone, the files and the logs
    faults: Faults
    commands: list[str]  # every shell command line received, verbatim
    files: dict[str, bytes]  # the device's files, by path (what sync: serves)
    connections: list[Any]  # the open protocol.Connection objects; one removes itself when it ends

    def touch(self) -> None:
        """Note traffic now (the idle timeout counts from the last)."""

    def busy_delta(self, d: int) -> None:
        """Count a stream that starts (+1) or ends (-1); a busy device does not stop for idleness."""

    def banner(self) -> bytes:
        """The device's CNXN banner (its properties and features)."""

    def run_shell(self, line: str) -> bytes:
        """Run one ``shell:`` command line; the merged stdout and stderr."""

    def stat(self, path: str) -> tuple[int, int, int]:
        """``(mode, size, mtime)`` of a path; zeros when it does not exist."""


@runtime_checkable
class ShellDevice(Protocol):
    """What the shell commands use of the device: the phone, its files, apps and input methods."""

    phone: VirtualPhone
    faults: Faults
    files: dict[str, bytes]
    packages: dict[str, str]  # package -> app id
    ime: str  # the selected input method
    imes: list[str]  # the installed input methods
    model: str  # ro.product.model
    real_sleep: bool  # ``sleep S`` also sleeps S seconds of real time
    provisioned: Any  # the phone's state at the task's start (``pm clear`` restores an app's data from it)

    def act(self, action: Action) -> str | None:
        """Carry an action out on the phone; the phone's error, if it refused."""

    def app_of(self, package: str) -> str | None:
        """The app id of a package; None for a package not installed."""

    def activity_of(self, app_id: str) -> str:
        """The resumed activity's name (``package/.Activity``) of an app."""

    def provision(self, task: Task | None) -> None:
        """Put the phone at ``task``'s start."""

    def stat(self, path: str) -> tuple[int, int, int]:
        """``(mode, size, mtime)`` of a path; zeros when it does not exist."""


__all__ = ["ShellDevice", "WireDevice"]
