"""Efficiency map of a spark-ignition engine over speed and torque (the ICEV plant's fuel truth).

Fuel power = indicated (gross) work / eta_ig, the indicated work being what the brake torque, the
friction, the pumping loop and the accessories take (Heywood, *Internal Combustion Engine
Fundamentals*, 1988, ch. 2 and 13: imep_g = bmep + fmep + pmep):

    fmep [bar]  = k_f (0.97 + 0.15 N/1000 + 0.05 (N/1000)^2)      Heywood eq. 13.15 (Barnes-Moss
                  motoring data of 845-2000 cm^3 four-cylinder SI engines), k_f = ``fmep_scale``
    T_fr        = (fmep + pmep) V_d / (4 pi)                        four-stroke, V_d displacement
    eta_ig      = eta_max (1 - c_light exp(-bmep / p_light))        light load: heat loss, residuals
                        - k_knock max(0, bmep - bmep_knock(N))      knock-limited spark retard

``bmep_knock(N)`` rises linearly with engine speed between two points (a downsized turbo DI engine
retards its spark at high load and low speed). The pumping loss (pmep) is the plant's throttling
torque; accessories add their torque at the crank. Brake efficiency eta_b = eta_ig bmep / imep_g
then falls at light load (friction and pumping dominate) and again at low-speed full load, the
shape of published maps of turbocharged DI gasoline engines (e.g. EPA's ALPHA benchmark maps of
the 1.6 L / 2.7 L EcoBoost and 2.0 L turbo GDI engines, peak brake efficiency ~35-37 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

BAR_PA = 1e5


@dataclass(frozen=True, slots=True)
class EngineMapParams:
    """Mazda MZR 2.3 DISI turbo (L3-VDT): 2261 cm^3 (87.5 x 94 mm), Mazda spec sheets. fmep
    coefficients: Heywood eq. 13.15; ``fmep_scale`` fitted on the paper's lap-3 fuel-rate traces
    (``tools/calibrate_fuel_truth.py``). The efficiency shape constants (eta_ig_max, light-load
    and knock terms) are engineering values chosen to give the published shape and peak of the
    module docstring; they are not digitised from a published map (docs/fidelity.md)."""

    displacement_l: float = 2.261
    fmep_bar: tuple[float, float, float] = (0.97, 0.15, 0.05)  # Heywood eq. 13.15, in N/1000
    fmep_scale: float = 0.7  # fitted on the paper traces: ~30 % below the 1980s correlation
    eta_ig_max: float = 0.38
    light_load_loss: float = 0.12
    light_load_bmep_bar: float = 2.0
    knock_bmep_bar: tuple[float, float] = (11.0, 17.0)  # knock-limited bmep at knock_rpm
    knock_rpm: tuple[float, float] = (1500.0, 3500.0)
    knock_loss_per_bar: float = 0.012


class EngineMap:
    """Friction torque and fuel power of the engine (see module docstring)."""

    __slots__ = ("p", "_nm_per_bar")

    def __init__(self, params: EngineMapParams) -> None:
        self.p = params
        self._nm_per_bar = BAR_PA * params.displacement_l * 1e-3 / (4.0 * math.pi)

    def bmep_bar(self, torque_nm: float) -> float:
        return torque_nm / self._nm_per_bar

    def friction_torque_nm(self, rpm: float) -> float:
        """Mechanical friction at engine speed rpm (fmep correlation)."""
        a, b, c = self.p.fmep_bar
        n = rpm / 1000.0
        return self.p.fmep_scale * (a + b * n + c * n * n) * self._nm_per_bar

    def indicated_efficiency(self, rpm: float, brake_torque_nm: float) -> float:
        p = self.p
        bmep = max(self.bmep_bar(brake_torque_nm), 0.0)
        (b0, b1), (r0, r1) = p.knock_bmep_bar, p.knock_rpm
        knock_bmep = b0 + (b1 - b0) * min(1.0, max(0.0, (rpm - r0) / (r1 - r0)))
        eta = p.eta_ig_max * (1.0 - p.light_load_loss * math.exp(-bmep / p.light_load_bmep_bar))
        return eta - p.knock_loss_per_bar * max(0.0, bmep - knock_bmep)

    def fuel_power_w(self, rpm: float, brake_torque_nm: float, loss_torque_nm: float) -> float:
        """Fuel power at lambda 1 for the brake torque plus friction, pumping and accessory
        torques (``loss_torque_nm``) at engine speed rpm."""
        omega = rpm * math.tau / 60.0
        indicated_w = (max(brake_torque_nm, 0.0) + loss_torque_nm) * omega
        return indicated_w / self.indicated_efficiency(rpm, brake_torque_nm)

    def brake_efficiency(self, rpm: float, brake_torque_nm: float, loss_torque_nm: float) -> float:
        """Brake thermal efficiency at (rpm, torque): brake power / fuel power."""
        omega = rpm * math.tau / 60.0
        return brake_torque_nm * omega / self.fuel_power_w(rpm, brake_torque_nm, loss_torque_nm)
