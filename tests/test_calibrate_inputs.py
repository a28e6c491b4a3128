"""`vilrt calibrate` on bad input, from small synthetic recordings (the simulated dyno's OBD signals,
`dyno`): numbers that are not positive, a known volume no fuel system explains, damaged and non-MCAP
files, recordings of another vehicle than --vehicle or of both, and fuel and battery calibrated
into one energy.toml."""

import json
import logging
import tomllib

import numpy as np
import pytest

from dyno import ev_run, icev_run
from vilrt.analysis.recording import RecordingWriter, read_summary_index
from vilrt.config import DEFAULT_CONFIG, ETC_DIR_ENV, OVERRIDES_ENV, find_config, load_runtime, use_runtime
from vilrt.msgs import topics as T
from vilrt.ops.cli import main

ETC = DEFAULT_CONFIG.parent
SPECS = (T.EGO, T.LOWLEVEL_STATUS, T.OBD, T.PLANT_TRUTH)


def obd(samples: list[tuple[float, str, float]]) -> np.ndarray:
    rec = np.zeros(len(samples), T.OBD.dtype)
    rec["t_ns"] = [round(t * 1e9) for t, _, _ in samples]
    rec["name"] = [n.encode() for _, n, _ in samples]
    rec["value"] = [v for _, _, v in samples]
    return rec


def recording(path, vehicle: str | None, flush_at: float | None = None):
    """A drive of the simulated dyno's `vehicle` (its OBD samples, the ICEV's burnt fuel as
    plant.truth, spread over the drive as the air flow) with ego.state and the commanded pedal at 10 Hz; `experiment.vehicle` in its
    metadata unless None. `flush_at` [s]: a flush there, so a cut after it keeps what came before."""
    if vehicle == "ev":
        (t_s, v, i, soc), _ = ev_run(seed=2, duration_s=60.0)
        samples = [s for k in range(len(t_s)) for s in ((t_s[k], "voltage_v", v[k]), (t_s[k], "soc_pct", soc[k]),
                                                          (t_s[k], "current_a", i[k]))]
        truth = np.zeros(0, T.PLANT_TRUTH.dtype)
    else:
        rows, burnt_l = icev_run(seed=7, duration_s=60.0)
        samples = [s for r in rows for s in ((r.t_s, "lambda_cmd", r.lambda_cmd), (r.t_s, "stft_pct", r.stft_pct),
                                               (r.t_s, "ltft_pct", r.ltft_pct), (r.t_s, "maf_gps", r.maf_gps))]
        truth = np.zeros(600, T.PLANT_TRUTH.dtype)
        truth["t_ns"] = np.arange(600) * 100_000_000
        flow = np.cumsum([r.maf_gps / r.lambda_cmd for r in rows])  # burnt fuel follows the air flow
        truth["fuel_l"] = np.interp(truth["t_ns"] * 1e-9, [r.t_s for r in rows], flow * (burnt_l / flow[-1]))
    ego, status = np.zeros(600, T.EGO.dtype), np.zeros(600, T.LOWLEVEL_STATUS.dtype)
    ego["t_ns"] = status["t_ns"] = np.arange(600) * 100_000_000
    ego["v_mps"], ego["a_mps2"], status["pedal"] = np.linspace(0.0, 20.0, 600), 0.5, 0.3
    meta = {} if vehicle is None else {"experiment": json.dumps({"vehicle": vehicle})}
    writer = RecordingWriter(path, list(SPECS), None, meta)
    data = {"obd.samples": obd(samples), "plant.truth": truth, "ego.state": ego, "lowlevel.status": status}
    for before in (True, False):
        for topic, recs in data.items():
            early = recs["t_ns"] < (flush_at if flush_at is not None else 1e9) * 1e9
            writer.write(topic, recs[early == before])
        if before:
            writer.flush()
    writer.close()
    return path


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    d = tmp_path_factory.mktemp("drives")
    return {"icev": recording(d / "icev.mcap", "icev"), "ev": recording(d / "ev.mcap", "ev"),
            "unnamed": recording(d / "unnamed.mcap", None)}


def calibrate(*args) -> int:
    return main(["calibrate", *map(str, args)])


@pytest.mark.parametrize("model, option, value", [
    ("fuel", "--known-volume-l", "-1"), ("fuel", "--known-volume-l", "0"), ("fuel", "--known-volume-l", "nan"),
    ("fuel", "--bin-width-gps", "-5"), ("fuel", "--bin-width-gps", "0"), ("fuel", "--bin-width-gps", "nan"),
    ("pedals", "--pedal-tolerance", "nan"), ("pedals", "--pedal-tolerance", "-1"), ("pedals", "--pedal-tolerance", "0")])
def test_numbers_that_are_not_positive_are_a_usage_error_naming_the_option(model, option, value, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        calibrate(model, tmp_path / "run.mcap", "--out", tmp_path / "out.toml", option, value)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and f"argument {option}: expected" in err.splitlines()[-1] and "Traceback" not in err


def test_a_known_volume_no_fuel_system_explains_is_refused(drives, tmp_path, capsys):
    out = tmp_path / "energy.toml"
    assert calibrate("fuel", drives["icev"], "--out", out, "--known-volume-l", "100") == 2
    err = capsys.readouterr().err
    assert "e_F = -" in err and "outside +-0.25" in err and "nothing written" in err and not out.exists()


def test_fuel_then_battery_into_one_energy_toml_keeps_both_and_says_so(drives, tmp_path, capsys):
    out = tmp_path / "energy.toml"
    assert calibrate("fuel", drives["icev"], "--out", out) == 0
    fuel = tomllib.loads(out.read_text())["fuel"]
    report = capsys.readouterr().out
    assert fuel["e_f"] != 0.0 and f"kept from {ETC / 'energy.toml'}" in report and "whole of each recording" in report
    assert calibrate("battery", drives["ev"], "--out", out) == 0
    report = capsys.readouterr().out
    both = tomllib.loads(out.read_text())
    assert both["fuel"] == fuel and f"[fuel] and the other [battery] parameters kept from {out}" in report
    assert both["battery"]["series_resistance_ohm"] != tomllib.loads((ETC / "energy.toml").read_text())["battery"]
    assert "whole of each recording" in report
    out.write_text("[fuel]\ne_f = 'lots'\n")
    assert calibrate("battery", drives["ev"], "--out", out) == 2
    assert f"{out}: key 'fuel.e_f'" in capsys.readouterr().err and out.read_text() == "[fuel]\ne_f = 'lots'\n"


def test_pedals_take_the_vehicle_from_the_recordings_and_refuse_another_or_a_mix(drives, tmp_path, capsys):
    out = tmp_path / "maps.toml"
    assert calibrate("pedals", drives["ev"], "--out", out) == 0
    assert "Pedal maps for ev" in out.read_text() and tomllib.loads(out.read_text())["vehicle"] == "ev"
    for args, says in (((drives["ev"], "--vehicle", "icev"), f"--vehicle icev, but {drives['ev']} recorded the ev"),
                       ((drives["icev"], drives["ev"]), f"different vehicles: {drives['icev']} (icev), {drives['ev']} (ev)"),
                       ((drives["unnamed"],), "no experiment.vehicle")):
        capsys.readouterr()
        assert calibrate("pedals", *args, "--out", tmp_path / "bad.toml") == 2
        assert says in capsys.readouterr().err
    assert not (tmp_path / "bad.toml").exists()
    assert calibrate("pedals", drives["unnamed"], "--vehicle", "icev", "--out", out) == 0
    assert tomllib.loads(out.read_text())["vehicle"] == "icev"


@pytest.mark.parametrize("content, says", [(b"", "is empty (0 bytes)"), (b"t,maf\n0,3\n", "is not an MCAP recording")])
def test_empty_and_non_mcap_files_say_so_as_the_report_does(content, says, tmp_path, capsys):
    path = tmp_path / "run.mcap"
    path.write_bytes(content)
    for model in ("fuel", "battery", "pedals"):
        assert calibrate(model, path, "--out", tmp_path / "out.toml", *(("--vehicle", "icev") if model == "pedals" else ())) == 2
        assert says in capsys.readouterr().err


def test_a_cut_short_or_damaged_recording_is_fitted_up_to_the_damage_with_a_warning(tmp_path, caplog):
    path = recording(tmp_path / "cut.mcap", "icev", flush_at=30.0)
    data = path.read_bytes()
    whole = tmp_path / "whole.mcap"
    whole.write_bytes(data)
    path.write_bytes(data[:len(data) * 3 // 4])
    with caplog.at_level(logging.WARNING):
        assert calibrate("fuel", whole, "--out", tmp_path / "whole.toml") == 0
        assert "WARNING" not in caplog.text
        assert calibrate("fuel", path, "--out", tmp_path / "cut.toml") == 0
    assert f"WARNING: {path} is damaged or cut short" in caplog.text and "read only up to the damage" in caplog.text
    chunk = read_summary_index(whole).chunks[-1]
    damaged = bytearray(data)
    damaged[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF  # a damaged chunk of a finished file
    path.write_bytes(bytes(damaged))
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        assert calibrate("fuel", path, "--out", tmp_path / "crc.toml") == 0
    assert f"WARNING: {path} is damaged or cut short (ZstdError" in caplog.text
    assert main(["report", "--no-plots", str(path)]) == 0  # the report, too, reads it up to the damage


def test_the_help_suggests_a_config_directory_which_a_run_then_loads(drives, tmp_path, monkeypatch, capsys):
    with pytest.raises(SystemExit):
        calibrate("pedals", "--help")
    help_text = capsys.readouterr().out
    assert "etc/pedal_maps" not in help_text and "DIR/pedal_maps/<vehicle>.toml" in help_text
    (tmp_path / "mycar").mkdir()
    (tmp_path / "mycar" / "vilrt.toml").write_text("")  # docs/calibration.md's config directory
    out = tmp_path / "mycar" / "pedal_maps" / "ev.toml"
    assert calibrate("pedals", drives["ev"], "--out", out) == 0
    monkeypatch.setenv(ETC_DIR_ENV, "")
    monkeypatch.setenv(OVERRIDES_ENV, "[]")
    use_runtime(load_runtime(tmp_path / "mycar" / "vilrt.toml", ('experiment.vehicle="ev"',)))
    assert find_config("pedal_maps/ev.toml") == out
