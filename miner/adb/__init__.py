"""The ADB environment: a real phone or emulator through adbutils (:class:`AdbEnvironment`),
and the key and broadcast conventions it shares with the virtual ADB device
(:mod:`miner.adb.keys`; the device itself is :mod:`miner.phone.adbd`).

    from miner.adb import AdbEnvironment
"""

from __future__ import annotations

from miner.adb.environment import AdbEnvironment
from miner.adb.keys import PROVISION_ACTION

__all__ = ["AdbEnvironment", "PROVISION_ACTION"]
