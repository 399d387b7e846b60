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

from environments.adb import AdbEnvironment
from environments.phone.adbd import VirtualAdbDevice, virtual_packages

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


def _attached(adb_server, dev, env_kw=None):
    adb_server.connect(dev)
    return AdbEnvironment(dev.serial, port=adb_server.port, packages=virtual_packages(),
                          **{"retries": 2, "retry_delay_s": 0.05, "timeout_s": 10, **(env_kw or {})})


@pytest.fixture
def make_device(adb_server):
    """make_device(task=..., adb_keyboard=...) -> (device, AdbEnvironment) through the adb server."""
    made = []

    def make(task=None, *, adb_keyboard=False, env_kw=None, **kw):
        dev = VirtualAdbDevice(task=task, adb_keyboard=adb_keyboard, idle_timeout=120, **kw).start()
        made.append(dev)
        return dev, _attached(adb_server, dev, env_kw)

    yield make
    for dev in made:
        dev.stop()
        adb_server.adb("disconnect", dev.serial)


@pytest.fixture(scope="module")
def adb_device(adb_server):
    """One (device, AdbEnvironment) for a module whose tests each begin with ``env.reset``."""
    dev = VirtualAdbDevice(idle_timeout=300).start()
    try:
        yield dev, _attached(adb_server, dev)
    finally:
        dev.stop()
        adb_server.adb("disconnect", dev.serial)


def _emulator_ports():
    """A free (console, adb) pair inside the range a fresh adb server scans for emulators."""
    for console in range(5584, 5552, -2):
        try:
            with socket.socket() as a, socket.socket() as b:
                a.bind(("127.0.0.1", console))
                b.bind(("127.0.0.1", console + 1))
            return console
        except OSError:
            continue
    pytest.skip("no free emulator port pair in 5554..5585")


@pytest.fixture(scope="module")
def emulator_device(adb_server):
    """(device, AdbEnvironment with emulator snapshots): a virtual device on an emulator port
    pair, found by a fresh adb server as ``emulator-N`` (a server scans those ports when it
    starts), whose ``adb emu avd snapshot save|load`` reach the device's console."""
    console = _emulator_ports()
    dev = VirtualAdbDevice(port=console + 1, console_port=console, idle_timeout=300).start()
    server = AdbServer(free_port())
    subprocess.run([ADB, "start-server"], env=server.env, capture_output=True, timeout=30)
    try:
        serial = f"emulator-{console}"
        deadline = time.monotonic() + 10
        while f"{serial}\tdevice" not in server.adb("devices"):
            assert time.monotonic() < deadline, server.adb("devices")
            time.sleep(0.1)
        yield dev, AdbEnvironment(serial, port=server.port, packages=virtual_packages(), emulator_snapshots=True)
    finally:
        subprocess.run([ADB, "kill-server"], env=server.env, capture_output=True, timeout=30)
        dev.stop()
