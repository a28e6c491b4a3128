"""INS / RTK sensor models: rates and noise as configured."""

import statistics

import pytest

from vilrt.plant.sensors import InsParams, RtkParams, SensorParams, SensorSuite


def _collect(suite, seconds, dt_ns=1_000_000):
    ins, rtk = [], []
    for k in range(round(seconds * 1e9 / dt_ns)):
        a, b = suite.poll(k * dt_ns, 10.0, 0.5, 1.0, 100.0, -50.0)
        if a:
            ins.append(a)
        if b:
            rtk.append(b)
    return ins, rtk


def test_rates_and_noise():
    params = SensorParams(InsParams(rate_hz=100.0, speed_noise_mps=0.05), RtkParams(rate_hz=10.0, position_noise_m=0.1))
    ins, rtk = _collect(SensorSuite(params, seed=3), 20.0)
    assert len(ins) == pytest.approx(2000, abs=1) and len(rtk) == pytest.approx(200, abs=1)
    assert statistics.pstdev(s.speed_mps for s in ins) == pytest.approx(0.05, rel=0.1)
    assert statistics.fmean(s.speed_mps for s in ins) == pytest.approx(10.0, abs=0.01)
    assert statistics.pstdev(s.x_m for s in rtk) == pytest.approx(0.1, rel=0.2)
    periods = {b.t_ns - a.t_ns for a, b in zip(rtk, rtk[1:])}
    assert periods == {100_000_000}


def test_zero_noise_reports_truth():
    params = SensorParams(
        InsParams(speed_noise_mps=0.0, accel_noise_mps2=0.0, heading_noise_rad=0.0), RtkParams(position_noise_m=0.0)
    )
    ins, rtk = _collect(SensorSuite(params), 0.1)
    assert ins[0][1:] == (10.0, 0.5, 1.0) and rtk[0][1:] == (100.0, -50.0)
