"""Closed 100 Hz loop for the low-level tests: noisy INS/RTK sensors -> Kalman estimator ->
fused pedal controller -> in-test plant, driven by the IDM-based target generator of the paper's
speed-profile test (section "Low-level speed profile tracking performance"), fed the measured
(estimated) speed as the paper's v_d = v + a_d dt reads (vilrt.control.idm.IdmTargetGenerator)."""

from __future__ import annotations

import functools
import math
import random
from dataclasses import dataclass, field

from vilrt.control.estimator import EstimatorParams, SpeedEstimator
from vilrt.control.following_params import TargetGeneratorParams
from vilrt.control.idm import IdmTargetGenerator
from vilrt.control.pedal_controller import PedalController, PedalControllerParams
from vilrt.control.pedal_map import PedalMap, PedalMapParams

DT_S = 0.01


@dataclass
class Trace:
    t_s: list = field(default_factory=list)
    v_mps: list = field(default_factory=list)
    v0_mps: list = field(default_factory=list)
    a_d: list = field(default_factory=list)
    a_mps2: list = field(default_factory=list)
    pedal: list = field(default_factory=list)
    region: list = field(default_factory=list)


def run_square_wave(plant, map_params: PedalMapParams, ctrl_params: PedalControllerParams,
                    levels_mps=(6.0, 14.0), period_s: float = 40.0, duration_s: float = 120.0,
                    seed: int = 0, measured_speed: bool = True) -> tuple[Trace, PedalController]:
    """``measured_speed=False`` runs the target generator on its own integrated speed instead."""
    rng = random.Random(seed)
    est = SpeedEstimator(EstimatorParams())
    ctrl = PedalController(ctrl_params, PedalMap(map_params))
    plant.reset(v_mps=levels_mps[0])
    target = IdmTargetGenerator(TargetGeneratorParams(), levels_mps[0])
    trace = Trace()
    pedal = 0.0
    n = int(round(duration_s / DT_S))
    for k in range(n):
        t = k * DT_S
        v, a = plant.step(pedal, DT_S)
        est.update_acceleration(t, a + rng.gauss(0.0, 0.1))
        est.update_speed(t, v + rng.gauss(0.0, 0.03))
        if k % 10 == 0:
            est.update_position(t, plant.s_m + rng.gauss(0.0, 0.02))
        e = est.estimate(t)
        v0 = levels_mps[int(t // (period_s / 2.0)) % len(levels_mps)]
        a_d, _ = target.step(v0, DT_S, v_measured_mps=e.v_mps if measured_speed else None)
        cmd = ctrl.step(a_d, e.v_mps, e.a_mps2, DT_S, e.valid)
        pedal = cmd.pedal
        trace.t_s.append(t)
        trace.v_mps.append(v)
        trace.v0_mps.append(v0)
        trace.a_d.append(a_d)
        trace.a_mps2.append(a)
        trace.pedal.append(pedal)
        trace.region.append(cmd.region)
    return trace, ctrl


def steady_state_errors(trace: Trace, period_s: float, window_s: float = 5.0) -> list[float]:
    """Speed error v - v_0 over the last ``window_s`` of every plateau."""
    half = period_s / 2.0
    out = []
    for t, v, v0 in zip(trace.t_s, trace.v_mps, trace.v0_mps):
        if (t % half) >= half - window_s:
            out.append(v - v0)
    return out


def rms(values) -> float:
    values = list(values)
    return math.sqrt(sum(x * x for x in values) / len(values)) if values else math.nan


@functools.cache
def calibrated_map(vehicle_name: str) -> PedalMapParams:
    """Maps calibrated once per test session by the real calibration code on the in-test plant."""
    from lowlevel_plant import EV, ICEV, MiniPlant

    from vilrt.control.calibration import CalibrationParams, fit_maps, run_sweeps

    vehicle = {"icev": ICEV, "ev": EV}[vehicle_name]
    params = CalibrationParams()
    maps, _ = fit_maps(run_sweeps(MiniPlant(vehicle), params), params, vehicle_name)
    return maps
