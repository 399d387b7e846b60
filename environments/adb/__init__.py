"""The ADB environment: a real phone or emulator through adbutils (:class:`AdbEnvironment`),
and the key and broadcast conventions it shares with the virtual ADB device
(:mod:`environments.adb.keys`; the device itself is :mod:`environments.phone.adbd`).

    from environments.adb import AdbEnvironment
"""

from __future__ import annotations

from environments.adb.environment import AdbEnvironment
from environments.adb.keys import PROVISION_ACTION

__all__ = ["AdbEnvironment", "PROVISION_ACTION"]
