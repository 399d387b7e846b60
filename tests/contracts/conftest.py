"""The adb server and virtual ADB devices of tests/adb, for the environment contract."""

from tests.adb.conftest import adb_device, adb_server, emulator_device  # noqa: F401  (fixtures)
