"""Minimal in-test longitudinal vehicle for the low-level tests: small, fast and fully known, so
the tests can set grade and powertrain character directly (the same behaviours are also tested
on the project's simulated vehicle, ``vilrt.plant``, in test_lowlevel_plant_tracking.py).
Deliberately nonlinear and region dependent (paper Fig. SSLongiCtrl):

- accelerator: traction = p^gamma * min(F_peak, P_max / v), through a first-order powertrain lag;
- pedals released: automatic-transmission creep force below ``v_creep`` (the idle speed emerges
  where creep balances resistance) and engine braking / regeneration proportional to speed above;
- brake: quadratic-plus-linear in pedal travel, opposing motion, holding the car at standstill;
- resistance: aerodynamic drag, rolling resistance and a road grade that varies with position;
- the signed pedal command passes a rate-limited actuator (> 0 accelerator, < 0 brake).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

G = 9.81


@dataclass(frozen=True)
class MiniVehicle:
    mass_kg: float = 1800.0
    cda_m2: float = 0.80
    crr: float = 0.012
    rho_kg_m3: float = 1.2
    traction_peak_n: float = 6500.0
    power_max_w: float = 120e3
    pedal_gamma: float = 1.6
    powertrain_tau_s: float = 0.25
    creep_force_n: float = 900.0
    creep_speed_mps: float = 2.5
    coast_brake_n_per_mps: float = 18.0
    brake_force_max_n: float = 16000.0
    pedal_rate_per_s: float = 4.0
    grade_amplitude: float = 0.0
    grade_wavelength_m: float = 400.0


ICEV = MiniVehicle()
EV = MiniVehicle(mass_kg=1550.0, cda_m2=0.72, crr=0.010, traction_peak_n=5200.0, power_max_w=80e3,
                 pedal_gamma=1.15, powertrain_tau_s=0.08, creep_force_n=600.0, creep_speed_mps=2.0,
                 coast_brake_n_per_mps=40.0, brake_force_max_n=14000.0)


class MiniPlant:
    """Integrates the vehicle at the caller's step; ``step(pedal, dt)`` returns ``(v, a)``."""

    def __init__(self, vehicle: MiniVehicle, grade_amplitude: float | None = None) -> None:
        self.vehicle = vehicle
        self.grade_amplitude = vehicle.grade_amplitude if grade_amplitude is None else grade_amplitude
        self.reset()

    def reset(self, v_mps: float = 0.0, s_m: float = 0.0) -> None:
        self.v_mps = v_mps
        self.s_m = s_m
        self.a_mps2 = 0.0
        self.pedal = 0.0
        self._traction_n = 0.0

    def grade(self, s_m: float) -> float:
        veh = self.vehicle
        return self.grade_amplitude * math.sin(2.0 * math.pi * s_m / veh.grade_wavelength_m)

    def step(self, pedal_cmd: float, dt_s: float) -> tuple[float, float]:
        veh = self.vehicle
        dp = max(min(pedal_cmd - self.pedal, veh.pedal_rate_per_s * dt_s), -veh.pedal_rate_per_s * dt_s)
        self.pedal = max(min(self.pedal + dp, 1.0), -1.0)
        v = self.v_mps
        accel = max(self.pedal, 0.0)
        brake = max(-self.pedal, 0.0)
        traction_target = accel**veh.pedal_gamma * min(veh.traction_peak_n, veh.power_max_w / max(v, 0.1))
        creep = veh.creep_force_n * max(0.0, 1.0 - v / veh.creep_speed_mps)
        coast = -veh.coast_brake_n_per_mps * max(v - veh.creep_speed_mps, 0.0) * max(1.0 - 10.0 * accel, 0.0)
        traction_target += creep + coast
        self._traction_n += (traction_target - self._traction_n) * min(dt_s / veh.powertrain_tau_s, 1.0)
        resist = 0.5 * veh.rho_kg_m3 * veh.cda_m2 * v * v + veh.crr * veh.mass_kg * G
        resist += veh.mass_kg * G * self.grade(self.s_m)
        brake_n = veh.brake_force_max_n * (0.7 * brake * brake + 0.3 * brake)
        net = self._traction_n - resist
        if v <= 1e-3 and net - brake_n <= 0.0 and net <= brake_n + veh.crr * veh.mass_kg * G:
            # Standing and the brake (or static friction) holds it.
            self.v_mps, self.a_mps2 = 0.0, 0.0
            return 0.0, 0.0
        a = (net - brake_n) / veh.mass_kg
        v_new = v + a * dt_s
        if v_new < 0.0:  # brakes stop the car, they do not reverse it
            v_new = 0.0
            a = -v / dt_s
        self.s_m += 0.5 * (v + v_new) * dt_s
        self.v_mps, self.a_mps2 = v_new, a
        return v_new, a


def make_plant(vehicle: str) -> MiniPlant:
    """Factory for ``tools/calibrate_pedals.py --plant lowlevel_plant:make_plant``."""
    return MiniPlant({"icev": ICEV, "ev": EV}[vehicle])
