"""Drive the simulated car along a measured speed trace (a chassis-dynamometer driver robot).

Used to calibrate and check the powertrain truth against the paper's measured time series: the
paper gives its ego speed and fuel rate (or battery power) against track position, so
:func:`trace_in_time` turns a speed-over-position trace into time samples, and
:func:`follow_speed_trace` drives a :class:`~vilrt.plant.vehicle.VehiclePlant` along them with a
PI speed controller on the signed pedal plus an acceleration feed-forward, sampling the
powertrain's truth with a caller-supplied function.

Standstill cannot be read off a trace over position (time passes, the position does not); the
trace is therefore floored at ``v_floor_mps`` and comparisons are made where the car moves.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vilrt.plant.vehicle import PlantCommand, VehiclePlant

KP_PER_MPS = 0.6     # pedal per m/s speed error
KI_PER_M = 0.25      # pedal per m of integrated speed error
KFF_S2PM = 0.12      # pedal per m/s^2 of the trace's acceleration


def trace_in_time(x_m: np.ndarray, v_mps: np.ndarray, dt_s: float,
                  v_floor_mps: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, x, v) on a dt grid from a speed-over-position trace (x increasing; v floored)."""
    order = np.argsort(x_m, kind="stable")
    x, v = np.asarray(x_m, float)[order], np.maximum(np.asarray(v_mps, float)[order], v_floor_mps)
    t_at_x = np.concatenate(([0.0], np.cumsum(np.diff(x) / (0.5 * (v[1:] + v[:-1])))))
    t = np.arange(0.0, t_at_x[-1], dt_s)
    return t, np.interp(t, t_at_x, x), np.interp(t, t_at_x, v)


def follow_speed_trace(plant: VehiclePlant, t_s: np.ndarray, v_ref_mps: np.ndarray,
                       sample: Callable[[VehiclePlant], float]) -> np.ndarray:
    """Drive ``plant`` along (t, v_ref) (uniform t); returns ``sample(plant)`` after each step."""
    dt = float(t_s[1] - t_s[0])
    a_ref = np.gradient(v_ref_mps, dt)
    cmd = PlantCommand()
    integral = 0.0
    out = np.empty(len(t_s))
    for k in range(len(t_s)):
        target = v_ref_mps[min(k + 1, len(t_s) - 1)]
        err = target - plant.state.v_mps
        pedal = KFF_S2PM * a_ref[k] + KP_PER_MPS * err + KI_PER_M * integral
        cmd.pedal_setpoint = min(1.0, max(-1.0, pedal))
        if cmd.pedal_setpoint == pedal:      # no wind-up while saturated
            integral += err * dt
        plant.step(dt, cmd)
        out[k] = sample(plant)
    return out
