#!/usr/bin/env python3
"""The supervisor's housekeeping jitter with the live dashboard: the dashboard as a client process
of its own (what `vilrt start` does) or as a thread inside the supervisor (what it did before).

    tools/bench_supervisor_jitter.py [--seconds 30] [--dashboard process|thread|both]

Each run is the default bench config in real time on a pseudo-terminal (so the dashboard renders);
the supervisor logs its housekeeping wake latency (how late each check woke after its due time)
at shutdown, and this prints it. `thread` builds the old arrangement from the same code: the
supervisor and `vilrt.ops.dashboard.Dashboard` in one process, the dashboard on a thread.
"""

from __future__ import annotations

import argparse
import fcntl
import os
import re
import struct
import subprocess
import sys
import tempfile
import termios
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vilrt.formatting import doc_summary  # noqa: E402

LATENCY = re.compile(r"housekeeping wake latency p50 (\d+) us, p99 (\d+) us, max (\d+) us \(last (\d+)")


def run_on_pty(cmd: list[str]) -> int:
    """Run `cmd` with a 120x40 pseudo-terminal as stdin/stdout/stderr, draining its output."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    proc = subprocess.Popen(cmd, cwd=ROOT, env=dict(os.environ, TERM="xterm-256color"), stdin=slave, stdout=slave,
                            stderr=slave, start_new_session=True)
    os.close(slave)

    def drain() -> None:
        try:
            while os.read(master, 65536):
                pass
        except OSError:  # the terminal closed with the process
            pass

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    status = proc.wait()
    reader.join(5)
    os.close(master)
    return status


def supervisor_in_one_process_with_a_dashboard_thread(seconds: float, namespace: str, run_dir: Path) -> None:
    """The arrangement before the dashboard left the supervisor."""
    from vilrt.ops.cli import _log_to
    from vilrt.config import load_runtime
    from vilrt.ops.dashboard import Dashboard
    from vilrt.core.supervisor import Supervisor

    sup = Supervisor(load_runtime(), namespace=namespace, duration_s=seconds, run_dir=run_dir)
    _log_to(sup.run_dir / "supervisor.log", also_stderr=False)
    sup.start()
    view = threading.Thread(target=lambda: Dashboard(sup.ns.name, stop=sup.stop).run(), daemon=True)
    view.start()
    sup.run()
    view.join(5)


def measure(mode: str, seconds: float) -> str:
    with tempfile.TemporaryDirectory(prefix="vilrt-jitter-") as tmp:
        namespace = f"jitter-{os.getpid()}-{mode}"
        if mode == "process":
            cmd = [sys.executable, "-m", "vilrt.ops.cli", "start", "--duration", f"{seconds:g}", "--namespace", namespace,
                   "--run-dir", tmp]
        else:
            cmd = [sys.executable, __file__, "--inner-thread", "--seconds", f"{seconds:g}", "--namespace", namespace,
                   "--run-dir", tmp]
        status = run_on_pty(cmd)
        logs = "".join(p.read_text() for p in Path(tmp).glob("*/supervisor.log"))
    found = LATENCY.search(logs)
    if not found:
        return f"| {mode} | exit {status}: no latency line in supervisor.log | | | |"
    p50, p99, worst, checks = found.groups()
    return f"| dashboard {mode} | {checks} | {p50} | {p99} | {worst} |"


def main() -> int:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--seconds", type=float, default=30.0, help="length of each run [s] (default %(default)s)")
    ap.add_argument("--dashboard", choices=("process", "thread", "both"), default="both",
                    help="the dashboard as its own process, as a thread in the supervisor, or a run of each (default %(default)s)")
    ap.add_argument("--inner-thread", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--namespace", help=argparse.SUPPRESS)
    ap.add_argument("--run-dir", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.inner_thread:
        supervisor_in_one_process_with_a_dashboard_thread(args.seconds, args.namespace, args.run_dir)
        return 0
    print("| arrangement | checks | wake p50 us | wake p99 us | wake max us |\n|---|---|---|---|---|")
    for mode in ("thread", "process") if args.dashboard == "both" else (args.dashboard,):
        print(measure(mode, args.seconds), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
