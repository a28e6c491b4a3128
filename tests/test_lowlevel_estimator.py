"""Kalman estimator: convergence with noisy sensors; NaN / stale / outlier handling."""

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vilrt.control.estimator import EstimatorParams, SpeedEstimator


def truth(t_s: float):
    """Speed profile with acceleration, cruise and braking phases."""
    if t_s < 10.0:
        return 5.0 * t_s + 0.5 * 1.5 * t_s**2, 5.0 + 1.5 * t_s, 1.5
    s10, v10 = 50.0 + 75.0, 20.0
    if t_s < 20.0:
        return s10 + v10 * (t_s - 10.0), v10, 0.0
    tb = t_s - 20.0
    return s10 + 200.0 + v10 * tb - 0.5 * 1.0 * tb**2, v10 - 1.0 * tb, -1.0


def run(est: SpeedEstimator, t_end_s: float, rng: random.Random, *, accel=True, speed=True,
        position=True, corrupt=None, jitter=True):
    """Feed the three sensors at 100 / 100 / 10 Hz with noise and timing jitter."""
    errors = []
    t = 0.0
    k = 0
    while t < t_end_s:
        t = k * 0.01 + (rng.uniform(-0.002, 0.002) if jitter else 0.0)
        s, v, a = truth(t)
        if accel:
            est.update_acceleration(t, a + rng.gauss(0.0, 0.15))
        if speed:
            z = v + rng.gauss(0.0, 0.05)
            est.update_speed(t + 0.001, corrupt(k, z) if corrupt else z)
        if position and k % 10 == 0:
            est.update_position(t + 0.002, s + rng.gauss(0.0, 0.03))
        out = est.estimate(t + 0.003)
        _, v3, a3 = truth(t + 0.003)
        errors.append((t, out, v3, a3))
        k += 1
    return errors


def test_converges_with_noisy_sensors_and_variable_dt():
    est = SpeedEstimator(EstimatorParams())
    errs = run(est, 30.0, random.Random(1))
    settled = [(o.v_mps - v, o.a_mps2 - a) for t, o, v, a in errs if 2.0 < t and abs(t - 10) > 1
               and abs(t - 20) > 1]
    rms_v = math.sqrt(sum(e[0] ** 2 for e in settled) / len(settled))
    rms_a = math.sqrt(sum(e[1] ** 2 for e in settled) / len(settled))
    assert rms_v < 0.03  # better than the 0.05 m/s INS speed noise
    assert rms_a < 0.12  # better than the 0.15 m/s^2 INS acceleration noise
    last = errs[-1][1]
    assert last.valid and not any(last.stale)
    assert 0.0 < last.var_v < 0.05**2 and 0.0 < last.var_a < 0.15**2


def test_nan_speed_is_rejected_and_counted_others_carry_on():
    est = SpeedEstimator(EstimatorParams())
    nan_every = 3
    errs = run(est, 12.0, random.Random(2),
               corrupt=lambda k, z: math.nan if k % nan_every == 0 else z)
    assert est.rejected["ins_speed"]["nan"] == pytest.approx(1200 / nan_every, abs=2)
    out = errs[-1][1]
    assert out.valid and math.isfinite(out.v_mps)
    assert abs(out.v_mps - errs[-1][2]) < 0.1


def test_stale_speed_sensor_flagged_position_and_accel_carry_on():
    est = SpeedEstimator(EstimatorParams())
    errs = run(est, 25.0, random.Random(3),
               corrupt=lambda k, z: z if k < 500 else math.nan)  # INS speed dies at t = 5 s
    t, out, v, a = errs[-1]
    assert out.stale == (False, True, False)
    assert out.valid  # RTK position still observes speed
    assert abs(out.v_mps - v) < 0.1
    # Before the dropout the flag was clear.
    early = [o for tt, o, _, _ in errs if tt < 4.9][-1]
    assert not early.stale[1]


def test_all_speed_sources_stale_invalidates_estimate():
    est = SpeedEstimator(EstimatorParams())
    run(est, 3.0, random.Random(4))
    out = est.estimate(3.0 + 1.0)  # nothing for 1 s
    assert out.stale == (True, True, True)
    assert not out.valid


def test_out_of_range_and_outliers_rejected_then_recovers_after_outage():
    est = SpeedEstimator(EstimatorParams())
    errs = run(est, 5.0, random.Random(5))
    t = errs[-1][0] + 0.01
    _, v, a = truth(t)
    assert not est.update_speed(t, 500.0)
    assert est.rejected["ins_speed"]["range"] == 1
    assert not est.update_speed(t, v + 5.0)  # plausible value but a 100-sigma jump
    assert est.rejected["ins_speed"]["gate"] == 1
    assert not est.update_acceleration(t - 1.0, a)  # out of order
    assert est.rejected["ins_accel"]["late"] == 1
    # After an outage the first sample skips the gate, so the sensor is not locked out.
    assert est.update_speed(t + 1.0, v + 5.0)


def test_position_wraps_at_lap_length():
    lap = 1000.0
    est = SpeedEstimator(EstimatorParams(wrap_length_m=lap))
    rng = random.Random(6)
    v = 20.0
    for k in range(0, 1000):  # 10 s at 20 m/s crosses the lap line near s = 1000 m
        t = k * 0.01
        est.update_acceleration(t, rng.gauss(0.0, 0.15))
        est.update_speed(t, v + rng.gauss(0.0, 0.05))
        if k % 10 == 0:
            est.update_position(t, (850.0 + v * t) % lap + rng.gauss(0.0, 0.03))
    out = est.estimate(t)
    assert abs(out.v_mps - v) < 0.05
    assert est.rejected["rtk_position"]["gate"] == 0
    assert out.s_m == pytest.approx((850.0 + v * t) % lap, abs=0.2)



@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(("a", "v", "s")),
                          st.floats(-1.0, 100.0),
                          st.floats(allow_nan=True, allow_infinity=True, width=64)),
                max_size=60))
def test_garbage_samples_never_break_the_filter(samples):
    est = SpeedEstimator(EstimatorParams())
    t = 0.0
    for k in range(200):  # a converged filter first
        t = k * 0.01
        est.update_acceleration(t, 0.5)
        est.update_speed(t, 10.0 + 0.5 * t)
        if k % 10 == 0:
            est.update_position(t, 10.0 * t + 0.25 * t * t)
    feed = {"a": est.update_acceleration, "v": est.update_speed, "s": est.update_position}
    for kind, dt, value in samples:
        feed[kind](t + dt, value)
    out = est.estimate(t + 101.0)
    assert all(math.isfinite(x) for x in (out.v_mps, out.a_mps2, out.var_v, out.var_a))
    assert out.var_v >= 0.0 and out.var_a >= 0.0


def test_a_slightly_late_rtk_fix_is_carried_forward_an_older_one_rejected():
    """The GNSS and INS drivers publish from separate processes: a fix may arrive after INS samples
    that are newer than it. Up to `position_max_lag_s` it is fused at the filter's time, moved along
    the estimated motion (as a twin filter given the moved fix at that time); the old code rejected
    every such fix as late."""
    late, twin = SpeedEstimator(EstimatorParams()), SpeedEstimator(EstimatorParams())
    errs = run(late, 5.0, random.Random(3))
    run(twin, 5.0, random.Random(3))
    t_filter = errs[-1][0] + 0.001  # the newest sample: the last INS speed
    lag, fix = 0.04, truth(errs[-1][0] + 0.001 - 0.04)[0] + 0.2  # 40 ms late, 0.2 m off the truth then
    state = twin.estimate(t_filter)
    assert late.update_position(t_filter - lag, fix)
    assert late.carried_forward == 1 and late.rejected["rtk_position"]["late"] == 0
    assert twin.update_position(t_filter, fix + state.v_mps * lag + 0.5 * state.a_mps2 * lag * lag)
    assert late.estimate(t_filter).s_m == pytest.approx(twin.estimate(t_filter).s_m, abs=1e-4)  # not moved: 0.025 m off
    assert not late.update_position(t_filter - 0.5, fix)  # beyond the lag bound: late
    assert late.rejected["rtk_position"]["late"] == 1


def test_the_scalar_update_is_filterpys_bit_for_bit():
    """The estimator's own scalar update against filterpy's KalmanFilter.update (the oracle) on
    the same prior: the same posterior state and covariance, to the last bit, for every sensor
    (configured and reported noise), over a long random drive."""
    import numpy as np
    from filterpy.kalman import KalmanFilter

    est = SpeedEstimator(EstimatorParams(gate_nis=1e12))
    rng = random.Random(7)
    t = 0.0
    updates = (est.update_acceleration, est.update_speed, est.update_position)
    for k in range(3000):
        t += rng.choice((0.01, 0.01, 0.0123, 0.1))
        sensor = rng.randrange(3)
        s, v, a = truth(t % 30.0)
        value = (a, v, s + 1000.0 * (t // 30.0))[sensor] + rng.gauss(0.0, 0.2)
        std = rng.choice((math.nan, 0.01, 0.5)) if sensor else math.nan
        est._predict_to(t)  # the prior the update starts from
        if sensor == 2 and not est._position_seen:
            est.update_position(t, value)  # the first fix sets the origin, no filter update
            continue
        ref = KalmanFilter(dim_x=3, dim_z=1)
        ref.x, ref.P = est._kf.x.copy(), est._kf.P.copy()
        configured = (est.params.ins_accel, est.params.ins_speed, est.params.rtk_position)[sensor].std
        r = std * std if std > configured else configured**2
        H = np.zeros((1, 3))
        H[0, (2, 1, 0)[sensor]] = 1.0
        assert (updates[sensor](t, value) if sensor == 0 else updates[sensor](t, value, std)), k
        ref.update(np.array([[value]]), R=np.array([[r]]), H=H)
        assert np.array_equal(est._kf.x, ref.x) and np.array_equal(est._kf.P, ref.P), (k, sensor)


def test_the_prediction_is_filterpys_bit_for_bit():
    """The estimator's own prediction against filterpy's KalmanFilter.predict (the oracle) from the
    same state, over a long random drive with the variable dt of the sensors' arrivals."""
    import numpy as np
    from filterpy.kalman import KalmanFilter

    est = SpeedEstimator(EstimatorParams(gate_nis=1e12))
    rng = random.Random(11)
    t = 0.0
    est.update_speed(t, 3.0)
    for k in range(3000):
        dt = rng.choice((0.01, 0.01, 0.0123, 0.1, 0.37))
        ref = KalmanFilter(dim_x=3, dim_z=1)
        ref.x, ref.P = est._kf.x.copy(), est._kf.P.copy()
        t += dt
        est._predict_to(t)
        ref.predict(F=est._F, Q=est._Q)   # the model est set up for this dt
        assert np.array_equal(est._kf.x, ref.x) and np.array_equal(est._kf.P, ref.P), k
        s, v, a = truth(t % 30.0)
        (est.update_acceleration(t, a + rng.gauss(0.0, 0.2)) if k % 2 else est.update_speed(t, v + rng.gauss(0.0, 0.2)))
