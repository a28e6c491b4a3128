"""BEV battery energy from OBD signals, paper eq. (ebattery):

    E = int [V_T I + R_s I^2] dt
      ~ sum_k [V_T(k-1) I(k-1) + V_T(k) I(k) + R_s I(k-1)^2 + R_s I(k)^2] dt_k / 2

Current positive = discharge (the vilrt Leaf convention). Each interval's term is booked as
discharge if positive and regen if negative (``regen_kwh`` is negative), so net = discharge + regen.
Intervals longer than ``max_gap_s`` or touching a non-finite sample (e.g. the Leaf's invalid-voltage
marker) are skipped and counted. :func:`fit_series_resistance` is the paper's linear model
V_T = a + b SOC - R_s I, least squares over a log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

J_PER_KWH = 3.6e6


@dataclass(frozen=True, slots=True)
class BatteryEnergyParams:
    """Paper: R_s = 0.1 Ohm (Nissan Leaf, fitted from OBD data)."""

    series_resistance_ohm: float = 0.1
    max_gap_s: float = 1.0


class BatteryEnergy(NamedTuple):
    net_kwh: float
    discharge_kwh: float
    regen_kwh: float  # <= 0


class BatteryEnergyIntegrator:
    """Streaming eq. (ebattery)."""

    __slots__ = ("params", "discharge_j", "regen_j", "skipped_intervals", "bad_samples", "_last")

    def __init__(self, params: BatteryEnergyParams = BatteryEnergyParams()) -> None:
        self.params = params
        self.discharge_j = 0.0
        self.regen_j = 0.0
        self.skipped_intervals = 0
        self.bad_samples = 0
        self._last: tuple[float, float] | None = None

    def add(self, t_s: float, voltage_v: float, current_a: float) -> None:
        if not (math.isfinite(t_s) and math.isfinite(voltage_v) and math.isfinite(current_a)):
            self.bad_samples += 1
            self._last = None
            return
        power = voltage_v * current_a + self.params.series_resistance_ohm * current_a * current_a
        if self._last is not None:
            dt = t_s - self._last[0]
            if 0.0 < dt <= self.params.max_gap_s:
                term = (self._last[1] + power) * dt / 2.0  # paper eq. (ebattery)
                if term >= 0.0:
                    self.discharge_j += term
                else:
                    self.regen_j += term
            else:
                self.skipped_intervals += 1
        self._last = (t_s, power)

    @property
    def result(self) -> BatteryEnergy:
        return BatteryEnergy(
            (self.discharge_j + self.regen_j) / J_PER_KWH, self.discharge_j / J_PER_KWH, self.regen_j / J_PER_KWH
        )


def battery_energy(t_s, voltage_v, current_a, params: BatteryEnergyParams = BatteryEnergyParams()) -> BatteryEnergy:
    """Eq. (ebattery) over whole arrays."""
    integ = BatteryEnergyIntegrator(params)
    for t, v, i in zip(t_s, voltage_v, current_a):
        integ.add(float(t), float(v), float(i))
    return integ.result


def fit_series_resistance(soc_pct, voltage_v, current_a) -> tuple[float, float, float]:
    """Least-squares fit of V_T = a + b SOC - R_s I; returns ``(R_s, a, b)`` (SOC in %)."""
    soc, v, i = (np.asarray(x, dtype=float) for x in (soc_pct, voltage_v, current_a))
    ok = np.isfinite(soc) & np.isfinite(v) & np.isfinite(i)
    if ok.sum() < 3:
        raise ValueError("need at least 3 finite samples to fit R_s")
    a_mat = np.column_stack([np.ones(ok.sum()), soc[ok], -i[ok]])
    (a, b, r_s), *_ = np.linalg.lstsq(a_mat, v[ok], rcond=None)
    return float(r_s), float(a), float(b)
