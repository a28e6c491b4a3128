"""`vilrt report`: the paper's metrics on synthetic recordings with hand-computed answers, truncated
and incomplete recordings, PNG plots, and the CLI's output and exit codes."""

import json

import numpy as np
import pytest
from matplotlib.image import imread

from instance_helpers import vilrt
from record_samples import random_records
from vilrt.analysis.recording import RecordingWriter, read_indexed_messages, read_summary_index
from vilrt.analysis.report import RecordingError, load_run, metrics, plot, render_table
from vilrt.msgs import topics as T
from vilrt.ops.cli import main

DT_NS = 100_000_000  # 10 Hz synthetic samples
SPECS = {s.name: s for s in (T.EGO, T.SURROUNDINGS, T.PLAN, T.ENERGY, T.ESTOP, T.PLANT_TRUTH, T.OBD, T.SIM_SERVER)}


def records(topic: str, n: int, **fields) -> np.ndarray:
    """`n` records of `topic` at 10 Hz from t = 0; `fields` are scalars or length-n arrays."""
    rec = np.zeros(n, SPECS[topic].dtype)
    rec["t_ns"] = np.arange(n) * DT_NS
    for name, value in fields.items():
        rec[name] = value
    return rec


def write(path, data: dict[str, np.ndarray], config: str = "", flush_after: dict | None = None):
    """A recording of `data` (topic -> records), config embedded if given, closed cleanly."""
    config_path = None
    if config:
        config_path = path.with_suffix(".toml")
        config_path.write_text(config)
    writer = RecordingWriter(path, list(SPECS.values()), str(config_path) if config_path else None, {"clock": "lockstep"})
    for topic, recs in data.items():
        writer.write(topic, recs)
    writer.close({"messages": str(writer.messages)})
    return path


def following(n: int, v=10.0, gap=25.0, **extra) -> dict[str, np.ndarray]:
    return {"ego.state": records("ego.state", n, v_mps=v, valid=1),
            "sim.surroundings": records("sim.surroundings", n, gap_m=gap, has_leader=1, fresh=1, pv_v_mps=v), **extra}


def test_constant_following_gives_the_hand_computed_headway_gap_and_distance(tmp_path):
    m = metrics(load_run(write(tmp_path / "r.mcap", following(1000))))
    w = m.run
    assert w.avg_headway_s == pytest.approx(2.5)  # T = 25 m / 10 m/s
    assert w.mean_gap_m == pytest.approx(25.0) and w.max_gap_m == pytest.approx(25.0)
    assert w.travel_time_s == pytest.approx(99.9)  # first to last moving sample
    assert w.distance_m == pytest.approx(999.0) and w.avg_speed_mps == pytest.approx(10.0)
    assert (w.headway_samples, w.headway_discarded) == (1000, 0)
    assert m.gap_source == "sim.surroundings" and m.speed_source == "ego.state" and m.complete


def test_samples_below_0_1_mps_are_discarded_from_headway_but_not_from_gaps(tmp_path):
    v = np.full(1000, 10.0)
    gap = np.full(1000, 25.0)
    v[400:500], gap[400:500] = 0.05, 3.0  # a stop in the middle of the drive
    gap[100:200] = 50.0  # 5 s headway while moving
    m = metrics(load_run(write(tmp_path / "r.mcap", following(1000, v, gap))))
    assert (m.run.headway_samples, m.run.headway_discarded) == (900, 100)
    assert m.run.avg_headway_s == pytest.approx((800 * 2.5 + 100 * 5.0) / 900)
    assert m.run.mean_gap_m == pytest.approx((800 * 25 + 100 * 50 + 100 * 3) / 1000)
    assert m.run.max_gap_m == pytest.approx(50.0)


def test_idle_before_and_after_the_drive_is_not_scored(tmp_path):
    v = np.full(1000, 10.0)
    v[:100], v[900:] = 0.0, 0.0  # 10 s standing at the start and at the end
    fuel = np.arange(1000) * 0.001
    m = metrics(load_run(write(tmp_path / "r.mcap", following(1000, v, energy=records("energy", 1000, fuel_l=fuel, samples=np.arange(1000))),
                               config='[experiment]\nvehicle = "icev"\n')))
    assert m.run.start_s == pytest.approx(10.0) and m.run.end_s == pytest.approx(89.9)
    assert m.run.travel_time_s == pytest.approx(79.9)
    assert m.run.net_fuel_l == pytest.approx(0.799)  # 799 increments of 1 mL inside the window
    assert m.run.distance_m == pytest.approx(799.0)
    assert m.run.fuel_l_per_100km == pytest.approx(0.799 / 799.0 * 100_000)


def test_net_fuel_survives_an_obdlogger_restart_and_is_compared_with_the_truth(tmp_path):
    n = 1000
    fuel = np.arange(n) * 0.001
    fuel[600:] = np.arange(n - 600) * 0.001  # the restarted integrator counts from 0 again
    samples = np.arange(n)
    samples[600:] = np.arange(n - 600)
    truth = np.arange(n) * 0.0011  # the estimate is 1/1.1 of the true fuel
    data = following(n, energy=records("energy", n, fuel_l=fuel, samples=samples),
                     **{"plant.truth": records("plant.truth", n, fuel_l=truth, v_mps=10.0)})
    m = metrics(load_run(write(tmp_path / "r.mcap", data, config='[experiment]\nvehicle = "icev"\n')))
    assert m.vehicle == "icev" and m.run.net_energy_kwh is None
    assert m.run.net_fuel_l == pytest.approx(0.998)  # 999 increments minus the one lost in the restart
    assert m.truth.quantity == "fuel_l" and m.truth.truth == pytest.approx(0.999 * 1.1)
    assert m.truth.error == pytest.approx(0.998 - 1.0989)
    assert m.truth.error_pct == pytest.approx(100 * (0.998 - 1.0989) / 1.0989)


def test_ev_reports_net_battery_energy_and_regen(tmp_path):
    n = 1000
    out = np.arange(n) * 0.002
    regen = -np.arange(n) * 0.0005
    energy = records("energy", n, battery_kwh=out + regen, battery_out_kwh=out, regen_kwh=regen, power_kw=5.0,
                     samples=np.arange(n))
    m = metrics(load_run(write(tmp_path / "r.mcap", following(n, energy=energy))))  # no config: inferred
    assert m.vehicle == "ev" and m.run.net_fuel_l is None
    assert m.run.net_energy_kwh == pytest.approx(999 * 0.0015)
    assert m.run.battery_out_kwh == pytest.approx(999 * 0.002) and m.run.regen_kwh == pytest.approx(-999 * 0.0005)
    assert m.run.energy_kwh_per_km == pytest.approx(999 * 0.0015 / 0.999)


def test_estop_latches_and_latched_time(tmp_path):
    n = 1000
    latched = np.zeros(n, dtype=np.uint8)
    latched[300:350] = 1  # 5 s, reset, then latched again until the end
    latched[800:] = 1
    count = np.zeros(n)
    count[300:], count[800:] = 1, 2
    latched_t = np.zeros(n, dtype=np.int64)
    latched_t[300:], latched_t[800:] = 300 * DT_NS, 800 * DT_NS
    reason = np.where(np.arange(n) >= 800, b"stale plan", b"operator e-stop")
    estop = records("estop", n, latched=latched, latch_count=count, latched_t_ns=latched_t, reason=reason, source=b"cli")
    m = metrics(load_run(write(tmp_path / "r.mcap", following(n, estop=estop))))
    assert m.estop_latches == 2
    assert m.estop_latched_s == pytest.approx(5.0 + 19.9)  # sample-and-hold up to the last message
    assert [(e.t_s, e.reason) for e in m.estop_events] == [(pytest.approx(30.0), "operator e-stop"),
                                                           (pytest.approx(80.0), "stale plan")]


def test_laps_from_the_embedded_track_config(tmp_path):
    config = "[track]\nstraight_length_m = 200.0\nuturn_length_m = 50.0\n"  # lap 2 (200 + 50) = 500 m
    m = metrics(load_run(write(tmp_path / "r.mcap", following(1200), config=config)))
    assert m.lap_length_m == 500.0
    assert [lap.complete for lap in m.laps] == [True, True, False]
    assert [lap.distance_m for lap in m.laps] == pytest.approx([500.0, 500.0, 199.0])
    assert [lap.travel_time_s for lap in m.laps] == pytest.approx([50.0, 50.0, 19.9])
    assert all(lap.avg_headway_s == pytest.approx(2.5) for lap in m.laps)
    assert metrics(load_run(tmp_path / "r.mcap"), lap_length_m=1000.0).laps[0].distance_m == pytest.approx(1000.0)


def test_stale_link_no_leader_and_nan_gaps_are_not_scored(tmp_path):
    n = 100
    gap = np.full(n, 20.0)
    gap[10:20] = np.nan  # written as JSON null
    has_leader = np.ones(n, dtype=np.uint8)
    has_leader[20:30] = 0
    fresh = np.ones(n, dtype=np.uint8)
    fresh[30:40] = 0
    gap[20:40] = 500.0  # would dominate if it were counted
    v = np.full(n, 10.0)
    v[50:55] = np.nan  # a bad estimate: skipped, the speed is interpolated across it
    data = {"ego.state": records("ego.state", n, v_mps=v, valid=1),
            "sim.surroundings": records("sim.surroundings", n, gap_m=gap, has_leader=has_leader, fresh=fresh)}
    m = metrics(load_run(write(tmp_path / "r.mcap", data)))
    assert m.run.headway_samples == 70 and m.run.max_gap_m == pytest.approx(20.0)
    assert m.run.avg_headway_s == pytest.approx(2.0) and m.run.distance_m == pytest.approx(99.0)


def test_missing_topics_still_report_the_rest_and_say_what_is_missing(tmp_path):
    path = write(tmp_path / "r.mcap", {"ego.state": records("ego.state", 500, v_mps=10.0, valid=1)})
    m = metrics(load_run(path))
    assert m.run.travel_time_s == pytest.approx(49.9) and m.run.distance_m == pytest.approx(499.0)
    assert m.run.avg_headway_s is None and m.run.mean_gap_m is None and m.run.net_fuel_l is None
    assert m.estop_latches is None and m.truth is None
    text = " ".join(m.missing)
    assert "sim.surroundings" in text and "energy" in text and "estop" in text
    assert json.loads(json.dumps(m.to_dict()))["run"]["avg_headway_s"] is None
    assert [p.name for p in plot(load_run(path), tmp_path / "plots")] == ["r-speed.png"]


def test_a_recording_cut_short_reports_up_to_the_damage(tmp_path):
    path = tmp_path / "r.mcap"
    writer = RecordingWriter(path, list(SPECS.values()), None, {})
    first = following(600)
    for topic, recs in first.items():
        writer.write(topic, recs)
    writer.flush()
    flushed = path.stat().st_size
    for topic, recs in following(1200).items():
        writer.write(topic, recs[600:])
    writer.close()
    data = path.read_bytes()
    path.write_bytes(data[: flushed + 200])  # a crash in the middle of the second chunk
    run = load_run(path)
    assert not run.complete
    assert len(run.topics["ego.state"]["t_s"]) == 600  # everything flushed before the crash, nothing after
    m = metrics(run)
    assert m.run.avg_headway_s == pytest.approx(2.5) and m.run.travel_time_s == pytest.approx(59.9)
    assert "INCOMPLETE" in _rendered(m)


def test_plots_are_readable_pngs(tmp_path):
    energy = records("energy", 600, fuel_l=np.arange(600) * 1e-3, fuel_rate_lph=3.6, samples=np.arange(600))
    run = load_run(write(tmp_path / "r.mcap", following(600, energy=energy), config='[experiment]\nvehicle = "icev"\n'))
    for x_axis in ("time", "position"):
        paths = plot(run, tmp_path / x_axis, x_axis=x_axis)
        assert [p.name for p in paths] == ["r-speed.png", "r-gap.png", "r-energy_rate.png"]
        for p in paths:
            image = imread(p)
            assert image.ndim == 3 and image.shape[0] >= 300 and image.shape[1] >= 900
            assert image[..., :3].std() > 0.01  # not a blank canvas


def _rendered(m) -> str:
    from rich.console import Console

    console = Console(width=160, record=True, file=open("/dev/null", "w"))
    console.print(render_table(m))
    return console.export_text()


def test_table_has_the_paper_rows(tmp_path):
    m = metrics(load_run(write(tmp_path / "r.mcap", following(1000), config="[track]\nlap_length_m = 400.0\n")))
    text = _rendered(m)
    for row in ("Travel Time", "1' 40\"", "Avg. Headway [s]", "2.50", "Mean Gap [m]", "Max. Gap [m]", "Net Fuel [L]",
                "lap 1", "lap 3 (part)", "missing: energy"):
        assert row in text, row


# --- CLI --------------------------------------------------------------------------------------


def test_cli_prints_the_table_and_writes_plots_next_to_the_recording(tmp_path, capsys):
    path = write(tmp_path / "run.mcap", following(300))
    assert main(["report", str(path)]) == 0
    out = capsys.readouterr().out
    assert "Avg. Headway [s]" in out and "2.50" in out and "missing: energy" in out
    assert (tmp_path / "run-speed.png").stat().st_size > 0 and (tmp_path / "run-gap.png").exists()


def test_cli_json_and_out_dir(tmp_path, capsys):
    path = write(tmp_path / "run.mcap", following(300))
    assert main(["report", str(path), "--json", "--out", str(tmp_path / "plots")]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["run"]["avg_headway_s"] == pytest.approx(2.5) and doc["run"]["mean_gap_m"] == pytest.approx(25.0)
    assert sorted(doc["plots"]) == sorted(str(tmp_path / "plots" / f"run-{n}.png") for n in ("speed", "gap"))
    assert not (tmp_path / "run-speed.png").exists()


def test_cli_an_out_dir_that_cannot_be_written_exits_2_before_the_metrics(tmp_path, capsys):
    path = write(tmp_path / "run.mcap", following(300))
    assert main(["report", str(path), "--out", "/proc/nope"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1
    assert err.startswith("vilrt: report: cannot write /proc/nope: no file can be created in /proc")


@pytest.mark.parametrize("content, message", [
    (None, "no such recording"),
    (b"", "is empty"),
    (b"timestamp,speed\n0,1\n", "not an MCAP recording"),
])
def test_cli_bad_files_are_clear_errors_with_exit_2(tmp_path, capsys, content, message):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    assert main(["report", str(path)]) == 2
    assert message in capsys.readouterr().err


def test_cli_directory_instead_of_a_file(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_a_recording_without_messages_is_an_error(tmp_path, capsys):
    path = write(tmp_path / "r.mcap", {})
    with pytest.raises(RecordingError, match="holds no messages"):
        load_run(path)
    assert main(["report", str(path)]) == 2


def test_vilrt_report_command_exit_status(tmp_path):
    result = vilrt("report", str(tmp_path / "nothing.mcap"))
    assert result.returncode == 2 and "no such recording" in result.stderr
    path = write(tmp_path / "run.mcap", following(100))
    result = vilrt("report", str(path), "--no-plots")
    assert result.returncode == 0 and "Avg. Headway [s]" in result.stdout


def _random_recording(path, parts: int = 4, n: int = 400):
    """Every report topic, one the report does not read (lowlevel.status) and one with text fields
    (estop), random values, written in `parts` flushed chunks."""
    specs = [*SPECS.values(), T.LOWLEVEL_STATUS]
    rng = np.random.default_rng(3)
    writer = RecordingWriter(path, specs, None, {})
    for part in range(parts):
        for spec in specs:
            recs = random_records(spec.dtype, n, rng)
            recs["t_ns"] = np.sort(rng.integers(0, 10**12, n)) + part * 10**12
            writer.write(spec.name, recs)
        writer.flush()
    writer.close()
    return path


def _same_run(a, b):
    assert (a.t0_ns, a.end_s, a.counts) == (b.t0_ns, b.end_s, b.counts)
    for topic, columns in a.topics.items():
        for name, col in columns.items():
            other = b.topics[topic][name]
            same = (col == other).all() if col.dtype == object else np.array_equal(col, other, equal_nan=True)
            assert col.dtype == other.dtype and same, (topic, name)


def test_a_finished_recording_reads_through_its_summary_index_as_a_scan_reads_it(tmp_path, caplog):
    """The summary path (only the report's topics read) against the record-by-record scan of the
    same bytes without their last one (no closing magic: a file cut short, scanned whole)."""
    full = _random_recording(tmp_path / "full.mcap")
    index = read_summary_index(full)
    assert index is not None and len(index.chunks) >= 4 and "lowlevel.status" in index.counts
    wanted = sum(n for topic, n in index.counts.items() if topic != "lowlevel.status")
    assert sum(1 for _ in read_indexed_messages(full, index, set(SPECS))) == wanted
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[:-1])
    indexed = load_run(full)
    assert "damage" not in caplog.text  # read through the index, not scanned after a failure
    scanned = load_run(cut)
    assert indexed.complete and not scanned.complete
    assert indexed.counts["lowlevel.status"] == 1600 and len(indexed.topics["estop"]["reason"]) == 1600
    _same_run(indexed, scanned)


def test_a_damaged_chunk_of_a_finished_recording_is_read_up_to_the_damage(tmp_path, caplog):
    full = _random_recording(tmp_path / "r.mcap")
    index = read_summary_index(full)
    third = index.chunks[len(index.chunks) // 2]
    data = bytearray(full.read_bytes())
    data[third.chunk_start_offset + third.chunk_length // 2] ^= 0xFF  # inside its compressed records
    full.write_bytes(bytes(data))
    run = load_run(full)
    assert "reading it record by record up to the damage" in caplog.text
    assert 0 < len(run.topics["ego.state"]["t_s"]) < 1600
    assert not run.complete, "part of it is missing: not reported as a complete recording"
    assert "INCOMPLETE" in _rendered(metrics(run))


def test_a_cut_at_any_byte_never_crashes_the_report(tmp_path):
    """Cuts across the header, chunks, message indexes and summary: a report or a clear error."""
    full = tmp_path / "full.mcap"
    writer = RecordingWriter(full, list(SPECS.values()), None, {})
    for part in range(3):
        for topic, recs in following(300 * (part + 1)).items():
            writer.write(topic, recs[300 * part:])
        writer.flush()
    writer.close()
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    reported = 0
    for size in np.linspace(1, len(data) - 1, 97).astype(int):
        cut.write_bytes(data[:size])
        try:
            run = load_run(cut)
        except RecordingError as exc:
            assert "no messages" in str(exc) or "not an MCAP" in str(exc)
            continue
        samples = len(run.topics["ego.state"]["t_s"])
        assert samples in (0, 300, 600, 900) and not run.complete
        metrics(run)
        reported += 1
    assert reported > 50


def _ended(tmp_path, name, n, cap_s, finished_at=None):
    """How a recording of `n` 10 Hz records whose run had `cap_s` (None: none recorded) ended."""
    path = tmp_path / f"{name}.mcap"
    server = records("sim.server", n, finished=0)
    if finished_at is not None:
        server["finished"][finished_at:] = 1
    writer = RecordingWriter(path, list(SPECS.values()), None, {"clock": "lockstep"},
                             {"vilrt.inputs": {"duration_s": "" if cap_s is None else repr(cap_s)}})
    for topic, recs in {**following(n), "sim.server": server}.items():
        writer.write(topic, recs)
    writer.close({"messages": str(writer.messages)})
    return metrics(load_run(path))


def test_the_report_says_how_the_run_ended_scenario_cap_or_early(tmp_path):
    """A supervisor killed part-way (its recorder closing the file cleanly on its parent's death)
    left a 'complete' recording of 18 s of a 300 s run with no word of it (review)."""
    assert _ended(tmp_path, "scenario", 600, 300.0, finished_at=590).ended == "scenario"
    assert _ended(tmp_path, "cap", 600, 60.0).ended == "cap"           # 59.9 s recorded of a 60 s cap
    early = _ended(tmp_path, "early", 180, 300.0)
    assert early.complete and early.ended == "early"
    assert "EARLY: before its scenario's end" in _rendered(early)
    assert _ended(tmp_path, "uncapped", 180, None).ended == "early"    # no cap, no scenario end: stopped
