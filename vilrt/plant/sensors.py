"""INS and RTK-GPS sensor models (paper Fig. LLArchitecture): truth + white noise at their own rates.

The INS reports speed, gravity-compensated longitudinal acceleration and heading (an INS outputs a
navigation solution, so grade does not appear in its acceleration); the RTK receiver reports the
rear-axle position. Each sensor is sampled on its own period from the plant clock; a sample carries
the plant time ``t_ns`` at which it was taken.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import NamedTuple


@dataclass(frozen=True, slots=True)
class InsParams:
    rate_hz: float = 100.0
    speed_noise_mps: float = 0.02
    accel_noise_mps2: float = 0.05
    heading_noise_rad: float = 0.003


@dataclass(frozen=True, slots=True)
class RtkParams:
    rate_hz: float = 10.0
    position_noise_m: float = 0.02


@dataclass(frozen=True, slots=True)
class SensorParams:
    ins: InsParams = InsParams()
    rtk: RtkParams = RtkParams()


class InsSample(NamedTuple):
    t_ns: int
    speed_mps: float
    accel_mps2: float
    heading_rad: float


class RtkSample(NamedTuple):
    t_ns: int
    x_m: float
    y_m: float


class SensorSuite:
    """Call :meth:`poll` every plant step; returns the samples that fell due (possibly none)."""

    __slots__ = ("params", "_rng", "_ins_period_ns", "_rtk_period_ns", "_next_ins_ns", "_next_rtk_ns")

    def __init__(self, params: SensorParams = SensorParams(), seed: int = 1) -> None:
        self.params = params
        self._rng = random.Random(seed)
        self._ins_period_ns = round(1e9 / params.ins.rate_hz)
        self._rtk_period_ns = round(1e9 / params.rtk.rate_hz)
        self._next_ins_ns = 0
        self._next_rtk_ns = 0

    def poll(
        self, t_ns: int, speed_mps: float, accel_mps2: float, heading_rad: float, x_m: float, y_m: float
    ) -> tuple[InsSample | None, RtkSample | None]:
        gauss = self._rng.gauss
        ins = rtk = None
        if t_ns >= self._next_ins_ns:
            p = self.params.ins
            ins = InsSample(
                t_ns,
                speed_mps + gauss(0.0, p.speed_noise_mps),
                accel_mps2 + gauss(0.0, p.accel_noise_mps2),
                math.remainder(heading_rad + gauss(0.0, p.heading_noise_rad), math.tau),
            )
            self._next_ins_ns = max(self._next_ins_ns + self._ins_period_ns, t_ns - self._ins_period_ns // 2)
        if t_ns >= self._next_rtk_ns:
            p = self.params.rtk
            rtk = RtkSample(t_ns, x_m + gauss(0.0, p.position_noise_m), y_m + gauss(0.0, p.position_noise_m))
            self._next_rtk_ns = max(self._next_rtk_ns + self._rtk_period_ns, t_ns - self._rtk_period_ns // 2)
        return ins, rtk
