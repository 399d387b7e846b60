"""The devices of a mining pool: what a ``[[devices]]`` entry means, and the health check.

A pool's devices come from ``m2 mine --devices N`` (N virtual phones) or from a TOML list::

    [[devices]]
    serial = "emulator-5554"        # an ADB device: the [environment] adb options apply
    [[devices]]
    console_port = 5556             # an emulator by its console port: serial emulator-5556
    [[devices]]
    kind = "virtual-phone"
    [[devices]]
    serial = "emulator-5554"
    node = "10.0.0.7"               # with engine = "ray": the host the emulator runs on

Each entry is an environment spec (``miner.config.ENVIRONMENTS``) laid over the
``[environment]`` table when both are of the same kind.

The health check asks a device for what mining needs of it: for ADB, its state
(``get-state`` is ``device``), a screencap and a UI dump; for any other environment, an
observation.  A device that fails ``attempts`` checks in a row leaves the pool.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from m2core.environment import DeviceError, Environment
from m2core.errors import ConfigError


class DeviceSpecError(ConfigError):
    """A ``[[devices]]`` entry the user must fix."""


@dataclass(frozen=True)
class DeviceSpec:
    name: str
    environment: dict[str, Any]  # the environment spec that builds it
    node: str | None = None  # on Ray: the IP of the node the device is attached to (its actor runs there)

    @property
    def kind(self) -> str:
        """The environment's kind ("virtual-phone" unless the spec says otherwise)."""
        return self.environment.get("kind", "virtual-phone")


def device_specs(entries: list[dict[str, Any]], environment: dict[str, Any]) -> list[DeviceSpec]:
    """The pool's devices from ``[[devices]]`` entries over the ``[environment]`` table."""
    base_kind = environment.get("kind", "virtual-phone")
    specs: list[DeviceSpec] = []
    for i, raw in enumerate(entries):
        if not isinstance(raw, dict):
            raise DeviceSpecError(f"devices[{i}] must be a table, e.g. {{ serial = \"emulator-5554\" }}")
        entry = dict(raw)
        name = entry.pop("name", None)
        node = entry.pop("node", None)
        if "console_port" in entry:
            port = entry.pop("console_port")
            if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
                raise DeviceSpecError(f"devices[{i}]: console_port must be a port number, not {port!r}")
            entry.setdefault("kind", "adb")
            entry["serial"] = f"emulator-{port}"  # adb names an emulator by its console port
        if "serial" in entry:
            entry.setdefault("kind", "adb")
        kind = entry.setdefault("kind", base_kind)
        if kind == "emulator":
            raise DeviceSpecError(f"devices[{i}]: an emulator is given by console_port = PORT (kind adb)")
        spec = {**environment, **entry} if kind == base_kind else entry
        name = str(name or spec.get("serial") or f"phone-{i}")
        specs.append(DeviceSpec(name, spec, str(node) if node is not None else None))
    names = [s.name for s in specs]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise DeviceSpecError(f"device {dup!r} is listed twice in [[devices]]; give each a distinct serial or name")
    return specs


def virtual_phones(n: int, environment: dict[str, Any]) -> list[dict[str, Any]]:
    """``--devices N``: N devices of the ``[environment]`` kind (virtual phones by default)."""
    kind = environment.get("kind", "virtual-phone")
    if kind != "virtual-phone":
        raise DeviceSpecError(f"--devices {n} makes N virtual phones, but [environment] is {kind!r}: "
                              "list the devices to mine on in [[devices]] (serial = ... or console_port = ...)")
    return [{"kind": "virtual-phone"} for _ in range(n)]


class DeviceUnreachable(ConfigError):
    """A device of the configuration that could not be reached when its environment was built
    (offline, not connected): a pool of several devices goes on without it."""


class UnreachableDevice:
    """A pool's device that could not be reached when the pool was built (a phone gone
    offline while a run was interrupted): it fails every health check with the reason, so the
    pool quarantines it and the log says why, and it does nothing else."""

    def __init__(self, reason: str) -> None:
        self.reason = reason

    def health_check(self) -> None:
        """Always fails: the device was unreachable."""
        raise DeviceError(self.reason)

    def reset(self, task: Any) -> Any:
        """Never succeeds (the device was unreachable)."""
        raise DeviceError(self.reason)

    def observe(self) -> Any:
        """Never succeeds (the device was unreachable)."""
        raise DeviceError(self.reason)

    def execute(self, action: Any) -> Any:
        """Never succeeds (the device was unreachable)."""
        raise DeviceError(self.reason)

    def supports_snapshot(self) -> bool:
        """No snapshots on a device that is not there."""
        return False

    def snapshot(self) -> bytes:
        """Never succeeds (the device was unreachable)."""
        raise DeviceError(self.reason)

    def restore(self, snapshot: bytes) -> None:
        """Never succeeds (the device was unreachable)."""
        raise DeviceError(self.reason)

    def close(self) -> None:
        """Nothing to close."""


def check(env: Environment) -> None:
    """One health check; raises DeviceError (or another error) when the device is not fit."""
    own = getattr(env, "health_check", None)
    if callable(own):
        own()
        return
    obs = env.observe()
    if not obs.screenshot:
        raise DeviceError("the device returned an empty screenshot")


def healthy(env: Environment, attempts: int = 3, delay_s: float = 0.2) -> tuple[bool, str, int]:
    """(fit, last failure as one line, checks tried): up to ``attempts`` checks, stopping at
    the first that passes, with a growing pause between them (a transient drop recovers)."""
    last = ""
    for i in range(attempts):
        try:
            check(env)
            return True, "", i + 1
        except Exception as err:  # noqa: BLE001 - whatever the device does, it failed the check
            last = f"{type(err).__name__}: {(str(err).strip().splitlines() or [''])[0][:300]}"
            if i + 1 < attempts:
                time.sleep(delay_s * (2 ** i))
    return False, last, attempts
