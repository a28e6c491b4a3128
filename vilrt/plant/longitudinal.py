"""Longitudinal vehicle dynamics: road load, grade, friction brake, standstill.

    m_eff dv/dt = F_drive - F_brake - F_roll - F_aero - m g sin(theta)
    F_roll = m g C_rr cos(theta),  F_aero = 1/2 rho C_d A v^2      (FASTSim road-load form)

``F_drive`` comes from the powertrain (negative for engine braking / regen). Friction brake and
rolling resistance act like Coulomb friction: at standstill they hold the car up to their force,
so the car neither rolls backwards nor creeps against a held brake (no reverse driving is modelled;
on a grade steeper than the brake can hold the model stays at 0 m/s, a deliberate simplification).
The friction brake force is ``brake_max_decel * m * b**brake_exponent`` (progressive pedal) with a
first-order hydraulic lag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vilrt.plant.table import Table1D

G_MPS2 = 9.80665


@dataclass(frozen=True, slots=True)
class BodyParams:
    """Chassis and road load. Defaults: Mazda CX-7 (2010, FWD, public spec sheets);
    Leaf values in vilrt.plant.vehicle.LEAF_VEHICLE."""

    mass_kg: float = 1750.0  # curb 1,680 kg + driver and instrumentation
    rotating_mass_factor: float = 1.04  # m_eff = factor * m (wheels, driveline inertia)
    drag_coefficient: float = 0.34
    frontal_area_m2: float = 2.65
    rolling_resistance: float = 0.011
    air_density_kgpm3: float = 1.2
    wheel_radius_m: float = 0.362  # 235/60 R18
    brake_max_decel_mps2: float = 9.0  # at full brake pedal
    brake_exponent: float = 1.5  # progressive brake pedal
    brake_time_constant_s: float = 0.08
    # road grade [rad] against travelled distance s, repeated every grade_period_m (empty = flat)
    grade_s_m: tuple[float, ...] = ()
    grade_rad: tuple[float, ...] = ()
    grade_period_m: float = 0.0


class Road:
    """Grade as a function of travelled distance."""

    __slots__ = ("_table", "_period")

    def __init__(self, body: BodyParams) -> None:
        self._table = Table1D(body.grade_s_m, body.grade_rad) if body.grade_s_m else None
        self._period = body.grade_period_m

    def grade(self, s_m: float) -> float:
        if self._table is None:
            return 0.0
        return self._table(s_m % self._period if self._period > 0 else s_m)


class Longitudinal:
    """Integrates speed and distance; keeps the lagged friction-brake force."""

    __slots__ = ("body", "v_mps", "s_m", "a_mps2", "brake_force_n", "_m_eff")

    def __init__(self, body: BodyParams, v0_mps: float = 0.0) -> None:
        self.body = body
        self.v_mps = v0_mps
        self.s_m = 0.0
        self.a_mps2 = 0.0
        self.brake_force_n = 0.0
        self._m_eff = body.rotating_mass_factor * body.mass_kg

    def brake_demand_n(self, brake_pedal: float) -> float:
        """Total brake force the pedal asks for (before the lag, before regen blending)."""
        b = self.body
        return b.brake_max_decel_mps2 * b.mass_kg * brake_pedal**b.brake_exponent

    def road_load_n(self, v_mps: float, grade_rad: float) -> tuple[float, float]:
        """(aero + grade force, rolling-resistance magnitude) at speed v."""
        b = self.body
        aero = 0.5 * b.air_density_kgpm3 * b.drag_coefficient * b.frontal_area_m2 * v_mps * v_mps
        roll = b.mass_kg * G_MPS2 * b.rolling_resistance * math.cos(grade_rad)
        return aero + b.mass_kg * G_MPS2 * math.sin(grade_rad), roll

    def step(self, dt_s: float, drive_force_n: float, friction_brake_demand_n: float, grade_rad: float) -> float:
        """Advance by dt; returns the new speed."""
        alpha = dt_s / (self.body.brake_time_constant_s + dt_s)
        self.brake_force_n += alpha * (friction_brake_demand_n - self.brake_force_n)
        load, roll = self.road_load_n(self.v_mps, grade_rad)
        push = drive_force_n - load  # everything except the Coulomb-like forces
        resist = self.brake_force_n + roll
        v = self.v_mps
        if v <= 1e-6 and push <= resist:  # held at standstill
            a = 0.0
            v_new = 0.0
        else:
            a = (push - resist) / self._m_eff
            v_new = v + a * dt_s
            if v_new < 0.0:  # stopped within this step
                a = -v / dt_s
                v_new = 0.0
        self.s_m += 0.5 * (v + v_new) * dt_s
        self.v_mps = v_new
        self.a_mps2 = a
        return v_new
