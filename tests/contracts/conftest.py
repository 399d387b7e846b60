"""The adb server and virtual ADB devices of tests/adb, for the environment contract."""

from tests.adb.conftest import adb_server, emulator_device, make_device  # noqa: F401  (fixtures)
