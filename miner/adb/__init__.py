"""The ADB half of the environments: a real phone or emulator through adbutils
(:class:`AdbEnvironment`), and the virtual phone served over the ADB device protocol
(:class:`VirtualAdbDevice`) so that the first is tested without an emulator.

    from miner.adb import AdbEnvironment, VirtualAdbDevice, virtual_packages
"""

from __future__ import annotations

from miner.adb.device import PROVISION_ACTION, VirtualAdbDevice
from miner.adb.environment import AdbEnvironment


def virtual_packages() -> dict[str, str]:
    """The virtual phone's app names -> packages (the ``packages`` mapping for its device)."""
    from miner.phone.apps import APPS

    return {a.name: a.package for a in APPS.values() if a.id != "launcher"}


__all__ = ["AdbEnvironment", "PROVISION_ACTION", "VirtualAdbDevice", "virtual_packages"]
