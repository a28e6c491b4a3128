"""Non-blocking UDP socket shared by the client and server endpoints.

Receive times come from the kernel (``SO_TIMESTAMPNS``, CLOCK_REALTIME) when the endpoint runs on
the wall clock, so the NTP exchange (``vilrt.sim.clocksync``) measures the network and not how long
the datagram waited for a 10 Hz ``poll()``.  In lock-step runs on a simulated clock the caller's
``now_ns`` is used instead.  Send failures (full buffers, unreachable peers) are counted, never
raised.
"""

from __future__ import annotations

import socket
import struct
from typing import Iterator

_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux value; Python lacks the constant
_TIMESPEC = struct.Struct("qq")
_CMSG_SPACE = socket.CMSG_SPACE(_TIMESPEC.size)


class UdpEndpoint:
    """A bound, non-blocking datagram socket on ``host:port`` (port 0 = ephemeral)."""

    def __init__(self, host: str, port: int, max_datagram_bytes: int, kernel_timestamps: bool) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # no SO_REUSEADDR: two servers on one port would silently share (and split) the traffic
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.kernel_timestamps = kernel_timestamps
        if kernel_timestamps:
            self.sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        # one byte more than allowed, so an oversized datagram is seen as such, not cut to size
        self._bufsize = max_datagram_bytes + 1
        self.send_errors = 0
        self.sent = 0

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self, now_ns: int) -> Iterator[tuple[bytes, tuple[str, int], int]]:
        """Yield every queued datagram as (data, sender address, receive time in ns)."""
        while True:
            try:
                data, ancdata, _flags, addr = self.sock.recvmsg(self._bufsize, _CMSG_SPACE)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP error reported on the socket: nothing to read
                self.send_errors += 1
                continue
            rx_ns = now_ns
            if self.kernel_timestamps:
                for level, kind, payload in ancdata:
                    if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(payload) >= _TIMESPEC.size:
                        sec, nsec = _TIMESPEC.unpack_from(payload)
                        rx_ns = sec * 1_000_000_000 + nsec
            yield data, addr, rx_ns

    def send(self, data: bytes, addr: tuple[str, int]) -> bool:
        try:
            self.sock.sendto(data, addr)
        except OSError:
            self.send_errors += 1
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        self.sock.close()
