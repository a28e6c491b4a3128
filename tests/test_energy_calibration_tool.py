"""tools/calibrate_energy.py on logs recorded from the simulated dyno."""

import csv
import tomllib

import pytest
from dyno import ev_run, icev_run
from tool_modules import load_tool

from vilrt.energy.fuel import FuelModelParams, FuelRow, estimate_fuel_volume_l


def _tool():
    mod = load_tool("calibrate_energy")
    return mod


def _write(path, header, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def test_fuel_calibration_writes_a_config_that_reproduces_the_known_volume(tmp_path, capsys):
    rows, truth_l = icev_run(seed=7, duration_s=200.0)
    log = tmp_path / "dyno.csv"
    _write(log, FuelRow._fields, rows + [("x", 1, 1, 1, 1)])  # one corrupt row is skipped
    out = tmp_path / "energy.toml"
    assert _tool().main(["fuel", "--log", str(log), "--known-volume-l", f"{truth_l:.6f}", "--out", str(out)]) == 0
    assert "skipped 1" in capsys.readouterr().out
    fuel = tomllib.loads(out.read_text())["fuel"]
    params = FuelModelParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in fuel.items()})
    assert 0.0 < params.e_f < 0.05
    assert estimate_fuel_volume_l(rows, params) == pytest.approx(truth_l, rel=1e-5)


def test_battery_calibration_fits_r_s(tmp_path, capsys):
    (t, v, i, soc), _ = ev_run(seed=2, duration_s=200.0)
    log = tmp_path / "leaf.csv"
    _write(log, ("t_s", "voltage_v", "current_a", "soc_pct"), zip(t, v, i, soc))
    out = tmp_path / "energy.toml"
    assert _tool().main(["battery", "--log", str(log), "--out", str(out)]) == 0
    r_s = tomllib.loads(out.read_text())["battery"]["series_resistance_ohm"]
    assert r_s == pytest.approx(0.1, rel=0.2)
    assert "E_battery net" in capsys.readouterr().out


def test_an_impossible_known_volume_or_a_bad_number_writes_nothing_and_says_why(tmp_path):
    """A known volume three times what the MAF log gives is no fuel-trim error (|e_F| > MAX_E_F):
    one line, nothing written; a volume <= 0 is a usage error."""
    rows, truth_l = icev_run(seed=7, duration_s=200.0)
    log = tmp_path / "dyno.csv"
    _write(log, FuelRow._fields, rows)
    out = tmp_path / "energy.toml"
    with pytest.raises(SystemExit) as refused:
        _tool().main(["fuel", "--log", str(log), "--known-volume-l", f"{3 * truth_l:.6f}", "--out", str(out)])
    assert "outside +-0.25" in str(refused.value.code) and "nothing written" in str(refused.value.code)
    assert not out.exists()
    with pytest.raises(SystemExit) as usage:
        _tool().main(["fuel", "--log", str(log), "--known-volume-l", "0", "--out", str(out)])
    assert usage.value.code == 2
