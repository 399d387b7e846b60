"""The ADB wire protocol, device side: the transport's packets, a connection and its streams,
the ``shell:`` and ``sync:`` services.  Packets: a 24-byte little-endian header (command, arg0,
arg1, data length, data checksum, magic = command ^ 0xffffffff) and up to maxdata bytes.

    CNXN(version, maxdata, "host::features=...")   host -> device, answered in kind
    OPEN(local-id, 0, "service\\0")                 opens a stream (shell:, sync:, ...)
    OKAY(local-id, remote-id)                      stream ready / one WRTE consumed
    WRTE(local-id, remote-id, data)                data; the sender waits for OKAY
    CLSE(local-id, remote-id)                      stream closed
"""

from __future__ import annotations

import contextlib
import queue
import socket
import struct
import threading
import time
from typing import Callable

from environments.phone.adbd.faults import HANG_LIMIT_S
from environments.phone.adbd.interfaces import WireDevice

SYNC_CHUNK = 64 * 1024
OKAY_TIMEOUT_S = 30.0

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
    """The ADB packet checksum: the sum of the payload's bytes, modulo 2**32."""
    return sum(data) & 0xFFFFFFFF


def pack(command: int, arg0: int, arg1: int, data: bytes = b"") -> bytes:
    """One ADB packet: the 24-byte header (command, args, length, checksum, magic) and the payload."""
    return HEADER.pack(command, arg0, arg1, len(data), checksum(data), command ^ 0xFFFFFFFF) + data


def recv_exact(sock: socket.socket, n: int) -> bytes:
    """Exactly ``n`` bytes from the socket; ConnectionError when the peer closes first."""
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


# -- the device side: a connection and its streams ------------------------------------
class Stream:
    """One OPENed service: incoming data, and credit to send the next WRTE."""

    def __init__(self, conn: "Connection", local_id: int, remote_id: int):
        self.conn, self.local_id, self.remote_id = conn, local_id, remote_id
        self.inbox: queue.Queue[bytes | None] = queue.Queue()
        self.credit = threading.Event()
        self.credit.set()
        self.closed = False
        self.drop = False  # the "drop" fault: the connection dies halfway through the next write
        self._buf = bytearray()

    def write(self, data: bytes) -> None:
        """Send data to the host in WRTE packets of at most max_payload, each once the host's OKAY
        came for the one before (a ``drop`` fault cuts it short and closes the connection)."""
        step = self.conn.max_payload
        if self.drop:
            data = data[: len(data) // 2]
        for i in range(0, len(data), step):
            if not self.credit.wait(OKAY_TIMEOUT_S) or self.closed:
                raise ConnectionError("the host stopped reading")
            self.credit.clear()
            if self.closed:
                raise ConnectionError("stream closed by the host")
            self.conn.send(A_WRTE, self.local_id, self.remote_id, data[i:i + step])
        if self.drop:
            self.conn.close()
            raise ConnectionError("the connection dropped in the middle of a transfer (fault)")
        # the last WRTE's OKAY may still be in flight: wait for it, so CLSE comes after it
        self.credit.wait(OKAY_TIMEOUT_S)

    def hang(self, stopping: threading.Event) -> None:
        """Answer nothing until the host closes the stream (its timeout) or the device stops."""
        deadline = time.monotonic() + HANG_LIMIT_S
        while not self.closed and not stopping.is_set() and time.monotonic() < deadline:
            time.sleep(0.05)

    def read_exact(self, n: int) -> bytes:
        """Exactly ``n`` bytes the host wrote to this stream; ConnectionError when it closes first."""
        while len(self._buf) < n:
            chunk = self.inbox.get(timeout=OKAY_TIMEOUT_S)
            if chunk is None:
                raise ConnectionError("stream closed by the host")
            self._buf += chunk
        out = bytes(self._buf[:n])
        del self._buf[:n]
        return out

    def close(self) -> None:
        """Close this stream (CLSE to the host, once) and forget it."""
        if not self.closed:
            self.closed = True
            self.conn.send(A_CLSE, self.local_id, self.remote_id)
        self.conn.streams.pop(self.local_id, None)


class Connection:
    """One TCP connection from an adb server: reads packets, runs each stream in a thread."""

    def __init__(self, device: WireDevice, sock: socket.socket):
        self.device, self.sock = device, sock
        self.sock.settimeout(None)  # blocking reads; close() wakes them
        with contextlib.suppress(OSError):  # small packets (OKAY, headers) must not wait for Nagle
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.max_payload = 4096
        self.streams: dict[int, Stream] = {}
        self._next_id = 1
        self._send_lock = threading.Lock()
        self._closed = False

    def send(self, command: int, arg0: int, arg1: int, data: bytes = b"") -> None:
        """Send one packet on the transport (thread-safe); ConnectionError once it is closed."""
        with self._send_lock:
            if self._closed:
                raise ConnectionError("transport closed")
            self.sock.sendall(pack(command, arg0, arg1, data))

    def close(self) -> None:
        """Close the transport: every stream ends, the socket is shut."""
        self._closed = True
        for s in list(self.streams.values()):
            s.closed = True
            s.inbox.put(None)
            s.credit.set()
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            self.sock.close()

    def run(self) -> None:
        """Serve the transport until the host or the device closes it: CNXN, OPEN, WRTE, OKAY, CLSE."""
        dev = self.device
        try:
            while not dev.stopping.is_set() and not self._closed:
                command, arg0, arg1, data = read_packet(self.sock)
                dev.touch()
                self._handle(command, arg0, arg1, data)
        except (OSError, ProtocolError):
            pass
        finally:
            self.close()
            with contextlib.suppress(ValueError):
                dev.connections.remove(self)

    def _handle(self, command: int, arg0: int, arg1: int, data: bytes) -> None:
        if command == A_CNXN:
            self.max_payload = max(1024, min(arg1 or 4096, MAX_PAYLOAD))
            self.send(A_CNXN, min(arg0, A_VERSION), MAX_PAYLOAD, self.device.banner())
        elif command == A_OPEN:
            service = data.rstrip(b"\0").decode("utf-8", "replace")
            handler = self._service(service)
            if handler is None:
                self.send(A_CLSE, 0, arg0)
                return
            local = self._next_id
            self._next_id += 1
            stream = Stream(self, local, arg0)
            self.streams[local] = stream
            self.send(A_OKAY, local, arg0)
            t = threading.Thread(target=self._serve, args=(stream, handler), daemon=True,
                                 name=f"adbd-stream-{service[:16]}")
            t.start()
        elif command == A_OKAY:
            s = self.streams.get(arg1)
            if s is not None:
                s.credit.set()
        elif command == A_WRTE:
            s = self.streams.get(arg1)
            if s is not None:
                s.inbox.put(data)
                self.send(A_OKAY, s.local_id, s.remote_id)
        elif command == A_CLSE:
            s = self.streams.pop(arg1, None)
            if s is not None:
                s.closed = True
                s.inbox.put(None)
                s.credit.set()
        # AUTH/STLS never come: this device does not ask for them

    def _service(self, service: str) -> Callable[[Stream], None] | None:
        for prefix in ("shell:", "exec:"):
            if service.startswith(prefix):
                line = service[len(prefix):]
                return (lambda s: s.write(b"interactive shells are not supported by the virtual device; "
                                          b"run: adb shell COMMAND\n")) if not line.strip() else \
                    (lambda s: self._shell(s, line))
        if service == "sync:":
            return self._sync
        return None

    def _shell(self, s: Stream, line: str) -> None:
        dev = self.device
        if dev.faults.take("hang", line):
            with dev.lock:
                dev.commands.append(line)  # received, never answered
            s.hang(dev.stopping)
            return
        out = dev.run_shell(line)
        s.drop = dev.faults.take("drop", line)
        s.write(out)

    def _serve(self, stream: Stream, handler: Callable[[Stream], None]) -> None:
        self.device.busy_delta(1)
        try:
            handler(stream)
        except (ConnectionError, OSError, queue.Empty):
            pass
        finally:
            self.device.busy_delta(-1)
            self.device.touch()
            with contextlib.suppress(ConnectionError, OSError):
                stream.close()

    # -- sync: STAT / RECV / SEND / LIST / QUIT (v1) --------------------------------------
    def _sync(self, s: Stream) -> None:
        dev = self.device
        while True:
            head = s.read_exact(8)
            cmd, n = head[:4], struct.unpack("<I", head[4:])[0]
            if cmd == b"QUIT":
                return
            if n > 4096:
                s.write(_sync_fail("path too long"))
                return
            path = s.read_exact(n).decode("utf-8", "replace")
            if cmd == b"STAT":
                s.write(b"STAT" + struct.pack("<3I", *dev.stat(path)))
            elif cmd == b"RECV":
                with dev.lock:
                    data = dev.files.get(path)
                if data is None:
                    s.write(_sync_fail("No such file or directory"))
                    continue
                s.drop = dev.faults.take("drop", f"sync:RECV {path}")
                out = bytearray()
                for i in range(0, len(data), SYNC_CHUNK):
                    out += b"DATA" + struct.pack("<I", len(data[i:i + SYNC_CHUNK])) + data[i:i + SYNC_CHUNK]
                s.write(bytes(out) + b"DONE" + struct.pack("<I", 0))
            elif cmd == b"SEND":
                target = path.rsplit(",", 1)[0]
                buf = bytearray()
                while True:
                    h = s.read_exact(8)
                    kind, m = h[:4], struct.unpack("<I", h[4:])[0]
                    if kind == b"DATA":
                        buf += s.read_exact(m)
                    elif kind == b"DONE":
                        break
                    else:
                        s.write(_sync_fail(f"unexpected {kind!r} in SEND"))
                        return
                with dev.lock:
                    dev.files[target] = bytes(buf)
                s.write(b"OKAY" + struct.pack("<I", 0))
            elif cmd == b"LIST":
                d = path.rstrip("/") + "/"
                out = bytearray()
                with dev.lock:
                    names = sorted({f[len(d):].split("/")[0] for f in dev.files if f.startswith(d)})
                for name in names:
                    mode, size, mtime = dev.stat(d + name)
                    raw = name.encode()
                    out += b"DENT" + struct.pack("<4I", mode, size, mtime, len(raw)) + raw
                s.write(bytes(out) + b"DONE" + struct.pack("<4I", 0, 0, 0, 0))
            else:
                s.write(_sync_fail(f"unknown sync command {cmd!r}"))
                return


def _sync_fail(msg: str) -> bytes:
    raw = msg.encode()
    return b"FAIL" + struct.pack("<I", len(raw)) + raw


__all__ = ["A_CLSE", "A_CNXN", "A_OKAY", "A_OPEN", "A_VERSION", "A_WRTE", "Connection", "MAX_PAYLOAD", "ProtocolError",
           "Stream", "pack", "read_packet"]
