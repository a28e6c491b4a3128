"""BEV powertrain like the paper's Nissan Leaf (AZE0, 80 kW motor, 24 kWh pack).

Model (choices documented here; the paper gives the battery model only):
- Pedal map: motor torque demand d = pedal**pedal_exponent of the torque/power envelope, with a short
  first-order lag. Lifting off gives a mild coast regen force; below ``regen_fade_mps`` all regen fades
  out linearly (FASTSim-style low-speed regen limit), and an idle-like creep force acts below
  ``creep_speed_mps`` (paper Fig. SSLongiCtrl region 3).
- Brake blending: the brake demand is served by regen up to the regen torque/power limit, the rest
  by the friction brake (returned to the longitudinal model).
- Motor + inverter losses: P_loss = loss_const + loss_frac |P_mech| + loss_torque (T/T_max)^2.
- Battery (paper section "Battery electric vehicle"): V_T = V_OC(SOC) - R_s I with R_s = 0.1 Ohm,
  current positive = discharge, solved from the terminal power P = V_T I; SOC by coulomb counting.
  V_OC(SOC) of 96 LMO cells in series, near-linear in mid SOC as the paper assumes.
- Truth: chemical energy E = integral V_OC I dt, which equals paper eq. (ebattery)'s integrand
  V_T I + R_s I^2 exactly; split into discharge (I > 0) and regen (I < 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vilrt.plant.table import Table1D

RPM_PER_RADPS = 60.0 / math.tau


@dataclass(frozen=True, slots=True)
class EvParams:
    """Nissan Leaf 2013 (AZE0): EM57 motor 80 kW / 254 N m, reduction 7.9377, 24 kWh 96s2p pack
    (66.2 Ah); R_s = 0.1 Ohm from the paper; regen limits and losses are engineering estimates."""

    motor_max_torque_nm: float = 254.0
    motor_max_power_w: float = 80e3
    motor_max_rpm: float = 10390.0
    gear_ratio: float = 7.9377
    driveline_efficiency: float = 0.97
    regen_max_torque_nm: float = 180.0
    regen_max_power_w: float = 30e3
    regen_fade_mps: tuple[float, ...] = (1.5, 4.0)  # regen zero below the first, full above the second
    coast_regen_force_n: float = 350.0
    creep_force_n: float = 700.0
    creep_speed_mps: float = 2.0
    pedal_exponent: float = 1.3
    torque_time_constant_s: float = 0.06
    loss_const_w: float = 400.0
    loss_frac: float = 0.08
    loss_torque_w: float = 2500.0
    aux_power_w: float = 600.0
    battery_capacity_ah: float = 66.2
    series_resistance_ohm: float = 0.1  # paper: R_s = 0.1 Ohm
    ocv_soc: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
    ocv_v: tuple[float, ...] = (316.8, 340.8, 347.5, 353.3, 359.0, 363.8, 368.6, 374.4, 381.1, 388.8, 396.5)
    soc_initial: float = 0.8
    max_discharge_power_w: float = 90e3
    max_charge_power_w: float = 35e3


class EvPowertrain:
    """Motor, inverter and battery state and truth. Call :meth:`step` once per plant sub-step."""

    __slots__ = (
        "p",
        "wheel_radius_m",
        "_ocv",
        "torque_nm",
        "motor_rpm",
        "soc",
        "ocv_v",
        "current_a",
        "terminal_v",
        "battery_power_w",
        "energy_discharge_j",
        "energy_regen_j",
        "regen_force_n",
        "_g_over_r",
    )

    def __init__(self, params: EvParams, wheel_radius_m: float) -> None:
        self.p = params
        self.wheel_radius_m = wheel_radius_m
        self._ocv = Table1D(params.ocv_soc, params.ocv_v)
        self._g_over_r = params.gear_ratio / wheel_radius_m
        self.torque_nm = 0.0
        self.motor_rpm = 0.0
        self.soc = params.soc_initial
        self.ocv_v = self._ocv(self.soc)
        self.current_a = 0.0
        self.terminal_v = self.ocv_v
        self.battery_power_w = 0.0
        self.energy_discharge_j = 0.0
        self.energy_regen_j = 0.0
        self.regen_force_n = 0.0

    @property
    def energy_net_j(self) -> float:
        """True net chemical energy drawn from the battery (regen counted negative)."""
        return self.energy_discharge_j + self.energy_regen_j

    def _regen_fade(self, v_mps: float) -> float:
        lo, hi = self.p.regen_fade_mps
        return min(1.0, max(0.0, (v_mps - lo) / (hi - lo)))

    def step(self, dt_s: float, v_mps: float, accel_pedal: float, brake_demand_n: float) -> tuple[float, float]:
        """Advance by dt; returns ``(drive_force_n, friction_brake_demand_n)``."""
        p = self.p
        omega = v_mps * self._g_over_r
        self.motor_rpm = omega * RPM_PER_RADPS
        drive_limit = p.motor_max_torque_nm if omega < 1.0 else min(p.motor_max_torque_nm, p.motor_max_power_w / omega)
        if self.motor_rpm >= p.motor_max_rpm:
            drive_limit = 0.0
        fade = self._regen_fade(v_mps)
        regen_limit_nm = fade * (
            p.regen_max_torque_nm if omega < 1.0 else min(p.regen_max_torque_nm, p.regen_max_power_w / omega)
        )
        demand = accel_pedal**p.pedal_exponent
        coast_n = fade * p.coast_regen_force_n if demand <= 1e-4 else 0.0
        wanted_regen_nm = (coast_n + brake_demand_n) / (self._g_over_r * p.driveline_efficiency)
        regen_nm = min(wanted_regen_nm, regen_limit_nm)
        torque_target = demand * drive_limit - regen_nm
        self.torque_nm += dt_s / (p.torque_time_constant_s + dt_s) * (torque_target - self.torque_nm)
        friction_n = max(0.0, brake_demand_n + coast_n - regen_nm * self._g_over_r * p.driveline_efficiency)
        creep = p.creep_force_n * max(0.0, 1.0 - v_mps / p.creep_speed_mps)
        if self.torque_nm >= 0.0:
            drive_n = self.torque_nm * self._g_over_r * p.driveline_efficiency
        else:
            drive_n = self.torque_nm * self._g_over_r / p.driveline_efficiency
        self.regen_force_n = max(0.0, -drive_n)
        self._battery(dt_s, omega, creep * v_mps)
        return drive_n + creep, friction_n

    def _battery(self, dt_s: float, omega: float, creep_power_w: float) -> None:
        p = self.p
        mech_w = self.torque_nm * omega + creep_power_w
        loss_w = (
            p.loss_const_w + p.loss_frac * abs(mech_w) + p.loss_torque_w * (self.torque_nm / p.motor_max_torque_nm) ** 2
        )
        power = min(p.max_discharge_power_w, max(-p.max_charge_power_w, mech_w + loss_w + p.aux_power_w))
        r = p.series_resistance_ohm
        ocv = self._ocv(self.soc)
        disc = ocv * ocv - 4.0 * r * power
        current = (ocv - math.sqrt(max(disc, 0.0))) / (2.0 * r)  # positive = discharge
        self.ocv_v = ocv
        self.current_a = current
        self.terminal_v = ocv - r * current
        self.battery_power_w = self.terminal_v * current
        energy = ocv * current * dt_s  # = (V_T I + R_s I^2) dt
        if energy >= 0.0:
            self.energy_discharge_j += energy
        else:
            self.energy_regen_j += energy
        self.soc -= current * dt_s / (3600.0 * p.battery_capacity_ah)
