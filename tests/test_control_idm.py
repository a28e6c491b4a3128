"""IDM baseline and the IDM target generator."""

import math

import numpy as np
import pytest

from vilrt.control.following_params import ControllersConfig, IdmParams, TargetGeneratorParams
from vilrt.control.idm import IdmController, IdmTargetGenerator, idm_accel, idm_desired_gap_m
from vilrt.control.interface import SpeedLimitAhead

from control_closed_loop import DT_S, constant_speed_pv, run


@pytest.mark.parametrize("v_pv", [5.0, 12.0, 20.0])
def test_idm_equilibrium_gap_is_s0_plus_Tv(v_pv):
    cfg = ControllersConfig()
    p = cfg.idm
    v_limit = 100.0                        # v << v0: the free-road term nearly vanishes
    tr = run(IdmController(cfg, dt_s=DT_S), 200.0, v0_mps=v_pv, pv=constant_speed_pv(30.0, v_pv),
             limits=lambda s: SpeedLimitAhead(v_limit))
    gap, v = tr.arr("gap")[-50:], tr.arr("v")[-50:]
    assert np.ptp(gap) < 1e-3 and np.allclose(v, v_pv, atol=1e-3)     # it is a steady state
    exact = idm_desired_gap_m(p, v_pv, 0.0) / math.sqrt(1.0 - (v_pv / v_limit) ** p.delta)
    assert gap[-1] == pytest.approx(exact, rel=1e-3)
    assert gap[-1] == pytest.approx(p.s0_m + p.headway_s * v_pv, rel=2e-3)


def test_idm_free_road_and_closing():
    p = IdmParams()
    assert idm_accel(p, 0.0, 22.3) == pytest.approx(p.a0_mps2)
    assert idm_accel(p, 22.3, 22.3) == pytest.approx(0.0)
    # closing in brakes harder than following at equal speed
    assert idm_accel(p, 20.0, 30.0, 25.0, 5.0) < idm_accel(p, 20.0, 30.0, 25.0, 0.0) < 0.0


def test_target_generator_reaches_profile_speeds_bounded():
    gen = IdmTargetGenerator(TargetGeneratorParams(), 0.0)
    accs = []
    for v0 in [10.0] * 300 + [3.0] * 300 + [0.0] * 300:
        a, v = gen.step(v0, 0.05)
        accs.append(a)
        assert v >= 0.0
    assert max(accs) <= 2.0 and min(accs) >= -2.0
    assert gen.v_mps < 0.2
    gen.reset(0.0)
    for _ in range(400):
        gen.step(10.0, 0.05)
    assert gen.v_mps == pytest.approx(10.0, abs=0.3)
    a, v = gen.step(math.nan, 0.05)                       # bad profile sample: hold speed
    assert a == 0.0 and v == pytest.approx(gen.v_mps)


def test_target_generator_driven_by_measured_speed():
    p = TargetGeneratorParams()
    gen = IdmTargetGenerator(p, 0.0)
    a, v = gen.step(14.0, 0.01, v_measured_mps=7.0)   # paper: a_d from the measured v
    assert a == pytest.approx(p.a0_mps2 * (1.0 - 0.5**p.delta))
    assert v == pytest.approx(7.0 + a * 0.01) and gen.v_mps == v
    a, _ = gen.step(6.0, 0.01, v_measured_mps=12.0)   # above v_0: bounded braking
    assert a == pytest.approx(-p.a0_mps2 * (1.0 - 0.5**p.delta))
    a, v = gen.step(6.0, 0.01, v_measured_mps=6.0)    # at v_0 the target rests on the measurement
    assert a == 0.0 and v == 6.0
    before = gen.v_mps
    a, v = gen.step(10.0, 0.01, v_measured_mps=math.nan)  # bad sample: own speed for this step
    assert a > 0.0 and v == pytest.approx(before + a * 0.01)
