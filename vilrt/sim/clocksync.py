"""NTP-style clock synchronisation and delay compensation (paper section "Simulation and control
timing").

With t0, t3 the client's request and reception timestamps and t1, t2 the server's reception and
response timestamps (each on its own clock):

    t'      = ((t1 - t0) - (t3 - t2)) / 2      offset, server clock minus client clock
    Delta t = (t3 - t0) - (t2 - t1)            round-trip delay

vilrt piggybacks the exchange on the 10 Hz traffic: every V2Sim is a request (t0 = its send time)
and every Sim2V echoes the latest V2Sim's t0 and t1 and carries t2 as its send time, so the client
"polls" the server clock at 10 Hz with no extra messages.

Choices (the paper gives only the two equations):
- offset: that of the minimum-delay sample among the last ``window`` samples (Mills' clock filter:
  the least-delayed exchange has the least asymmetric queueing);
- delay: the most recent sample, as the paper says ("most recent round-trip delays are used");
- a sample with negative delay or a missing echo is rejected and counted.

Position extrapolation over the one-way delay, paper: s+ = s + v Delta t / 2.
"""

from __future__ import annotations

from collections import deque


def ntp_offset_delay_ns(t0: int, t1: int, t2: int, t3: int) -> tuple[float, int]:
    """Return (offset t' [ns], round-trip delay Delta t [ns]) -- paper eqs. for t' and Delta t."""
    offset_ns = ((t1 - t0) - (t3 - t2)) / 2.0
    delay_ns = (t3 - t0) - (t2 - t1)
    return offset_ns, delay_ns


def extrapolate_position(s_m: float, v_mps: float, round_trip_delay_s: float) -> float:
    """Advance a position over the one-way delay: paper s+ = s + v Delta t / 2."""
    return s_m + v_mps * round_trip_delay_s / 2.0


class ClockSync:
    """Running estimate of the server-minus-client clock offset and the round-trip delay."""

    def __init__(self, window: int = 8) -> None:
        self._samples: deque[tuple[int, float]] = deque(maxlen=window)  # (delay_ns, offset_ns)
        self.offset_ns = 0.0
        self.delay_ns = 0
        self.synced = False
        self.rejected = 0

    def add_sample(self, t0: int, t1: int, t2: int, t3: int) -> bool:
        """Feed one exchange; returns False (and counts it) when the sample is unusable."""
        if t0 <= 0 or t1 <= 0 or t2 < t1 or t3 < t0:
            self.rejected += 1
            return False
        offset_ns, delay_ns = ntp_offset_delay_ns(t0, t1, t2, t3)
        if delay_ns < 0:
            self.rejected += 1
            return False
        self._samples.append((delay_ns, offset_ns))
        self.delay_ns = delay_ns
        self.offset_ns = min(self._samples)[1]
        self.synced = True
        return True

    @property
    def delay_s(self) -> float:
        return self.delay_ns * 1e-9

    def server_to_local_ns(self, t_server_ns: int) -> int:
        """Convert a server timestamp to the local clock."""
        return int(t_server_ns - self.offset_ns)

    def local_to_server_ns(self, t_local_ns: int) -> int:
        return int(t_local_ns + self.offset_ns)
