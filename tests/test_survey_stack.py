"""Issue 14's test of the track survey: the bench car drives a rounded rectangle with 40 m corners
(not the paper's stadium) with the GNSS emulator and drivers on, the drive is surveyed, and the SUMO
world runs on the surveyed track with the ego embedded: no collisions, no teleports, the lap length
within 0.5 %, the survey's lateral error against the true centre line reported. Lock-step."""

import re

import numpy as np
import pytest

from stack_helpers import run_stack
from track_shapes import etc_copy, rounded_rectangle
from vilrt.ops.cli import main as vilrt_main
from vilrt.track import Track

TRAFFIC = 8  # SUMO vehicles on the 431 m loop (the paper's 74 fill its 3.2 km one)


def sumo_counts(tmp_path, runs: str) -> tuple[int, int]:
    text = "".join(p.read_text() for p in (tmp_path / runs).glob("*/simserver.log"))
    found = re.findall(r"SUMO world: (\d+) collisions, (\d+) teleports", text)
    assert found, text[-2000:]
    return tuple(map(int, found[-1]))


@pytest.mark.timeout(600)  # two lock-step runs (80 s + 30 s simulated) on a loaded machine
def test_a_surveyed_rounded_rectangle_carries_the_sumo_world_and_the_ego(tmp_path, ns, capsys):
    config = etc_copy(tmp_path, TRAFFIC)
    truth = rounded_rectangle(config.parent / "tracks" / "rrect")
    drive = run_stack(tmp_path, ns.name, 80.0, 'experiment.scenario="microsim"', 'experiment.track="rrect"',
                      config=config, runs="drive")
    assert drive.returncode == 0 and drive.estops() == [], drive.output[-3000:]
    assert sumo_counts(tmp_path, "drive") == (0, 0)

    out = config.parent / "tracks" / "surveyed"
    assert vilrt_main(["track", "survey", *map(str, drive.recordings), "--out", str(out)]) == 0
    surveyed = Track.from_csv(out / "waypoints.csv")
    lap_error = surveyed.lap_length_m / truth.lap_length_m - 1.0
    lateral = np.array([abs(truth.project(x, y)[1]) for x, y in surveyed.xy_m])
    with capsys.disabled():
        print(f"\nsurvey of the {truth.lap_length_m:.2f} m rounded rectangle: lap {surveyed.lap_length_m:.2f} m "
              f"({100 * lap_error:+.3f} %), lateral error vs the true centre line mean {lateral.mean():.3f} m, "
              f"p95 {np.percentile(lateral, 95):.3f} m, max {lateral.max():.3f} m")
    assert abs(lap_error) < 0.005 and lateral.max() < 0.3
    assert [surveyed.speed_limit(0.5 * (a + b)) for a, b in surveyed.uturns] == [7.7] * 4

    embedded = run_stack(tmp_path, ns.name, 30.0, 'experiment.scenario="microsim"', f'experiment.track="{out}"',
                         config=config, runs="embedded")
    assert embedded.returncode == 0 and embedded.estops() == [], embedded.output[-3000:]
    assert sumo_counts(tmp_path, "embedded") == (0, 0)
    led = embedded.series("sim.surroundings", "has_leader") == 1
    assert led.mean() > 0.9 and np.min(embedded.series("sim.surroundings", "gap_m")[led]) > 2.0  # behind its PV
    x, y = embedded.series("plant.truth", "x_m"), embedded.series("plant.truth", "y_m")
    off_road = max(abs(truth.project(a, b)[1]) for a, b in zip(x, y))
    driven = np.trapezoid(embedded.series("plant.truth", "v_mps"), embedded.times("plant.truth"))
    assert driven > 120.0 and off_road < 0.5  # through corners, on the true road
