"""The live dashboard: the refresh loop, the operator's keys and `vilrt dash`."""

from __future__ import annotations

import contextlib
import signal
import threading
import time

import posix_ipc
from rich.console import Console, RenderableType
from rich.live import Live

from vilrt.core.clock import StopFlag
from vilrt.core.estop import ask, send_command
from vilrt.ops.attach import Instance
from vilrt.ops.dashboard.panels import render
from vilrt.ops.dashboard.snapshot import instance_alive, read_snapshot
from vilrt.ops.terminal import KeyReader
from vilrt.shm.instance import NoInstance

REFRESH_HZ = 4.0
DUMB_REFRESH_HZ = 1.0  # a dumb terminal cannot redraw in place: print whole frames, slowly
RESET_ANSWER_S = 5.0  # how long `r` waits for the supervisor's answer (as `vilrt estop --reset`)


class Dashboard:
    """The live dashboard of one attached instance.

    `stop` ends it from outside (SIGTERM, SIGHUP); `on_quit` is what `q` does besides leaving (in
    `vilrt start`, which runs it as a client process of its own: send the supervisor a stop).
    """

    def __init__(self, namespace: str, console: Console | None = None, *, stop: StopFlag | None = None,
                 on_quit=None, quit_label: str = "quit"):
        self.inst = Instance(namespace)
        self.console = console or Console()
        self.stop = stop or StopFlag()
        self.on_quit = on_quit
        self.quit_label = quit_label
        self.notice = ""
        self._reset: threading.Thread | None = None

    def run(self) -> int:
        """Show the dashboard until `q`, the stop flag, Ctrl-C or the instance stopping; exit status."""
        dumb = self.console.is_dumb_terminal or not self.console.is_terminal  # e.g. redirected to a file
        period_s = 1.0 / (DUMB_REFRESH_HZ if dumb else REFRESH_HZ)
        stopped = False
        try:
            live_view = contextlib.nullcontext() if dumb else Live(
                console=self.console, screen=True, auto_refresh=False, redirect_stdout=False,
                redirect_stderr=False, vertical_overflow="crop")
            with KeyReader() as keys, live_view as live:
                while not self.stop.is_set:
                    if not instance_alive(self.inst):
                        stopped = True
                        break
                    frame = self.frame()
                    if dumb:
                        self.console.print(frame)
                    else:
                        live.update(frame, refresh=True)
                    for key in keys.poll(period_s):
                        if self.handle_key(key):
                            break
        except KeyboardInterrupt:
            pass
        finally:
            self.inst.close()
        if stopped:
            self.console.print(f"vilrt dash: instance '{self.inst.ns.name}' stopped")
        return 0

    def frame(self) -> RenderableType:
        snap = read_snapshot(self.inst)
        snap.notice, snap.quit_label = self.notice, self.quit_label
        size = self.console.size
        return render(snap, self.console, size.width, size.height)

    def handle_key(self, key: str) -> bool:
        """Act on one key; True when the dashboard should end."""
        key = key.lower()
        if key == "q":
            if self.on_quit is not None:
                self.on_quit()
            self.stop.set()
            return True
        if key == "e":
            self.send({"cmd": "estop", "reason": "operator e-stop (dashboard)", "source": "dashboard"},
                       "e-stop requested")
        elif key == "r":
            self.request_reset()
        return False

    def request_reset(self) -> None:
        """Ask the supervisor for a reset on a worker thread (frames go on); the key line shows its
        answer. One at a time: the reply queue is the process's own."""
        if self._reset is not None and self._reset.is_alive():
            self.notice = "reset: still waiting for the supervisor's answer"
            return
        self.notice = f"reset requested at {time.strftime('%H:%M:%S')}"
        self._reset = threading.Thread(target=self._ask_reset, name="dash-reset", daemon=True)
        self._reset.start()

    def _ask_reset(self) -> None:
        try:
            answer = ask(self.inst.ns, {"cmd": "reset", "source": "dashboard"}, RESET_ANSWER_S)
        except (NoInstance, OSError, posix_ipc.Error) as exc:
            self.notice = f"could not send: {exc}"
            return
        if answer is None:
            outcome = f"reset: no answer within {RESET_ANSWER_S:.0f} s"
        elif answer.get("ok"):
            outcome = "reset accepted"
        else:
            outcome = f"reset refused: {answer.get('reason', 'no reason given')}"
        self.notice = f"{outcome} at {time.strftime('%H:%M:%S')}"

    def send(self, cmd: dict, notice: str) -> None:
        """Send the supervisor `cmd`; the key line shows `notice` (or why it could not be sent)."""
        try:
            send_command(self.inst.ns, cmd)
            self.notice = f"{notice} at {time.strftime('%H:%M:%S')}"
        except (NoInstance, OSError) as exc:  # instance gone or queue full: say so, keep going
            self.notice = f"could not send: {exc}"


def run_dash(namespace: str, stop_on_quit: bool = False) -> int:
    """`vilrt dash`: SIGTERM and SIGHUP (an SSH session ending) leave cleanly, like `q`. With
    `stop_on_quit` (how `vilrt start` runs it, in a process of its own) `q` also stops the instance."""
    dash = Dashboard(namespace)
    if stop_on_quit:
        dash.quit_label = "stop instance"
        dash.on_quit = lambda: dash.send({"cmd": "stop", "reason": "operator quit (dashboard)", "source": "dashboard"},
                                         "stop requested")
    previous = {s: signal.signal(s, lambda *_: dash.stop.set()) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        return dash.run()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
