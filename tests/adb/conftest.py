"""The real adb server on a free port, and virtual ADB devices connected to it.

Everything listens on 127.0.0.1; every wait is bounded; the server is killed and the
devices stopped at teardown (and the devices stop by themselves when idle)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from dataclasses import dataclass

import pytest

from miner.adb import AdbEnvironment
from miner.phone.adbd import VirtualAdbDevice, virtual_packages

ADB = shutil.which("adb")  # .ci/install puts Debian's adb package in place


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class AdbServer:
    port: int

    @property
    def env(self) -> dict[str, str]:
        return dict(os.environ, ANDROID_ADB_SERVER_PORT=str(self.port))

    def adb(self, *args: str, timeout: float = 20) -> str:
        done = subprocess.run([ADB, *args], env=self.env, capture_output=True, text=True, timeout=timeout)
        return done.stdout + done.stderr

    def connect(self, device: VirtualAdbDevice, timeout: float = 10) -> str:
        """``adb connect`` the device and wait until ``adb devices`` lists it as ``device``."""
        out = self.adb("connect", device.serial)
        assert "connected to" in out, out
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if f"{device.serial}\tdevice" in self.adb("devices"):
                return device.serial
            time.sleep(0.1)
        raise AssertionError(f"{device.serial} never became 'device': {self.adb('devices')}")


@pytest.fixture(scope="session")
def adb_server():
    pytest.importorskip("adbutils")
    if ADB is None:
        pytest.skip("the adb binary is not installed (apt-get install adb)")
    port = free_port()
    server = AdbServer(port)
    out = subprocess.run([ADB, "start-server"], env=server.env, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    try:
        yield server
    finally:
        subprocess.run([ADB, "kill-server"], env=server.env, capture_output=True, timeout=30)


@pytest.fixture
def make_device(adb_server):
    """make_device(task=..., adb_keyboard=...) -> (device, AdbEnvironment) through the adb server."""
    made = []

    def make(task=None, *, adb_keyboard=False, env_kw=None, **kw):
        dev = VirtualAdbDevice(task=task, adb_keyboard=adb_keyboard, idle_timeout=120, **kw).start()
        made.append(dev)
        adb_server.connect(dev)
        env = AdbEnvironment(dev.serial, port=adb_server.port, packages=virtual_packages(),
                             **{"retries": 2, "retry_delay_s": 0.05, "timeout_s": 10, **(env_kw or {})})
        return dev, env

    yield make
    for dev in made:
        dev.stop()
        adb_server.adb("disconnect", dev.serial)
