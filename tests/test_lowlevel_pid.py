"""PID: integral, conditional-integration anti-windup, derivative filter, bad input."""

import math
import random

import pytest

from vilrt.control.pid import PID, PIDParams


def test_integral_accumulates_and_clamps():
    pid = PID(PIDParams(kp=0.0, ki=2.0, kd=0.0, integrator_limit=0.3))
    for _ in range(5):
        pid.step(0.1, 0.1)
    assert pid.integral == pytest.approx(5 * 2.0 * 0.1 * 0.1)
    for _ in range(1000):
        pid.step(1.0, 0.1)
    assert pid.integral == pytest.approx(0.3)


def test_hold_integral_takes_back_only_the_last_step():
    pid = PID(PIDParams(kp=0.5, ki=1.0, kd=0.0, integrator_limit=10.0))
    pid.step(1.0, 0.1)
    held = pid.integral
    out = pid.step(1.0, 0.1)
    assert pid.hold_integral() == pytest.approx(out - 0.1)
    assert pid.integral == pytest.approx(held)
    assert pid.hold_integral() == pytest.approx(out - 0.1)  # idempotent until the next step
    pid.step(-1.0, 0.1)  # reversed error integrates normally
    assert pid.integral == pytest.approx(held - 0.1)


def test_hold_after_clamp_restores_exact_value():
    pid = PID(PIDParams(kp=0.0, ki=1.0, kd=0.0, integrator_limit=0.25))
    for _ in range(4):  # 0.1, 0.2, 0.25 (clamped), 0.25 (nothing added)
        pid.step(1.0, 0.1)
    assert pid.integral == pytest.approx(0.25)
    pid.hold_integral()
    assert pid.integral == pytest.approx(0.25)  # the clamped step added nothing


def test_windup_recovery_is_faster_with_anti_windup():
    """5 s with the output saturated at 0.2, then the error reverses."""

    def steps_to_recover(use_anti_windup: bool) -> int:
        pid = PID(PIDParams(kp=0.1, ki=1.0, kd=0.0, integrator_limit=5.0))
        for _ in range(500):
            if pid.step(1.0, 0.01) > 0.2 and use_anti_windup:
                pid.hold_integral()
        k = 0
        while pid.step(-0.5, 0.01) > 0.0 and k < 10000:
            k += 1
        return k

    assert steps_to_recover(True) < 0.2 * steps_to_recover(False)


def test_derivative_is_filtered():
    tau, dt = 0.05, 0.01
    pid = PID(PIDParams(kp=0.0, ki=0.0, kd=1.0, derivative_tau_s=tau))
    pid.step(0.0, dt)
    first = pid.step(1.0, dt)  # unit step: unfiltered would be 1/dt = 100
    assert first == pytest.approx(dt / (tau + dt) / dt)
    second = pid.step(1.0, dt)
    assert second == pytest.approx(first * tau / (tau + dt))  # first-order decay
    # Noise: the filtered derivative has a much smaller spread than the raw difference quotient.
    rng = random.Random(0)
    pid.reset()
    errs = [rng.gauss(0.0, 0.1) for _ in range(2000)]
    filt = [pid.step(e, dt) for e in errs]
    raw = [(b - a) / dt for a, b in zip(errs, errs[1:])]
    sd = lambda xs: math.sqrt(sum(x * x for x in xs) / len(xs))
    assert sd(filt[1:]) < 0.5 * sd(raw)


def test_bad_input_holds_output_and_state():
    pid = PID(PIDParams())
    out = pid.step(0.5, 0.01)
    integral = pid.integral
    assert pid.step(math.nan, 0.01) == out
    assert pid.step(0.5, 0.0) == out
    assert pid.step(0.5, math.inf) == out
    assert pid.integral == integral
