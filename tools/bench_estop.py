#!/usr/bin/env python3
"""Kill -> first braking command, for each critical process of the bench stack, in lock-step and in
real time.

Each row is one `vilrt start` run (default config): once the car drives at 8 m/s with the
accelerator pressed the process is SIGKILLed (lock-step: with the supervisor stopped around the
kill, so simulated time stands still), and the recording gives the times from the kill to the
latched `estop` record, to the low level's first cycle in ESTOP_STOP, and to the first braking
command (the low level's pedal < 0 or the motor driver's failsafe), plus the speed the car gained
after the kill, and the wall time the kernel took to tear the process down (until its death can
be reported to the supervisor). The reference column is the bound of two low-level cycles.

    .venv/bin/python tools/bench_estop.py [--modes lockstep,realtime] [--processes plant,lowlevel,...]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from estop_timing import CRITICAL, kill_while_accelerating  # noqa: E402

from vilrt.formatting import doc_summary  # noqa: E402
from vilrt.shm.namespace import Namespace  # noqa: E402

BOUND_MS = 20.0  # two cycles of the 100 Hz low level


def ms(seconds: float) -> str:
    return "-" if seconds != seconds else f"{seconds * 1e3:.0f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=doc_summary(__doc__))
    parser.add_argument("--modes", default="lockstep,realtime",
                        help="clocks to run, comma-separated: lockstep, realtime (default: both)")
    parser.add_argument("--processes", default=",".join(CRITICAL),
                        help="processes to kill, comma-separated (default: every critical one, %(default)s)")
    args = parser.parse_args()
    print(f"{'process':10s} {'clock':9s} {'v kill':>7s} {'latch':>6s} {'lowlevel':>8s} {'brake':>6s} "
          f"{'bound':>6s} {'gain':>7s} {'teardown':>8s}")
    print(f"{'':10s} {'':9s} {'m/s':>7s} {'ms':>6s} {'ms':>8s} {'ms':>6s} {'ms':>6s} {'m/s':>7s} {'wall ms':>8s}")
    for mode in args.modes.split(","):
        for process in args.processes.split(","):
            ns = Namespace(f"bench-estop-{os.getpid()}-{process}")
            try:
                with tempfile.TemporaryDirectory() as tmp:
                    _, t = kill_while_accelerating(Path(tmp), ns.name, process, fast=mode == "lockstep")
            finally:
                ns.remove_all()
            print(f"{process:10s} {mode:9s} {t.v_kill_mps:7.2f} {ms(t.latch_s):>6s} {ms(t.lowlevel_s):>8s} "
                  f"{ms(t.brake_s):>6s} {BOUND_MS:6.0f} {t.speed_gain_mps:7.3f} {ms(t.teardown_s):>8s}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
