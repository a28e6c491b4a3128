"""Byte transports of a receiver: serial (pyserial), TCP client and UDP, each re-opened with
exponential backoff when it fails, and re-opened when it stalls.

`read(now_ns)` never blocks and never raises: it returns the bytes that arrived (b"" when none or
while closed). A failed open, a lost device (a USB receiver unplugged: its read fails or reads
nothing), a closed or reset TCP connection and a stream silent for `stall_s` close the
transport, count the event in `drops` and log it; the next open is tried after the backoff
(`backoff_initial_s` doubling to `backoff_max_s`, reset by the first bytes of a new connection).
A serial device that is not there yet when the driver starts (the bench plant makes its ptys
while the drivers start; a receiver still enumerating on USB) is waited for: logged once, tried
again every `backoff_initial_s`, not counted, for up to `stall_s`; after that, or once it was
opened, a failed open counts as above. Times come from the caller's clock, so the backoff runs
on simulated time in lock-step.
"""

from __future__ import annotations

import errno
import os
import select
import socket
from pathlib import Path

import serial

from vilrt.drivers.gnss.sensors_config import ReceiverConfig
from vilrt.drivers.gnss.stream_framing import DropCounter

READ_SIZE = 4096


class Transport:
    """The reopen/backoff/stall logic; subclasses supply `_open`, `_read`, `_close`."""

    def __init__(self, name: str, drops: DropCounter, backoff_initial_s: float, backoff_max_s: float, stall_s: float):
        self.name, self.drops = name, drops
        self._backoff0_ns, self._backoff_max_ns = round(backoff_initial_s * 1e9), round(backoff_max_s * 1e9)
        self._stall_ns = round(stall_s * 1e9)
        self._backoff_ns = self._backoff0_ns
        self._next_open_ns: int | None = None  # None: try now
        self._last_rx_ns = 0
        self._fresh = False  # no byte yet on the current connection
        self.is_open = False
        self.opens = 0
        self.received = 0  # bytes read since the current open
        self.log = drops.log
        self._first_try_ns: int | None = None

    def read(self, now_ns: int) -> bytes:
        if not self.is_open and not self._try_open(now_ns):
            return b""
        try:
            data = self._read()
        except OSError as exc:
            self._lost(now_ns, "lost", f"{self.name}: {exc}")
            return b""
        if data:
            self.received += len(data)
            self._last_rx_ns = now_ns
            if self._fresh:
                self._fresh, self._backoff_ns = False, self._backoff0_ns
        elif self._stall_ns and now_ns - self._last_rx_ns > self._stall_ns:
            self._lost(now_ns, "stall", f"{self.name}: no data for {(now_ns - self._last_rx_ns) * 1e-9:.1f} s")
        return data

    def fileno(self) -> int | None:
        """The descriptor to wait on while open (lock-step waits for announced bytes)."""
        return None

    def close(self) -> None:
        if self.is_open:
            self._close()
            self.is_open = False

    def _try_open(self, now_ns: int) -> bool:
        if self._next_open_ns is not None and now_ns < self._next_open_ns:
            return False
        if self._first_try_ns is None:
            self._first_try_ns = now_ns
        try:
            self._open()
        except OSError as exc:
            if self.opens == 0 and not self._present() and now_ns - self._first_try_ns < self._stall_ns:
                if now_ns == self._first_try_ns:
                    self.log.info("%s: not there yet, waiting up to %.1f s", self.name, self._stall_ns * 1e-9)
                self._next_open_ns = now_ns + self._backoff0_ns
                return False
            self.drops.add("open_failed", f"{self.name}: {exc}; retry in {self._schedule(now_ns):.1f} s")
            return False
        self.is_open, self._fresh, self._last_rx_ns, self.received = True, True, now_ns, 0
        self.opens += 1
        self.log.info("%s: opened (open #%d)", self.name, self.opens)
        return True

    def _lost(self, now_ns: int, kind: str, detail: str) -> None:
        self.close()
        self.drops.add(kind, f"{detail}; reopening in {self._schedule(now_ns):.1f} s")

    def _schedule(self, now_ns: int) -> float:
        """Set the next open attempt one backoff from now, double the backoff; the delay in s."""
        delay_ns = self._backoff_ns
        self._next_open_ns = now_ns + delay_ns
        self._backoff_ns = min(2 * delay_ns, self._backoff_max_ns)
        return delay_ns * 1e-9

    def _present(self) -> bool:
        """Whether the device exists (a missing one is waited for at start-up); sockets always do."""
        return True

    def _open(self) -> None:
        raise NotImplementedError

    def _read(self) -> bytes:
        raise NotImplementedError

    def _close(self) -> None:
        raise NotImplementedError


class SerialTransport(Transport):
    """A serial device (`/dev/ttyACM0`, `/dev/ttyUSB0`, a pty) read without blocking."""

    def __init__(self, device: Path, baud: int, drops: DropCounter, **timing: float):
        super().__init__(f"serial {device}", drops, **timing)
        self.device, self.baud = device, baud
        self._port: serial.Serial | None = None
        self._readable: select.poll | None = None  # the open port's descriptor, polled before each read

    def _present(self) -> bool:
        return self.device.exists()  # False for a link to a pty that is gone, too

    def _open(self) -> None:
        try:
            self._port = serial.Serial(str(self.device), self.baud, timeout=0, exclusive=True)
        except (serial.SerialException, ValueError) as exc:
            raise OSError(str(exc)) from None
        self._readable = select.poll()
        self._readable.register(self._port.fd, select.POLLIN)

    def _read(self) -> bytes:
        """What pyserial's `read(timeout=0)` returns, without its select and timeout objects per
        call: a port that polls readable is read once; readable and empty is a vanished device."""
        if not self._readable.poll(0):
            return b""
        try:
            data = os.read(self._port.fd, READ_SIZE)
        except BlockingIOError:
            return b""
        if not data:
            raise OSError("device reports readiness to read but returned no data (disconnected?)")
        return data

    def _close(self) -> None:
        self._port.close()

    def fileno(self) -> int | None:
        return self._port.fileno() if self.is_open else None


class SocketTransport(Transport):
    """What the socket transports share: an address and one socket while open."""

    def __init__(self, kind: str, host: str, port: int, drops: DropCounter, **timing: float):
        super().__init__(f"{kind} {host}:{port}", drops, **timing)
        self.address = (host, port)
        self._sock: socket.socket | None = None

    def _close(self) -> None:
        self._sock.close()

    def fileno(self) -> int | None:
        return self._sock.fileno() if self.is_open else None


class TcpClientTransport(SocketTransport):
    """A TCP stream from a receiver or an NTRIP/serial-to-Ethernet box (connect without blocking)."""

    def __init__(self, host: str, port: int, drops: DropCounter, **timing: float):
        super().__init__("tcp", host, port, drops, **timing)
        self._connected = False

    def _open(self) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setblocking(False)
        err = self._sock.connect_ex(self.address)
        if err not in (0, errno.EINPROGRESS):
            self._sock.close()
            raise OSError(err, f"connect: {errno.errorcode.get(err, err)}")
        self._connected = err == 0

    def _read(self) -> bytes:
        if not self._connected:
            _, writable, _ = select.select([], [self._sock], [], 0)
            if not writable:
                return b""
            err = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
            if err:
                raise OSError(err, f"connect: {errno.errorcode.get(err, err)}")
            self._connected = True
        try:
            data = self._sock.recv(READ_SIZE)
        except BlockingIOError:
            return b""
        if not data:
            raise OSError("connection closed by the peer")
        return data

    def _close(self) -> None:
        super()._close()
        self._connected = False


class UdpTransport(SocketTransport):
    """UDP datagrams sent to a local port (receivers that broadcast their output)."""

    def __init__(self, host: str, port: int, drops: DropCounter, **timing: float):
        super().__init__("udp", host, port, drops, **timing)

    def _open(self) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._sock.bind(self.address)
        except OSError:
            self._sock.close()
            raise
        self._sock.setblocking(False)

    def _read(self) -> bytes:
        chunks = []
        while True:
            try:
                chunks.append(self._sock.recv(65536))
            except BlockingIOError:
                return b"".join(chunks)


def open_transport(cfg: ReceiverConfig, run_dir: Path, drops: DropCounter) -> Transport:
    """The transport a `ReceiverConfig` names (not yet open: the first `read` opens it)."""
    timing = {"backoff_initial_s": cfg.backoff_initial_s, "backoff_max_s": cfg.backoff_max_s, "stall_s": cfg.stall_s}
    if cfg.transport == "serial":
        return SerialTransport(cfg.device_path(run_dir), cfg.baud, drops, **timing)
    if cfg.transport == "tcp":
        return TcpClientTransport(cfg.host, cfg.port, drops, **timing)
    return UdpTransport(cfg.host, cfg.port, drops, **timing)
