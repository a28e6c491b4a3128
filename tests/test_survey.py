"""`vilrt track survey`: centre line, speed zones and track directory from RTK fixes (issue 14),
on synthetic drives with the faults of a real one (noise, standing start, multipath jumps, RTK-float
episodes, NaN fixes), and the CLI on bad recordings."""

import tomllib

import numpy as np
import pytest

from instance_helpers import vilrt
from track_shapes import rounded_rectangle
from vilrt.survey.build import survey_track
from vilrt.survey.centreline import Fixes, SurveyError
from vilrt.survey.track_dir import NETWORK, SUMMARY, load_track, write_track_directory
from vilrt.ops.cli import main
from vilrt.track import Track, TrackParams


def drive(track: Track, laps: float, step_m: float = 1.5, seed: int = 1, reverse: bool = False) -> Fixes:
    """Fixes every `step_m` along the centre line with 2 cm noise per axis, from s = 20 m."""
    rng = np.random.default_rng(seed)
    s = 20.0 + np.arange(0.0, laps * track.lap_length_m, step_m)
    if reverse:
        s = s[::-1]
    xy = np.array([track.position(v)[:2] for v in s]) + rng.normal(0.0, 0.02, (s.size, 2))
    n = s.size
    return Fixes(xy[:, 0], xy[:, 1], np.full(n, 5.0), np.full(n, 0.03), np.full(n, 10.0))


def lateral_error(truth: Track, waypoints: np.ndarray) -> np.ndarray:
    return np.array([abs(truth.project(x, y)[1]) for x, y in waypoints[:, 1:3]])


def test_the_paper_stadium_comes_back_from_two_faulty_laps_with_its_7_mps_uturns():
    truth = Track.from_params(TrackParams())
    fixes = drive(truth, 2.2)
    fixes.speed_mps[:30] = 0.0  # standing start
    for i in (400, 1800, 3000):  # multipath jumps
        fixes.x_m[i] += 4.0
    fixes.fix_type[900:940] = 4  # an RTK-float episode
    fixes.y_m[1200:1205] = np.nan  # NaN fields
    fixes.std_m[1500:1510] = 0.5  # a receiver reporting a poor solution
    result = survey_track([fixes])
    s = result.summary
    assert s.laps == 2 and (s.rejected_slow, s.rejected_fix, s.rejected_nan, s.rejected_std) == (30, 40, 5, 10)
    assert s.rejected_jump >= 3 and s.rejected_outlier == 0
    assert s.lap_length_m == pytest.approx(truth.lap_length_m, rel=5e-4)
    err = lateral_error(truth, result.waypoints)
    assert err.mean() < 0.02 and err.max() < 0.06, (err.mean(), err.max())
    assert [v for _, _, v in s.zones] == [7.0, 7.0]  # the paper's v1_bar from a_lat = 1.47 m/s^2
    offset = truth.project(*result.waypoints[0, 1:3])[0]  # the true s of the surveyed s = 0
    for ta, tb in truth.uturns:  # a zone holds each U-turn, with at most 10 m more on each side
        early = [truth.distance_ahead((a + offset) % truth.lap_length_m, ta) for a, _, _ in s.zones]
        k = int(np.argmin(early))
        assert early[k] <= 10.0 and tb - ta <= s.zones[k][1] - s.zones[k][0] - early[k] <= tb - ta + 10.0
    assert np.allclose(np.diff(result.waypoints[:, 0]), 1.0, atol=1e-3)  # 1 m waypoints
    # s = 0 where the first straight begins (the end of a zone)
    assert np.all(result.waypoints[:1400, 4] == 22.3) and result.waypoints[-1, 4] == 7.0


def test_zones_cover_each_turn_and_a_clockwise_drive_gives_the_same_track(tmp_path):
    truth = rounded_rectangle(tmp_path / "true")
    ccw = survey_track([drive(truth, 2.1)]).summary
    cw = survey_track([drive(truth, 2.1, reverse=True, seed=2)]).summary
    for s in (ccw, cw):
        assert s.lap_length_m == pytest.approx(truth.lap_length_m, rel=5e-4)
        assert [v for _, _, v in s.zones] == [7.7] * 4  # sqrt(1.47 * 40)
    arcs = [b - a for a, b in truth.uturns]
    for a, b, _ in ccw.zones:  # each zone holds a whole corner and at most the smoothing more
        assert min(arcs) <= b - a <= max(arcs) + 20.0


def test_two_drives_are_averaged_and_a_drive_without_a_complete_lap_is_refused():
    truth = Track.from_params(TrackParams(straight_length_m=200.0, uturn_length_m=100.0))
    both = survey_track([drive(truth, 1.1, seed=3), drive(truth, 1.1, seed=4)]).summary
    assert both.laps == 2 and both.lap_length_m == pytest.approx(truth.lap_length_m, rel=5e-4)
    with pytest.raises(SurveyError, match="no complete lap"):
        survey_track([drive(truth, 0.8)])


def test_the_track_directory_is_what_the_stack_loads(tmp_path):
    truth = rounded_rectangle(tmp_path / "true")
    result = survey_track([drive(truth, 1.2)], ("drive.mcap",))
    loaded = write_track_directory(tmp_path / "tracks" / "rrect", result.waypoints, result.summary.to_toml())
    track = load_track("rrect", tmp_path)
    assert track.lap_length_m == pytest.approx(loaded.lap_length_m) == pytest.approx(result.summary.lap_length_m, abs=2e-3)
    np.testing.assert_allclose(track.xy_m, result.waypoints[:, 1:3], atol=1e-4)
    assert [track.speed_limit(0.5 * (a + b)) for a, b in track.uturns] == [7.7] * 4
    summary = tomllib.loads((tmp_path / "tracks" / "rrect" / SUMMARY).read_text())
    assert summary["laps"] == 1 and summary["recordings"] == ["drive.mcap"] and len(summary["zones"]) == 4
    net = (tmp_path / "tracks" / "rrect" / NETWORK).read_text()
    assert net.count("<edge ") == 8 and net.count('speed="7.70"') == 4


def test_each_zone_keeps_its_own_speed_limit():
    rows = [(s, s, 0.0, 0.0, 22.3) for s in range(40)]
    rows = [r if not 10 <= r[0] < 15 else r[:4] + (7.0,) for r in rows]
    rows = [r if not 25 <= r[0] < 30 else r[:4] + (12.0,) for r in rows]
    track = Track(np.array(rows, dtype=float), 40.0, ((10.0, 15.0), (25.0, 30.0)))
    assert [track.speed_limit(s) for s in (5.0, 12.0, 20.0, 27.0)] == [22.3, 7.0, 22.3, 12.0]


def test_bad_recordings_are_a_clear_error_and_write_nothing(tmp_path):
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    out = tmp_path / "out"
    empty, csv = tmp_path / "empty.mcap", tmp_path / "drive.csv"
    empty.write_bytes(b"")
    csv.write_text("t,x,y\n0,1,2\n")
    for path, why in ((tmp_path / "missing.mcap", "no such recording"), (garbage, "no sensors.rtk records"),
                      (empty, "is empty"), (csv, "is not an MCAP recording")):
        result = vilrt("track", "survey", str(path), "--out", str(out))
        assert result.returncode == 2 and why in result.stderr and "Traceback" not in result.stderr
        assert ("WARNING" in result.stderr and "read only up to the damage" in result.stderr) == (path == garbage)
    assert not out.exists()
    result = vilrt("track", "survey", "--out", str(out))
    assert result.returncode == 2 and not out.exists()


@pytest.mark.parametrize("option, value", [
    ("--smooth-m", "nan"), ("--smooth-m", "-3"), ("--top-speed", "0"), ("--top-speed", "inf"),
    ("--lat-accel", "0"), ("--lat-accel", "-1"), ("--min-fix", "9"), ("--min-fix", "4.5")])
def test_bad_numbers_are_a_usage_error_naming_the_option(option, value, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["track", "survey", str(tmp_path / "drive.mcap"), "--out", str(tmp_path / "out"), option, value])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and f"argument {option}: expected" in err.splitlines()[-1] and "Traceback" not in err


def test_fixes_all_below_the_fix_type_say_so_with_the_rejection_counts():
    truth = Track.from_params(TrackParams(straight_length_m=200.0, uturn_length_m=100.0))
    fixes = drive(truth, 1.2)
    fixes.fix_type[:] = 4  # RTK float throughout
    with pytest.raises(SurveyError, match=rf"no fix passed the filters \(min fix type 5.*'fix': {fixes.x_m.size}"):
        survey_track([fixes])


def test_start_on_a_track_that_is_not_there_is_a_config_error(tmp_path, ns):
    result = vilrt("start", "--fast", "--no-dashboard", "--namespace", ns.name, "--duration", "1",
                   "--run-dir", str(tmp_path / "runs"), "--track", "no-such-track")
    assert result.returncode == 2 and "experiment.track" in result.stderr and "no-such-track" in result.stderr
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())
