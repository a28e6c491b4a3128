"""The plant along the paper's measured ICEV traces: fuel-rate error and lap totals.

The paper gives, for lap 3 of its microsimulation, the Mazda's speed and OBD fuel rate against
track position per controller (``vilrt/data/paper``). :func:`fuel_trace_fit` drives the ICEV plant
along each speed trace (``speed_trace``) and compares its true fuel rate with the measured one:

* ``rmse_gps``: RMSE of the fuel rate averaged over ``BIN_M`` position bins (the two curves are
  digitised separately, so point-wise errors mostly measure misalignment);
* ``fuel_g`` (measured, plant): fuel over the lap window where the car moves (v > ``V_MOVING_MPS``),
  integral of rate / v over position (standstill time cannot be read off a position trace).

The controller-to-controller differences of ``fuel_g`` are the check of the issue's item 1: does
the plant, on the paper's own speed traces, see the paper's fuel differences?
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vilrt.plant.speed_trace import follow_speed_trace, trace_in_time
from vilrt.plant.vehicle import IcevConfig, VehiclePlant

DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "paper"
CONTROLLERS = ("WIE", "IDM", "MPC_U", "MPC_C")
WINDOW_M = (500.0, 2800.0)   # where both traces of every controller have data
BIN_M = 50.0
V_MOVING_MPS = 2.0
DT_S = 0.05


@dataclass(frozen=True, slots=True)
class TraceFit:
    controller: str
    rmse_gps: float
    fuel_measured_g: float
    fuel_plant_g: float


def load_trace(name: str, controller: str) -> np.ndarray:
    """(position [m], value) rows of ``{name}__{controller}.csv`` (e.g. name VIL_mf_Mazda)."""
    return np.loadtxt(DATA_DIR / f"{name}__{controller}.csv", delimiter=",", skiprows=1)


def fuel_trace_fit(config: IcevConfig, controller: str) -> TraceFit:
    """Drive the plant of ``config`` along the paper's lap-3 speed trace of ``controller``."""
    vel, mf = load_trace("VIL_Vel_Mazda", controller), load_trace("VIL_mf_Mazda", controller)
    t, x, v_ref = trace_in_time(vel[:, 0], vel[:, 1], DT_S)
    plant = VehiclePlant.from_config(config, v0_mps=float(v_ref[0]))
    rate = follow_speed_trace(plant, t, v_ref, lambda p: p.powertrain.fuel_rate_gps)
    xs = np.arange(WINDOW_M[0], WINDOW_M[1], 0.5)
    v = np.interp(xs, vel[:, 0], vel[:, 1])
    measured, simulated = np.interp(xs, mf[:, 0], mf[:, 1]), np.interp(xs, x, rate)
    bins = ((xs - xs[0]) // BIN_M).astype(int)
    err = np.bincount(bins, simulated - measured) / np.bincount(bins)
    moving = v > V_MOVING_MPS
    dx = xs[1] - xs[0]
    return TraceFit(controller, float(np.sqrt(np.mean(err * err))),
                    float(np.sum(measured[moving] / v[moving]) * dx),
                    float(np.sum(simulated[moving] / v[moving]) * dx))


def fit_all(config: IcevConfig) -> list[TraceFit]:
    return [fuel_trace_fit(config, c) for c in CONTROLLERS]


def savings_pct(fits: list[TraceFit]) -> dict[str, tuple[float, float]]:
    """Per controller: (measured, plant) fuel difference against WIE [%]."""
    wie = fits[0]
    return {f.controller: (100.0 * (f.fuel_measured_g / wie.fuel_measured_g - 1.0),
                           100.0 * (f.fuel_plant_g / wie.fuel_plant_g - 1.0)) for f in fits}
