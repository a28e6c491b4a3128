"""A critical process killed while the car accelerates at 8 m/s: braking starts within two low-level
cycles (simulated time, lock-step), the car gains next to no speed, and a killed bench plant
resumes the car where it was instead of teleporting it to the start at rest."""

import itertools
import os

import numpy as np
import pytest

from estop_timing import CRITICAL, kill_while_accelerating
from vilrt.config import load_runtime
from vilrt.shm.namespace import Namespace

LOWLEVEL_PERIOD_S = 1.0 / next(p.rate_hz for p in load_runtime("etc/vilrt.toml").enabled_processes()
                               if p.name == "lowlevel")
MAX_SPEED_GAIN_MPS = 0.08  # powertrain and pedal-motor lag once the accelerator is released
_counter = itertools.count()


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """process -> (run, timing) of one lock-step run per critical process, run on first use."""
    runs = {}

    def get(process):
        if process not in runs:
            ns = Namespace(f"te{os.getpid()}-{next(_counter)}")
            try:
                runs[process] = kill_while_accelerating(tmp_path_factory.mktemp(process), ns.name, process)
            finally:
                ns.remove_all()
        return runs[process]

    return get


@pytest.mark.parametrize("process", CRITICAL)
def test_a_killed_critical_process_brakes_within_two_lowlevel_cycles(killed, process):
    run, timing = killed(process)
    assert run.returncode == 1 and "critical process" in run.output, run.output  # restarted and e-stopped: unclean
    assert timing.v_kill_mps > 7.9  # the trigger saw >= 8 m/s in the record at the kill
    assert timing.latch_s <= LOWLEVEL_PERIOD_S + 1e-9, "the supervisor latches before the next turn"
    assert timing.brake_s <= 2 * LOWLEVEL_PERIOD_S + 1e-9, timing
    if process != "lowlevel":  # a killed low level is replaced by one that starts in ESTOP_STOP
        assert timing.lowlevel_s <= 2 * LOWLEVEL_PERIOD_S + 1e-9, timing
    assert timing.speed_gain_mps < MAX_SPEED_GAIN_MPS, timing


def test_a_restarted_bench_plant_resumes_from_its_last_truth(killed):
    run, timing = killed("plant")
    t = run.times("plant.truth")
    t0 = timing.t_kill_ns * 1e-9  # at t0 itself the killed plant and its successor may both have published
    before, after = t < t0, t > t0
    last, first = {}, {}
    for name in ("s_m", "x_m", "y_m", "v_mps", "heading_rad", "fuel_l"):
        series = run.series("plant.truth", name)
        last[name], first[name] = series[before][-1], series[after][0]
    step_m = last["v_mps"] * 0.03 + 0.05  # up to three 100 Hz ticks of driving
    assert abs(first["s_m"] - last["s_m"]) <= step_m and first["s_m"] > 20.0
    assert np.hypot(first["x_m"] - last["x_m"], first["y_m"] - last["y_m"]) <= step_m
    assert abs(first["v_mps"] - last["v_mps"]) < 0.1 and abs(first["heading_rad"] - last["heading_rad"]) < 0.01
    assert last["fuel_l"] <= first["fuel_l"] < last["fuel_l"] + 1e-4
    restarts = [r["restarts"] for r in run.topics["sup.plant"]]
    assert max(restarts) == 1


@pytest.mark.parametrize("bad", ["v_mps", "x_m", "fuel_l"])
def test_a_non_finite_last_truth_is_not_resumed_from(bad):
    """A corrupt last truth (NaN) must not become the restarted car's state: start at rest instead."""
    from vilrt.processes.plant import resumable
    from vilrt.msgs.topics import PLANT_TRUTH

    truth = np.zeros(1, dtype=PLANT_TRUTH.dtype)[0]
    truth["s_m"], truth["v_mps"] = 55.0, 8.0
    assert resumable(truth) and not resumable(None)
    truth[bad] = np.nan
    assert not resumable(truth)
