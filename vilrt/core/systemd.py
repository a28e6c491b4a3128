"""Minimal sd_notify(3): READY=1, WATCHDOG=1, STOPPING=1 and STATUS= to systemd when NOTIFY_SOCKET is set."""

from __future__ import annotations

import logging
import os
import socket
import time

log = logging.getLogger(__name__)


class SystemdNotifier:
    """Sends notifications if run under systemd (Type=notify), otherwise does nothing."""

    def __init__(self) -> None:
        address = os.environ.get("NOTIFY_SOCKET", "")
        self._address = "\0" + address[1:] if address.startswith("@") else address
        self._sock: socket.socket | None = None
        if self._address:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        usec = int(os.environ.get("WATCHDOG_USEC", "0") or 0)
        self.watchdog_interval_ns = usec * 1000 // 2 if usec else 0  # ping at half the timeout
        self._last_ping_ns = 0
        self._send_failed = False  # the first failure is logged, not every ping after it

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, message: str) -> None:
        if self._sock is None:
            return
        try:
            self._sock.sendto(message.encode(), self._address)
        except OSError as exc:
            if not self._send_failed:
                log.warning("sd_notify to %s failed (%s); further failures are not logged", self._address, exc)
            self._send_failed = True

    def ping_watchdog(self) -> None:
        """Send WATCHDOG=1 when half the watchdog interval has passed since the last ping."""
        if not self.watchdog_interval_ns:
            return
        now = time.monotonic_ns()
        if now - self._last_ping_ns >= self.watchdog_interval_ns:
            self.notify("WATCHDOG=1")
            self._last_ping_ns = now
