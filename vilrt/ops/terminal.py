"""Single key presses from the controlling terminal, without blocking, for the dashboard.

`KeyReader` puts the terminal into cbreak mode (no line buffering, no echo; Ctrl-C still raises
SIGINT) for the duration of a `with` block and always restores the saved settings on exit,
whether the block ends normally, by an exception or by KeyboardInterrupt. When the input is not
a terminal (a pipe, /dev/null, a test), it reads nothing and changes nothing.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import tty


class KeyReader:
    def __init__(self, stream=None):
        stream = sys.stdin if stream is None else stream
        try:
            self.fd: int | None = stream.fileno()
        except (AttributeError, OSError, ValueError):  # no real file behind it (e.g. pytest capture)
            self.fd = None
        self.enabled = self.fd is not None and os.isatty(self.fd)
        self._saved: list | None = None

    def __enter__(self) -> KeyReader:
        if self.enabled:
            self._saved = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd, termios.TCSANOW)
        return self

    def __exit__(self, *exc) -> None:
        self.restore()

    def restore(self) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None

    def poll(self, timeout_s: float) -> str:
        """Keys typed so far, waiting up to `timeout_s` for the first one ("" if none).

        Without a terminal this just sleeps `timeout_s`, so callers can use it as their pacing.
        """
        if not self.enabled:
            select.select([], [], [], timeout_s)
            return ""
        ready, _, _ = select.select([self.fd], [], [], timeout_s)
        if not ready:
            return ""
        data = os.read(self.fd, 64)
        if not data:  # end of input (terminal hung up): stop polling it
            self.enabled = False
        return data.decode(errors="ignore")
