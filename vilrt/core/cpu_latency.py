"""Real time: keep idle CPUs in shallow idle states for the run (the kernel's CPU latency QoS).

A CPU with nothing to run goes idle; the deeper its idle state, the longer it takes to wake and
the colder its caches are when it does. On a KVM guest such as this project's machine (cpuidle
driver `haltpoll`) the idle state is a HLT that exits to the host. A 100 Hz loop sleeps ~9.5 ms of
every 10 ms, so every cycle then starts cold. `tools/bench_stack.py --cpu-latency` measures both
settings in one run; on this machine, in two such runs, the stack's CPU in total went from 23.9 %
to 18.8 % and from 26.4 % to 14.5 % of a core, the plant's compute p50 from ~500 us to 245-387 us,
and the wake latency p50 from 118-131 us to 75-84 us.

The Linux PM QoS interface (Documentation/power/pm_qos_interface.rst, "CPU latency QoS"): a
process that holds `/dev/cpu_dma_latency` open with an s32 written to it (a latency in
microseconds) keeps every CPU out of idle states whose exit latency is larger. The request ends
when the file is closed, so also when the process dies: a crashed supervisor leaves no setting
behind. Reading the file gives the value in force (the smallest of all requests; with none, the
kernel's default of 2,000,000,000 us). cyclictest makes the same request (0 us) while it measures,
so the stack is measured as cyclictest measures the machine.

`supervisor.cpu_latency_us` (default 0: idle CPUs poll) is held by the supervisor from start to
shutdown in real time; -1 leaves the idle states to the kernel. Lock-step runs make no request:
their CPU runs turn after turn and is rarely idle (no measurable change in `--fast` speed).
Writing the file needs root (its mode is 0600); a refused request is logged once and the run goes
on with the kernel's idle states.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

DEVICE = Path("/dev/cpu_dma_latency")
_S32 = struct.Struct("=i")


class CpuLatencyRequest:
    """The CPU latency QoS request of `latency_us`, held while this object is open."""

    def __init__(self, latency_us: int, device: Path | None = None) -> None:
        """Open `device` (default `DEVICE`) and write the request; raises OSError when the kernel
        refuses it (no such file, not permitted)."""
        self.latency_us = latency_us
        self._fd = os.open(device or DEVICE, os.O_WRONLY | os.O_CLOEXEC)
        try:
            os.write(self._fd, _S32.pack(latency_us))
        except OSError:
            os.close(self._fd)
            raise

    def close(self) -> None:
        """End the request (the kernel drops it with the file)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def cpu_latency_in_force_us(device: Path | None = None) -> int:
    """The CPU latency the kernel enforces now (the smallest request; its default without any)."""
    with open(device or DEVICE, "rb") as fh:
        return _S32.unpack(fh.read(_S32.size))[0]
