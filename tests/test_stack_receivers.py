"""The bench stack runs the real GNSS / INS drivers on the plant's pty pairs (default), or the
plant publishes sensors.* itself when the drivers are disabled; lock-step stays deterministic."""

import numpy as np

from stack_helpers import run_stack
from vilrt.config import DEFAULT_CONFIG
from vilrt.drivers.gnss.epoch import FixType

SENSOR_FIELDS = {"sensors.rtk": ("t_ns", "x_m", "y_m", "fix_time_s", "std_e_m"),
                 "sensors.ins": ("t_ns", "speed_mps", "accel_mps2", "heading_rad", "fix_time_s")}


def without_drivers(tmp_path):
    text = DEFAULT_CONFIG.read_text().replace('etc_dir = "."', f'etc_dir = "{DEFAULT_CONFIG.parent}"')
    text += "".join(f"\n[process.{driver}]\nenabled = false\n" for driver in ("gnss", "ins"))
    path = tmp_path / "no_drivers.toml"
    path.write_text(text)
    return path


def test_the_drivers_feed_the_stack_and_two_lockstep_runs_are_identical(tmp_path, ns):
    a = run_stack(tmp_path, ns.name, 14.0, runs="a")
    b = run_stack(tmp_path, ns.name, 14.0, runs="b")
    assert a.returncode == 0 and b.returncode == 0, a.output + b.output
    status = a.topics["bench.receivers"][-1]
    assert status["gnss_bytes"] > 10_000 and status["ins_bytes"] > 50_000  # NMEA / UBX went through the ptys
    # 10 Hz / 100 Hz from t = 0; the epoch of t = 0 was written before the drivers opened the ports
    assert len(a.topics["sensors.rtk"]) == 140 and len(a.topics["sensors.ins"]) == 1400
    for topic, names in SENSOR_FIELDS.items():
        for name in names:
            np.testing.assert_array_equal(a.series(topic, name), b.series(topic, name), err_msg=f"{topic}.{name}")
    np.testing.assert_array_equal(a.series("ego.state", "v_mps"), b.series("ego.state", "v_mps"))
    assert set(a.series("sensors.rtk", "fix_type")) == {FixType.RTK_FIXED}
    truth = {r["t_ns"]: r for r in a.topics["plant.truth"]}
    err = [np.hypot(r["x_m"] - truth[r["t_ns"]]["x_m"], r["y_m"] - truth[r["t_ns"]]["y_m"]) for r in a.topics["sensors.rtk"]]
    assert np.mean(err) < 0.06  # the plant's 2 cm noise per axis, through NMEA and the geodesy
    assert a.estops() == [] and a.series("plant.truth", "v_mps")[-1] > 1.0


def test_with_the_drivers_disabled_the_plant_publishes_the_sensors(tmp_path, ns):
    run = run_stack(tmp_path, ns.name, 14.0, config=without_drivers(tmp_path))
    assert run.returncode == 0, run.output
    assert "bench.receivers" not in run.topics or run.topics["bench.receivers"] == []
    assert len(run.topics["sensors.rtk"]) == 141 and not list((tmp_path / "runs").glob("*/gnss.pty"))
    assert set(run.series("sensors.rtk", "fix_type")) == {FixType.RTK_FIXED}
    assert run.estops() == [] and run.series("plant.truth", "v_mps")[-1] > 1.0
