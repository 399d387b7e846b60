"""The virtual ADB device's wire protocol and shell commands see it through two small
protocols (environments.phone.adbd.interfaces); the device satisfies both."""

from __future__ import annotations

import typing

from environments.phone.adbd import VirtualAdbDevice
from environments.phone.adbd.interfaces import ShellDevice, WireDevice


def test_the_device_is_what_the_protocol_and_the_shell_see():
    dev = VirtualAdbDevice(idle_timeout=None)
    for seen in (WireDevice, ShellDevice):
        assert isinstance(dev, seen), seen.__name__
        members = set(typing.get_type_hints(seen)) | {n for n in vars(seen) if not n.startswith("_")}
        missing = sorted(m for m in members if not hasattr(dev, m))
        assert not missing, f"{seen.__name__}: the device lacks {missing}"
