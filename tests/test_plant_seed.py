"""`experiment.plant_seed` seeds the simulated car's random draws (sensor noise, MAF scatter): a
drive cycle has no random traffic, so this is the key that makes a campaign's seeds repetitions of
it. The default (0) is the seed the plant always had, so every recorded run stays as it was."""

import numpy as np

from stack_helpers import run_stack
from vilrt.config import load_runtime


def test_the_default_plant_seed_is_the_one_the_plant_always_had():
    assert load_runtime().experiment.plant_seed == 0


def test_another_plant_seed_draws_other_sensor_noise_and_the_same_seed_the_same(tmp_path, ns):
    fused = "clock.lockstep_processes=fused"
    runs = [run_stack(tmp_path / name, ns.name, 3.0, fused, f"experiment.plant_seed={seed}")
            for name, seed in (("a", 0), ("b", 5), ("c", 5))]
    assert all(r.returncode == 0 for r in runs), [r.output[-2000:] for r in runs]
    speeds = [r.series("sensors.ins", "speed_mps") for r in runs]
    assert all(s.size > 200 for s in speeds)
    n = min(s.size for s in speeds)
    assert not np.array_equal(speeds[0][:n], speeds[1][:n])   # other noise
    assert np.array_equal(speeds[1][:n], speeds[2][:n])       # lock-step: the same seed, the same draws
