"""The plant along the paper's measured traces: ICEV fuel rate and EV battery power.

The paper gives, for lap 3 of its microsimulation, the Mazda's speed and OBD fuel rate against
track position per controller (``vilrt/data/paper``). :func:`fuel_trace_fit` drives the ICEV plant
along each speed trace (``speed_trace``) and compares its true fuel rate with the measured one:

* ``rmse_gps``: RMSE of the fuel rate averaged over ``BIN_M`` position bins (the two curves are
  digitised separately, so point-wise errors mostly measure misalignment);
* ``fuel_g`` (measured, plant): fuel over the lap window where the car moves (v > ``V_MOVING_MPS``),
  integral of rate / v over position (standstill time cannot be read off a position trace).

The controller-to-controller differences of ``fuel_g`` are the check of the issue's item 1: does
the plant, on the paper's own speed traces, see the paper's fuel differences?

For the EV the paper gives the Leaf's battery power out / in (``{US06,UDDS}_p{out,in}_Nissan__*``)
against position over lap 1 of the drive cycles, but not its speed. :func:`ev_power_fit` drives
the EV plant along the PV's modified cycle instead (the ego follows it; the caller passes the PV's
speed in time, ``vilrt.sim.drive_cycle.modified_cycle``) and compares position means of the
battery power with the mean of the four controllers' traces, which scatter around the PV's
(averaging over position weights every metre alike, as a trace over position does; standstill
does not count). ``EV_ALIGN_M``: trace position = ego distance since its start + 30 m, the
cross-correlation maximum of the plant's power with the traces (0.69 US06, 0.77 UDDS).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from vilrt.plant.vehicle import EvConfig, IcevConfig

# The plant (vilrt.plant.vehicle, speed_trace) is imported where it is driven: the traces and
# their window are also read by the tables' scoring (vilrt.campaign.paper), which needs no plant.

DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "paper"
CONTROLLERS = ("WIE", "IDM", "MPC_U", "MPC_C")
WINDOW_M = (500.0, 2800.0)   # where both traces of every controller have data
BIN_M = 50.0
V_MOVING_MPS = 2.0
DT_S = 0.05
EV_CYCLES = ("US06", "UDDS")
EV_ALIGN_M = 30.0


@dataclass(frozen=True, slots=True)
class TraceFit:
    controller: str
    rmse_gps: float
    fuel_measured_g: float
    fuel_plant_g: float


def load_trace(name: str, controller: str) -> np.ndarray:
    """(position [m], value) rows of ``{name}__{controller}.csv`` (e.g. name VIL_mf_Mazda)."""
    return np.loadtxt(DATA_DIR / f"{name}__{controller}.csv", delimiter=",", skiprows=1)


_WINDOW_XS = np.arange(WINDOW_M[0], WINDOW_M[1], 0.5)  # position grid of the window [m]


def _moving_fuel_g(rate_gps: np.ndarray, v_mps: np.ndarray) -> float:
    """Fuel over ``_WINDOW_XS`` where the car moves: the integral of rate / v over position."""
    moving = v_mps > V_MOVING_MPS
    return float(np.sum(rate_gps[moving] / v_mps[moving]) * (_WINDOW_XS[1] - _WINDOW_XS[0]))


def measured_window_fuel_g(controller: str) -> float:
    """The paper's measured lap-3 fuel [g] of ``controller`` over ``WINDOW_M`` where it moves."""
    vel, mf = load_trace("VIL_Vel_Mazda", controller), load_trace("VIL_mf_Mazda", controller)
    return _moving_fuel_g(np.interp(_WINDOW_XS, mf[:, 0], mf[:, 1]), np.interp(_WINDOW_XS, vel[:, 0], vel[:, 1]))


def fuel_trace_fit(config: IcevConfig, controller: str) -> TraceFit:
    """Drive the plant of ``config`` along the paper's lap-3 speed trace of ``controller``."""
    from vilrt.plant.speed_trace import follow_speed_trace, trace_in_time
    from vilrt.plant.vehicle import VehiclePlant

    vel, mf = load_trace("VIL_Vel_Mazda", controller), load_trace("VIL_mf_Mazda", controller)
    t, x, v_ref = trace_in_time(vel[:, 0], vel[:, 1], DT_S)
    plant = VehiclePlant.from_config(config, v0_mps=float(v_ref[0]))
    rate = follow_speed_trace(plant, t, v_ref, lambda p: p.powertrain.fuel_rate_gps)
    xs = _WINDOW_XS
    v = np.interp(xs, vel[:, 0], vel[:, 1])
    measured, simulated = np.interp(xs, mf[:, 0], mf[:, 1]), np.interp(xs, x, rate)
    bins = ((xs - xs[0]) // BIN_M).astype(int)
    err = np.bincount(bins, simulated - measured) / np.bincount(bins)
    return TraceFit(controller, float(np.sqrt(np.mean(err * err))), _moving_fuel_g(measured, v), _moving_fuel_g(simulated, v))


def fit_all(config: IcevConfig) -> list[TraceFit]:
    return [fuel_trace_fit(config, c) for c in CONTROLLERS]


def savings_pct(fits: list[TraceFit]) -> dict[str, tuple[float, float]]:
    """Per controller: (measured, plant) fuel difference against WIE [%]."""
    wie = fits[0]
    return {f.controller: (100.0 * (f.fuel_measured_g / wie.fuel_measured_g - 1.0),
                           100.0 * (f.fuel_plant_g / wie.fuel_plant_g - 1.0)) for f in fits}


@dataclass(frozen=True, slots=True)
class EvPowerFit:
    """Battery power [kW] over the trace window, paper (mean of the controllers) and plant."""

    cycle: str
    rmse_kw: float           # net battery power, means over BIN_M position bins
    out_paper_kw: float      # position means of the discharge power
    out_plant_kw: float
    in_paper_kw: float       # ... and of the regen power (negative)
    in_plant_kw: float


def _over(x_m: np.ndarray, y: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """``y`` as a function of position, sampled at ``xs`` (x sorted; repeated x keep their order)."""
    order = np.argsort(x_m, kind="stable")
    return np.interp(xs, x_m[order], y[order])


def ev_power_fit(config: EvConfig, cycle: str, t_s: np.ndarray, v_mps: np.ndarray) -> EvPowerFit:
    """Drive the EV plant of ``config`` along the PV's speed (``t_s`` uniform, from the cycle's
    start) and compare its battery power with the paper's lap-1 traces of ``cycle``."""
    from vilrt.plant.speed_trace import follow_speed_trace
    from vilrt.plant.vehicle import VehiclePlant

    plant = VehiclePlant.from_config(config, v0_mps=float(v_mps[0]))
    power_kw = follow_speed_trace(plant, t_s, v_mps, lambda p: p.powertrain.battery_power_w) * 1e-3
    x = np.concatenate(([0.0], np.cumsum(0.5 * (v_mps[1:] + v_mps[:-1]) * np.diff(t_s)))) + EV_ALIGN_M
    moving = v_mps > V_MOVING_MPS
    xs = _WINDOW_XS
    out_pl = _over(x[moving], np.maximum(power_kw[moving], 0.0), xs)
    in_pl = _over(x[moving], np.minimum(power_kw[moving], 0.0), xs)
    traces = [(load_trace(f"{cycle}_pout_Nissan", c), load_trace(f"{cycle}_pin_Nissan", c)) for c in CONTROLLERS]
    out_pa = np.mean([_over(o[:, 0], o[:, 1], xs) for o, _ in traces], axis=0)
    in_pa = np.mean([_over(i[:, 0], i[:, 1], xs) for _, i in traces], axis=0)
    bins = ((xs - xs[0]) // BIN_M).astype(int)
    err = np.bincount(bins, out_pl + in_pl - out_pa - in_pa) / np.bincount(bins)
    return EvPowerFit(cycle, float(np.sqrt(np.mean(err * err))), float(out_pa.mean()), float(out_pl.mean()),
                      float(in_pa.mean()), float(in_pl.mean()))
