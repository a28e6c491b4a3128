"""Fused pedal controller: w = 0 / w = 1, clamps, rate limit, one pedal at a time, fallbacks."""

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vilrt.control.pedal_controller import (BAD_ACCEL, BAD_COMMAND, BAD_DT, BAD_ESTIMATE,
                                            RATE_LIMITED, SATURATED, STANDSTILL_HOLD,
                                            PedalController, PedalControllerParams)
from vilrt.control.pedal_map import ACCELERATOR, BRAKE, PedalMap, PedalMapParams, PolySurfaceParams
from vilrt.control.pid import PID, PIDParams

from test_lowlevel_pedal_map import linear_coast_map

DT = 0.01


def sloped_map(scale: float = 1.0) -> PedalMapParams:
    """Maps linear in a: accelerator 0.2 + 0.2 an, brake 0.3 - 0.2 an (an = a / 2)."""
    base = linear_coast_map()
    lin = lambda c0, c1: PolySurfaceParams(order_v=0, order_a=1, v_min_mps=0.0, v_max_mps=30.0,
                                           a_min_mps2=-2.0, a_max_mps2=2.0,
                                           coefficients=(c0 * scale, c1 * scale))
    return PedalMapParams(vehicle="t", v_idle_mps=base.v_idle_mps, coast=base.coast,
                          accelerator=lin(0.2, 0.2), brake=lin(0.3, -0.2), low_speed=lin(0.1, -0.05))


def inputs(seed: int, n: int = 400):
    """(a_d, v_hat, a_hat) in the accelerator region with a small positive tracking error."""
    rng = random.Random(seed)
    out = []
    for k in range(n):
        a_d = rng.uniform(0.3, 1.5)
        error = 0.3 + 0.1 * math.sin(k / 20.0)
        out.append((a_d, rng.uniform(5.0, 20.0), a_d - error))
    return out


def test_weight_zero_is_pure_pid():
    pid_params = PIDParams(kp=0.2, ki=0.5, kd=0.01)
    params = PedalControllerParams(map_weight=0.0, rate_limit_per_s=1e6, pid=pid_params)
    a = PedalController(params, PedalMap(sloped_map(1.0)))
    b = PedalController(params, PedalMap(sloped_map(3.0)))  # different map values, same regions
    ref = PID(pid_params)
    for a_d, v_hat, a_hat in inputs(1):
        ca = a.step(a_d, v_hat, a_hat, DT)
        cb = b.step(a_d, v_hat, a_hat, DT)
        assert ca.region == ACCELERATOR and not ca.flags & SATURATED
        assert ca.pedal == cb.pedal == pytest.approx(ref.step(a_d - a_hat, DT))


def test_weight_one_is_pure_map():
    params = PedalControllerParams(map_weight=1.0, rate_limit_per_s=1e6)
    ctrl = PedalController(params, PedalMap(sloped_map()))
    probe = PedalMap(sloped_map())
    for a_d, v_hat, a_hat in inputs(2):
        cmd = ctrl.step(a_d, v_hat, a_hat + 5.0 * random.random(), DT)  # a_hat must not matter
        expected, region = probe.command(v_hat + a_d * DT, a_d)
        assert cmd.region == region and cmd.pedal == pytest.approx(expected)


def test_blend_is_the_weighted_sum():
    params = PedalControllerParams(map_weight=0.3, rate_limit_per_s=1e6)
    ctrl = PedalController(params, PedalMap(sloped_map()))
    cmd = ctrl.step(1.0, 10.0, 0.8, DT)
    assert cmd.pedal == pytest.approx(0.3 * cmd.p_map + 0.7 * cmd.p_pid)


def test_clamps_rate_limit_and_one_pedal_at_a_time():
    params = PedalControllerParams(map_weight=0.5, accel_max=0.35, brake_max=0.5,
                                   rate_limit_per_s=2.0)
    ctrl = PedalController(params, PedalMap(sloped_map(4.0)))
    rng = random.Random(3)
    prev = 0.0
    seen_limits = set()
    for k in range(3000):
        a_d = 2.0 if (k // 300) % 2 == 0 else -2.0  # alternate full acceleration / braking
        cmd = ctrl.step(a_d, 10.0, a_d * 0.5 + rng.gauss(0.0, 0.2), DT)
        assert -0.5 - 1e-12 <= cmd.pedal <= 0.35 + 1e-12
        assert abs(cmd.pedal - prev) <= 2.0 * DT + 1e-12
        assert cmd.accelerator == 0.0 or cmd.brake == 0.0
        assert cmd.pedal == cmd.accelerator - cmd.brake
        if prev * cmd.pedal < 0.0:
            pytest.fail("pedal swapped sides without releasing first")
        if cmd.flags & SATURATED:
            seen_limits.add(round(cmd.pedal, 6) if not cmd.flags & RATE_LIMITED else None)
        prev = cmd.pedal
    assert 0.35 in seen_limits and -0.5 in seen_limits


def test_region_decides_the_pedal():
    ctrl = PedalController(PedalControllerParams(map_weight=0.0, rate_limit_per_s=1e6),
                           PedalMap(sloped_map()))
    # Accelerator region but the PID wants to slow down (a_hat above a_d): coast, never brake.
    for _ in range(100):
        cmd = ctrl.step(0.5, 10.0, 2.0, DT)
        assert cmd.region == ACCELERATOR and cmd.pedal == 0.0
    assert ctrl.pid.integral >= -1e-12  # anti-windup: no negative integral built up while clamped
    cmd = ctrl.step(-1.5, 10.0, -1.0, DT)
    assert cmd.region == BRAKE and cmd.pedal <= 0.0


def test_bad_inputs_never_raise_and_fall_back_to_braking():
    params = PedalControllerParams()
    ctrl = PedalController(params, PedalMap(sloped_map()))
    for _ in range(100):
        ctrl.step(1.0, 10.0, 0.9, DT)
    cmd = ctrl.step(math.nan, 10.0, 0.0, DT)
    assert cmd.flags & BAD_COMMAND and cmd.region == BRAKE  # a_d -> fallback deceleration
    integral = ctrl.pid.integral
    cmd = ctrl.step(1.0, 10.0, math.nan, DT)
    assert cmd.flags & BAD_ACCEL and ctrl.pid.integral == integral  # PID frozen
    cmd = ctrl.step(1.0, 10.0, 1.0, math.nan)
    assert cmd.flags & BAD_DT
    assert ctrl.step(1e9, 10.0, 1.0, DT).flags & BAD_COMMAND  # implausible values are bad too
    assert ctrl.step(1.0, 10.0, -1e9, DT).flags & BAD_ACCEL
    assert ctrl.step(1.0, 1e9, 1.0, DT).flags & BAD_ESTIMATE
    prev = cmd.pedal
    for _ in range(200):
        cmd = ctrl.step(1.0, math.nan, 1.0, DT)
        assert cmd.flags & BAD_ESTIMATE and cmd.pedal <= prev  # releasing / braking only
        prev = cmd.pedal
    assert cmd.pedal == pytest.approx(-params.fallback_brake)
    for _ in range(200):
        cmd = ctrl.step(1.0, 10.0, 1.0, DT, estimate_valid=False)
    assert cmd.pedal == pytest.approx(-params.fallback_brake)
    ctrl.reset()  # re-engagement starts from released pedals and a clean PID
    assert ctrl.pid.integral == 0.0 and ctrl.pedal_map.selector.region == 0
    assert abs(ctrl.step(1.0, 10.0, 1.0, DT).pedal) <= params.rate_limit_per_s * DT


def test_standstill_hold():
    params = PedalControllerParams()
    ctrl = PedalController(params, PedalMap(sloped_map()))
    for _ in range(200):
        cmd = ctrl.step(0.0, 0.0, 0.0, DT)
    assert cmd.flags & STANDSTILL_HOLD and cmd.pedal <= -params.standstill_brake
    for _ in range(200):
        cmd = ctrl.step(1.0, 0.0, 0.0, DT)  # asked to drive off: hold released
    assert cmd.pedal > 0.0


any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(any_float, any_float, any_float, any_float, st.booleans()),
                min_size=1, max_size=40))
def test_garbage_inputs_keep_every_output_invariant(steps):
    params = PedalControllerParams(accel_max=0.8, brake_max=0.9, rate_limit_per_s=3.0)
    ctrl = PedalController(params, PedalMap(sloped_map()))
    prev = 0.0
    for a_d, v_hat, a_hat, dt, valid in steps:
        cmd = ctrl.step(a_d, v_hat, a_hat, dt, valid)
        used_dt = dt if (math.isfinite(dt) and dt > 0) else params.nominal_dt_s
        assert math.isfinite(cmd.pedal)
        assert -0.9 - 1e-12 <= cmd.pedal <= 0.8 + 1e-12
        assert abs(cmd.pedal - prev) <= params.rate_limit_per_s * used_dt + 1e-9
        assert cmd.accelerator == 0.0 or cmd.brake == 0.0
        assert not (prev > 0.0 > cmd.pedal or prev < 0.0 < cmd.pedal)
        prev = cmd.pedal
