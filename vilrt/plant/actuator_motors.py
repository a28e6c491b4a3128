"""Pedal and steering actuator motors (paper Fig. MechStruct) under position control.

Each axis is a first-order position loop with a slew-rate limit (the motor's top speed). The pedal
axis is one signed position ``p`` in [-1, 1]: the accelerator lever presses for ``p > gap`` and the
brake lever for ``p < -gap``; inside ``|p| <= gap`` neither lever touches its pedal (the release
mechanism), so at most one pedal is ever engaged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ServoParams:
    time_constant_s: float = 0.03
    max_rate_per_s: float = 4.0  # position units per second
    min_pos: float = -1.0
    max_pos: float = 1.0


@dataclass(frozen=True, slots=True)
class ActuatorParams:
    pedal: ServoParams = ServoParams()
    steer: ServoParams = ServoParams(time_constant_s=0.05, max_rate_per_s=8.0, min_pos=-8.0, max_pos=8.0)
    lever_gap: float = 0.02  # pedal-motor travel with both levers clear of their pedals


class ServoAxis:
    """First-order, rate-limited position servo; NaN set-points hold the last position."""

    __slots__ = ("params", "pos")

    def __init__(self, params: ServoParams, pos: float = 0.0) -> None:
        self.params = params
        self.pos = pos

    def step(self, dt_s: float, setpoint: float) -> float:
        p = self.params
        if math.isfinite(setpoint):
            target = min(p.max_pos, max(p.min_pos, setpoint))
            rate = (target - self.pos) / max(p.time_constant_s, dt_s)
            rate = max(-p.max_rate_per_s, min(p.max_rate_per_s, rate))
            self.pos += rate * dt_s
        return self.pos


def split_pedal(pos: float, lever_gap: float) -> tuple[float, float]:
    """Signed pedal-motor position -> (accelerator, brake) pedal fractions in [0, 1]."""
    span = 1.0 - lever_gap
    if pos > lever_gap:
        return min(1.0, (pos - lever_gap) / span), 0.0
    if pos < -lever_gap:
        return 0.0, min(1.0, (-pos - lever_gap) / span)
    return 0.0, 0.0
