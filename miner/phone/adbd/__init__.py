"""The virtual ADB device: the virtual phone served over the ADB device protocol, so that the
real adb server and :class:`miner.adb.AdbEnvironment` drive it as they drive a phone.

    from miner.phone.adbd import VirtualAdbDevice, virtual_packages

By concern: :mod:`~miner.phone.adbd.device` (lifecycle: listening, connections, the emulator
console, provisioning), :mod:`~miner.phone.adbd.shell` (the shell commands), :mod:`~miner.phone.adbd.protocol`
(the wire protocol: packets, streams, ``shell:`` and ``sync:``), with :mod:`~miner.phone.adbd.sh`
(the command-line parser) and :mod:`~miner.phone.adbd.faults` (injected faults).
"""

from __future__ import annotations

from miner.phone.adbd.device import VirtualAdbDevice
from miner.phone.apps import APPS


def virtual_packages() -> dict[str, str]:
    """The virtual phone's app names -> packages (the ``packages`` mapping for its device)."""
    return {a.name: a.package for a in APPS.values() if a.id != "launcher"}


__all__ = ["VirtualAdbDevice", "virtual_packages"]
