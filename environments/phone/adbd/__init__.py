"""The virtual ADB device: the virtual phone served over the ADB device protocol, so that the
real adb server and :class:`environments.adb.AdbEnvironment` drive it as they drive a phone.

    from environments.phone.adbd import VirtualAdbDevice, virtual_packages

By concern: :mod:`~environments.phone.adbd.device` (lifecycle: listening, connections, the emulator
console, provisioning), :mod:`~environments.phone.adbd.shell` (the shell commands),
:mod:`~environments.phone.adbd.protocol` (the wire protocol: packets, streams, ``shell:`` and
``sync:``), with :mod:`~environments.phone.adbd.sh` (the command-line parser) and
:mod:`~environments.phone.adbd.faults` (injected faults).  The protocol and the shell see the
device through :mod:`~environments.phone.adbd.interfaces` (``WireDevice``, ``ShellDevice``), so
neither imports the device's module.
"""

from __future__ import annotations

from environments.phone.adbd.device import VirtualAdbDevice
from environments.phone.apps import APPS


def virtual_packages() -> dict[str, str]:
    """The virtual phone's app names -> packages (the ``packages`` mapping for its device)."""
    return {a.name: a.package for a in APPS.values() if a.id != "launcher"}


__all__ = ["VirtualAdbDevice", "virtual_packages"]
