"""`m2 sim adbd` and the `[environment] kind = "adb"` configuration."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

from environments.adb import AdbEnvironment
from environments.phone.adbd import VirtualAdbDevice, virtual_packages
from m2.cli import cli
from miner import config as mconfig

from .conftest import free_port


@pytest.mark.slow  # fast siblings stay in the fast tier
def test_sim_adbd_serves_until_idle(adb_server):
    # idle: no traffic for this long, counted from the start and from each command; long enough that
    # a busy machine's slow adb calls below are not mistaken for an idle device
    idle = 8
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-c", "from m2.cli import main; main()", "sim", "adbd", "--port",
                             str(port), "--task", "settings.wifi", "--seed", "1", "--idle-timeout", str(idle), "-v"],
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        assert f"on 127.0.0.1:{port}; connect with: adb connect 127.0.0.1:{port}" in line
        assert "settings.wifi#s1" in line
        serial = f"127.0.0.1:{port}"
        assert "connected to" in adb_server.adb("connect", serial)
        deadline = time.monotonic() + 10
        while f"{serial}\tdevice" not in adb_server.adb("devices"):
            assert time.monotonic() < deadline
            time.sleep(0.1)
        assert adb_server.adb("-s", serial, "shell", "wm", "size").strip() == "Physical size: 1080x2400"
        _, err = proc.communicate(timeout=30)  # stops by itself once idle
        assert proc.returncode == 0
        assert "adbd: wm size" in err and f"stopped (idle for {idle} s" in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        adb_server.adb("disconnect", f"127.0.0.1:{port}")


def test_sim_adbd_user_errors_are_one_line():
    r = CliRunner().invoke(cli, ["sim", "adbd", "--task", "no.such", "--idle-timeout", "1"])
    assert r.exit_code != 0 and "unknown task template 'no.such'" in r.output


def test_config_builds_an_adb_environment(adb_server):
    dev = VirtualAdbDevice(idle_timeout=60).start()
    try:
        adb_server.connect(dev)
        cfg = mconfig.MiningConfig.from_dict({"environment": {
            "kind": "adb", "serial": dev.serial, "port": adb_server.port, "packages": virtual_packages(),
            "wait_scale": 0.5, "emulator_snapshots": False}})
        env = mconfig.build_environment(cfg)
        assert isinstance(env, AdbEnvironment) and env.wait_scale == 0.5 and env.packages["Maps"] == "com.m2.maps"
        assert env.observe().foreground_app == "com.m2.launcher"
    finally:
        dev.stop()


@pytest.mark.parametrize("spec, message", [
    ({"serial": "x", "colour": 1}, "unknown key 'colour' for adb"),
    ({"packages": ["com.a"]}, "packages must be a table"),
    ({"packages": {"A": "not a package"}}, "not an Android package name"),
])
def test_config_errors_are_one_line(spec, message, adb_server):
    cfg = mconfig.MiningConfig.from_dict({"environment": {"kind": "adb", "port": adb_server.port, **spec}})
    with pytest.raises(mconfig.ConfigError, match=message):
        mconfig.build_environment(cfg)


def test_config_error_for_a_missing_device(adb_server):
    cfg = mconfig.MiningConfig.from_dict({"environment": {
        "kind": "adb", "serial": "emulator-5998", "port": adb_server.port}})
    with pytest.raises(mconfig.ConfigError, match=r"environment \(adb\): device emulator-5998 is not attached"):
        mconfig.build_environment(cfg)
