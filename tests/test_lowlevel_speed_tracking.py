"""Paper "Low-level speed profile tracking performance": square-wave speed profile with the IDM
target generator (a_0 = +-2 m/s^2) on the in-test vehicle with grade and drag, full loop
(noisy sensors -> KF -> fused pedal controller)."""

import pytest

from lowlevel_loop import calibrated_map, rms, run_square_wave, steady_state_errors
from lowlevel_plant import EV, ICEV, MiniPlant

from vilrt.control.estimator import EstimatorParams, SpeedEstimator
from vilrt.control.pedal_controller import PedalController, PedalControllerParams
from vilrt.control.pedal_map import ACCELERATOR, BRAKE, LOW_SPEED, PedalMap

PERIOD_S = 40.0
GRADE = 0.03  # +-3 % road grade along the route (wavelength 400 m)
VEHICLES = {"icev": ICEV, "ev": EV}


def pedal_swaps(pedals) -> int:
    """Accelerator <-> brake changes (a release in between counts once)."""
    swaps, side = 0, 0
    for p in pedals:
        s = 1 if p > 1e-9 else (-1 if p < -1e-9 else 0)
        if s and side and s != side:
            swaps += 1
        if s:
            side = s
    return swaps


@pytest.mark.parametrize("name", ["icev", "ev"])
def test_square_wave_steady_state_error_and_no_chatter(name, record_property):
    trace, ctrl = run_square_wave(MiniPlant(VEHICLES[name], grade_amplitude=GRADE),
                                  calibrated_map(name), PedalControllerParams(),
                                  period_s=PERIOD_S, duration_s=120.0)
    ss = steady_state_errors(trace, PERIOD_S)
    acc_err = [ad - a for ad, a in zip(trace.a_d, trace.a_mps2)]
    ss_acc = [ad - a for t, ad, a in zip(trace.t_s, trace.a_d, trace.a_mps2)
              if t % (PERIOD_S / 2) >= PERIOD_S / 2 - 5.0]
    record_property("steady_state_speed_error_max_mps", max(map(abs, ss)))
    record_property("accel_tracking_rms_mps2", rms(acc_err))
    record_property("accel_tracking_rms_steady_mps2", rms(ss_acc))
    print(f"{name}: steady-state |v - v0| max {max(map(abs, ss)):.3f} m/s, acceleration "
          f"tracking rms {rms(acc_err):.3f} m/s^2 (steady {rms(ss_acc):.3f})")
    assert max(map(abs, ss)) <= 0.06  # the paper's +-0.06 m/s
    edges = int(120.0 // (PERIOD_S / 2)) - 1
    assert ctrl.pedal_map.selector.switches <= 2 * edges + 2  # no sustained mode chatter
    assert pedal_swaps(trace.pedal) <= 2 * edges + 2
    assert set(trace.region) >= {ACCELERATOR, BRAKE}
    overshoot = max(v - v0 for v, v0 in zip(trace.v_mps, trace.v0_mps) if v0 == 14.0)
    assert overshoot < 0.3  # "without notable overshoot"
    assert rms(ss_acc) < 0.15


def test_feedback_beats_map_only_on_grade():
    map_params = calibrated_map("icev")
    errors = {}
    for w in (0.5, 1.0):
        trace, _ = run_square_wave(MiniPlant(ICEV, grade_amplitude=GRADE), map_params,
                                   PedalControllerParams(map_weight=w), period_s=PERIOD_S,
                                   duration_s=80.0)
        errors[w] = max(map(abs, steady_state_errors(trace, PERIOD_S)))
    assert errors[0.5] < 0.5 * errors[1.0]


@pytest.mark.parametrize("name", ["icev", "ev"])
def test_stop_through_low_speed_map_and_hold(name):
    """Brake from 8 m/s to standstill at -1 m/s^2: brake map, then low-speed map, then hold."""
    plant = MiniPlant(VEHICLES[name])
    plant.reset(v_mps=8.0)
    est = SpeedEstimator(EstimatorParams())
    ctrl = PedalController(PedalControllerParams(), PedalMap(calibrated_map(name)))
    regions, pedal = [], 0.0
    for k in range(2000):
        t = k * 0.01
        v, a = plant.step(pedal, 0.01)
        est.update_acceleration(t, a)
        est.update_speed(t, v)
        e = est.estimate(t)
        a_d = -1.0 if e.v_mps > 0.05 else 0.0
        cmd = ctrl.step(a_d, e.v_mps, e.a_mps2, 0.01, e.valid)
        pedal = cmd.pedal
        regions.append(cmd.region)
    assert regions[0] == BRAKE and LOW_SPEED in regions
    assert regions.index(LOW_SPEED) > regions.index(BRAKE)
    assert plant.v_mps == 0.0 and pedal < 0.0  # stopped and held against creep
    assert ctrl.pedal_map.selector.switches <= 3


def test_target_generator_needs_the_measured_speed():
    """Why the loop feeds the measured speed to the generator (vilrt.control.idm): the pedal
    controller closes the loop on acceleration only, so a target that integrates its own speed
    lets the speed error drift far beyond the paper's +-0.06 m/s."""
    errors = {}
    for measured in (True, False):
        trace, _ = run_square_wave(MiniPlant(ICEV, grade_amplitude=GRADE), calibrated_map("icev"),
                                   PedalControllerParams(), period_s=PERIOD_S, duration_s=120.0,
                                   measured_speed=measured)
        errors[measured] = max(map(abs, steady_state_errors(trace, PERIOD_S)))
    assert errors[True] <= 0.06 and errors[False] > 0.3
