"""Polynomial pedal surfaces, order selection by fit error, regions and hysteresis."""

import numpy as np
import pytest

from vilrt.control.calibration import fit_surface
from vilrt.control.pedal_map import (ACCELERATOR, BRAKE, LOW_SPEED, PedalMap, PedalMapParams,
                                     PolySurface, PolySurfaceParams, RegionSelector)


def sample_grid(rng, n=3000):
    v = rng.uniform(0.0, 20.0, n)
    a = rng.uniform(-2.0, 2.0, n)
    groups = rng.integers(0, 12, n)
    return v, a, groups


def test_fit_recovers_surface_and_picks_order_by_held_out_error():
    rng = np.random.default_rng(0)
    v, a, groups = sample_grid(rng)
    truth = 0.2 + 0.01 * v - 0.004 * v * a + 0.03 * a**2 + 0.0008 * v**2 * a**2
    target = truth + rng.normal(0.0, 0.01, v.size)
    params, report = fit_surface("test", v, a, target, groups, max_order=5, folds=5)
    surf = PolySurface(params)
    pred = np.array([surf(vi, ai) for vi, ai in zip(v, a)])
    assert np.sqrt(np.mean((pred - truth) ** 2)) < 0.004  # better than the noise
    assert report.order_v >= 2 and report.order_a >= 2  # the v^2 a^2 term is needed
    assert report.order_v + report.order_a < 10  # the noise did not buy the largest model
    assert report.cv_rmse == pytest.approx(0.01, rel=0.25)
    assert params.fit_rmse == pytest.approx(report.rmse)


def test_underfit_order_is_rejected():
    rng = np.random.default_rng(1)
    v, a, groups = sample_grid(rng)
    target = 0.001 * (v - 10.0) ** 3 + 0.1 * a + rng.normal(0.0, 0.005, v.size)
    _, report = fit_surface("cubic", v, a, target, groups, max_order=5, folds=5)
    assert report.order_v >= 3


def test_surface_clamps_inputs_to_calibrated_range():
    p = PolySurfaceParams(order_v=1, order_a=1, v_min_mps=0.0, v_max_mps=10.0, a_min_mps2=-1.0,
                          a_max_mps2=1.0, coefficients=(0.5, 0.2, 0.1, 0.0))
    s = PolySurface(p)
    # P = 0.5 + 0.2 an + 0.1 vn (vn, an in [-1, 1])
    assert s(5.0, 0.0) == pytest.approx(0.5)
    assert s(10.0, 1.0) == pytest.approx(0.8)
    assert s(100.0, 50.0) == pytest.approx(0.8)  # clamped, no extrapolation
    with pytest.raises(ValueError):
        PolySurface(PolySurfaceParams(order_v=1, order_a=1, coefficients=(1.0,)))


def linear_coast_map(v_idle=2.0, h_v=0.3, h_a=0.1) -> PedalMapParams:
    """Coast line a_coast(v) = -0.02 v (m/s^2) over 0..30 m/s; constant maps 0.3 / 0.4 / 0.2."""
    coast = PolySurfaceParams(order_v=1, order_a=0, v_min_mps=0.0, v_max_mps=30.0,
                              coefficients=(-0.3, -0.3))  # -0.3 - 0.3 vn = -0.02 v
    const = lambda c: PolySurfaceParams(coefficients=(c,))
    return PedalMapParams(vehicle="test", v_idle_mps=v_idle, hysteresis_v_mps=h_v,
                          hysteresis_a_mps2=h_a, coast=coast, accelerator=const(0.3),
                          brake=const(0.4), low_speed=const(0.2))


def test_each_region_and_signed_pedal():
    m = PedalMap(linear_coast_map())
    assert m.selector.coast_accel(10.0) == pytest.approx(-0.2)
    assert m.command(10.0, 0.5) == (pytest.approx(0.3), ACCELERATOR)
    m.selector.reset()
    assert m.command(10.0, -1.0) == (pytest.approx(-0.4), BRAKE)
    m.selector.reset()
    assert m.command(1.0, -1.0) == (pytest.approx(-0.2), LOW_SPEED)
    m.selector.reset()
    assert m.command(1.0, 0.1) == (pytest.approx(0.3), ACCELERATOR)


def test_coast_line_hysteresis_prevents_chatter():
    sel = RegionSelector(linear_coast_map(h_a=0.1))
    coast = sel.coast_accel(10.0)
    assert sel.update(10.0, coast + 0.01) == ACCELERATOR
    for k in range(200):  # noise of +-0.08 around the coast line: inside the band
        assert sel.update(10.0, coast + (0.08 if k % 2 else -0.08)) == ACCELERATOR
    assert sel.switches == 0
    assert sel.update(10.0, coast - 0.11) == BRAKE
    for k in range(200):
        assert sel.update(10.0, coast + (0.08 if k % 2 else -0.08)) == BRAKE
    assert sel.update(10.0, coast + 0.11) == ACCELERATOR
    assert sel.switches == 2


def test_idle_speed_hysteresis_between_brake_and_low_speed():
    sel = RegionSelector(linear_coast_map(v_idle=2.0, h_v=0.3))
    assert sel.update(2.1, -1.0) == BRAKE
    for v in (1.9, 1.75, 2.2, 1.8):  # within 0.3 m/s below idle: stays on the brake map
        assert sel.update(v, -1.0) == BRAKE
    assert sel.update(1.65, -1.0) == LOW_SPEED
    for v in (2.0, 2.25, 1.9):
        assert sel.update(v, -1.0) == LOW_SPEED
    assert sel.update(2.35, -1.0) == BRAKE
    assert sel.switches == 2


def test_zero_hysteresis_follows_raw_boundary():
    sel = RegionSelector(linear_coast_map(h_a=0.0, h_v=0.0))
    coast = sel.coast_accel(10.0)
    regions = [sel.update(10.0, coast + (0.01 if k % 2 else -0.01)) for k in range(10)]
    assert regions == [BRAKE, ACCELERATOR] * 5
