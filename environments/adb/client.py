"""The adbutils client the ADB environment talks to the adb server through.

adbutils asks the server for its version before every shell or sync command it sends a
device by serial (``host:tport:serial`` needs server 41 or newer): one more connection per
command, and adbutils closes each with a 10 ms pause.  One server's version does not change
while it runs, so it is asked once, and again only after :meth:`forget_version` (a
reconnect: the server may have been restarted, by another adb)."""

from __future__ import annotations

import adbutils


class AdbClient(adbutils.AdbClient):
    _version: int | None = None

    def server_version(self) -> int:
        """The ADB server's version, asked once and remembered."""
        if self._version is None:
            self._version = super().server_version()
        return self._version

    def forget_version(self) -> None:
        """Forget the remembered server version (the server may have restarted)."""
        self._version = None


__all__ = ["AdbClient"]
