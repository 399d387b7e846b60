"""The ADB transport's packets, device side: a 24-byte little-endian header (command, arg0,
arg1, data length, data checksum, magic = command ^ 0xffffffff) and up to maxdata bytes.

    CNXN(version, maxdata, "host::features=...")   host -> device, answered in kind
    OPEN(local-id, 0, "service\\0")                 opens a stream (shell:, sync:, ...)
    OKAY(local-id, remote-id)                      stream ready / one WRTE consumed
    WRTE(local-id, remote-id, data)                data; the sender waits for OKAY
    CLSE(local-id, remote-id)                      stream closed
"""

from __future__ import annotations

import socket
import struct

A_SYNC = 0x434E5953
A_CNXN = 0x4E584E43
A_OPEN = 0x4E45504F
A_OKAY = 0x59414B4F
A_CLSE = 0x45534C43
A_WRTE = 0x45545257
A_AUTH = 0x48545541
A_STLS = 0x534C5453
NAMES = {A_SYNC: "SYNC", A_CNXN: "CNXN", A_OPEN: "OPEN", A_OKAY: "OKAY", A_CLSE: "CLSE", A_WRTE: "WRTE",
         A_AUTH: "AUTH", A_STLS: "STLS"}

A_VERSION = 0x01000001  # skips checksums on the host side; we still send them
MAX_PAYLOAD = 256 * 1024
HEADER = struct.Struct("<6I")


class ProtocolError(ConnectionError):
    """The peer sent something that is not an ADB packet."""


def checksum(data: bytes) -> int:
    return sum(data) & 0xFFFFFFFF


def pack(command: int, arg0: int, arg1: int, data: bytes = b"") -> bytes:
    return HEADER.pack(command, arg0, arg1, len(data), checksum(data), command ^ 0xFFFFFFFF) + data


def recv_exact(sock: socket.socket, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise ConnectionResetError("peer closed the connection")
        buf += chunk
    return bytes(buf)


def read_packet(sock: socket.socket, max_payload: int = 1024 * 1024) -> tuple[int, int, int, bytes]:
    """(command, arg0, arg1, data); raises ProtocolError for a malformed packet."""
    command, arg0, arg1, length, check, magic = HEADER.unpack(recv_exact(sock, HEADER.size))
    if magic != command ^ 0xFFFFFFFF:
        raise ProtocolError(f"bad magic for command 0x{command:08x}")
    if length > max_payload:
        raise ProtocolError(f"payload of {length} bytes exceeds {max_payload}")
    data = recv_exact(sock, length) if length else b""
    if check and check != checksum(data):
        raise ProtocolError(f"bad checksum on {NAMES.get(command, hex(command))}")
    return command, arg0, arg1, data


__all__ = ["A_CLSE", "A_CNXN", "A_OKAY", "A_OPEN", "A_VERSION", "A_WRTE", "MAX_PAYLOAD", "ProtocolError",
           "pack", "read_packet"]
