"""The live display of a campaign: runs done / running / queued / failed / skipped of the total, simulated
seconds per wall second of the finished runs, and the ETA at that rate. On a terminal it is a
rich live panel; piped, one line per finished run."""

from __future__ import annotations

import threading
import time

from rich.console import Console
from rich.live import Live
from rich.text import Text


class Progress:
    """Counts and the rate; `started` / `finished` may be called from any thread."""

    def __init__(self, total: int, skipped: int, slots: int, console: Console):
        self.total, self.skipped, self.slots = total, skipped, slots  # slots: runs that execute at once
        self.console = console
        self.done = self.failed = 0
        self.running: set[str] = set()
        self.sim_s = 0.0
        self.t0 = time.monotonic()
        self._lock = threading.Lock()
        self._live = Live(self.render(), console=console, auto_refresh=True, refresh_per_second=2,
                          transient=False) if console.is_terminal else None

    def __enter__(self) -> Progress:
        if self._live is not None:
            self._live.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._live is not None:
            self._live.update(self.render())
            self._live.stop()

    def started(self, name: str) -> None:
        """`name` was handed to the backend (it runs as soon as a slot is free)."""
        with self._lock:
            self.running.add(name)
        self._refresh()

    def finished(self, entry: dict) -> None:
        with self._lock:
            self.running.discard(entry["name"])
            if entry["status"] == "done":
                self.done += 1
            else:
                self.failed += 1
            self.sim_s += entry.get("sim_s") or 0.0
        if self._live is None:
            self.console.print(f"{entry['name']}: {entry['status']} ({len(entry['attempts'])} attempt(s), "
                               f"{entry['wall_s']:.0f} s wall) | {self.line()}", highlight=False, soft_wrap=True)
        self._refresh()

    def rate(self) -> float | None:
        """Simulated seconds of the finished runs per wall second so far."""
        wall = time.monotonic() - self.t0
        return self.sim_s / wall if self.sim_s > 0 and wall > 0 else None

    def line(self) -> str:
        ended = self.done + self.failed
        rate = self.rate()
        left = self.total - self.skipped - ended
        eta = (left * self.sim_s / ended / rate) if rate and ended else None
        running = min(len(self.running), self.slots)
        queued = f" ({len(self.running) - running} queued)" if len(self.running) > running else ""
        return (f"{self.done} done, {running} running{queued}, {self.failed} failed, {self.skipped} skipped "
                f"of {self.total} | {'-' if rate is None else f'{rate:.2f}'} sim-s/wall-s | ETA "
                + ("-" if eta is None else time.strftime("%H:%M:%S", time.gmtime(eta))))

    def render(self) -> Text:
        running = ", ".join(sorted(self.running)) or "-"
        return Text(f"campaign: {self.line()}\nrunning: {running}")

    def _refresh(self) -> None:
        if self._live is not None:
            self._live.update(self.render())
