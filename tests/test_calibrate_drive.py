"""`vilrt calibrate pedals|fuel|battery` on bench drives (issue 14): recordings of the whole stack
in lock-step, calibrated with the command, checked against what the shipped files achieve -- the
pedal maps on the simulated car's dyno sweeps (the data the shipped maps were fitted to), the fuel
model on another drive's burnt fuel, R_s against the paper's 0.1 Ohm."""

import os
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from stack_helpers import run_stack
from vilrt.calibrate.coverage import A_EDGES, V_EDGES, covered_cells, travel_rmse
from vilrt.calibrate.drive_data import fuel_rows, pedal_log
from vilrt.config import DEFAULT_CONFIG, load
from vilrt.control.calibration import CalibrationParams, classify, estimate_idle_speed, load_pedal_map, run_sweeps
from vilrt.energy.energy_config import EnergyConfig
from vilrt.energy.fuel import estimate_fuel_volume_l
from vilrt.ops.calibrate_command import DRIVE_PEDAL_TOLERANCE
from vilrt.ops.cli import main as vilrt_main
from vilrt.shm.namespace import Namespace

ETC = DEFAULT_CONFIG.parent
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from calibrate_pedals import SimVehicleSweep  # noqa: E402  (the simulated dyno the shipped maps come from)


def _drive(tmp_path_factory, name: str, seconds: float, *overrides: str) -> list:
    """One lock-step bench drive in a namespace of this test process (removed afterwards)."""
    ns = Namespace(f"trkcal-{name}-{os.getpid()}")
    try:
        run = run_stack(tmp_path_factory.mktemp(name), ns.name, seconds, *overrides)
    finally:
        ns.remove_all()
    assert run.returncode == 0 and run.estops() == [], run.output[-3000:]
    return run.recordings


@pytest.fixture(scope="module")
def us06(default_drive):
    """An ICEV US06 drive of 130 s (conftest's ``default_drive``): the pedal maps need the speeds
    and braking of its second half."""
    return default_drive.recordings


@pytest.fixture(scope="module")
def udds(tmp_path_factory):
    return _drive(tmp_path_factory, "udds", 40.0, 'experiment.scenario="udds"')


@pytest.fixture(scope="module")
def ev(tmp_path_factory):
    return _drive(tmp_path_factory, "ev", 40.0, 'experiment.vehicle="ev"')


def cell_mean_rmse(params, name: str, v: np.ndarray, a: np.ndarray, travel: np.ndarray, cells: np.ndarray) -> float:
    """Mean over the covered (speed, acceleration) cells of map `name`'s pedal-travel RMSE on the
    samples in each cell: every covered cell counts once, however many samples the dyno has there
    (its coast-down alone puts ~40 % of the brake samples in the one cell just above idle speed)."""
    iv = np.clip(np.digitize(v, V_EDGES) - 1, 0, V_EDGES.size - 2)
    ia = np.clip(np.digitize(a, A_EDGES) - 1, 0, A_EDGES.size - 2)
    per_cell = [travel_rmse(params, name, v[k], a[k], travel[k]) for i, j in zip(*np.nonzero(cells))
                if (k := (iv == i) & (ia == j)).any()]
    return float(np.mean(per_cell))


@pytest.mark.timeout(600)  # with its fixture: a 130 s lock-step drive and the dyno sweeps, on a loaded machine
def test_pedal_maps_from_a_drive_match_the_shipped_maps_on_the_dyno(us06, tmp_path, capsys):
    """The shipped maps were fitted to these dyno sweeps (their error here is in-sample); the maps
    calibrated from 130 s of closed-loop driving are held to within 2.5 % pedal travel of them in
    every cell the drive reached (longer drives come closer: docs/calibration.md)."""
    out = tmp_path / "icev.toml"
    assert vilrt_main(["calibrate", "pedals", *map(str, us06), "--vehicle", "icev", "--out", str(out)]) == 0
    report = capsys.readouterr().out
    assert "cells" in report and "shipped" in report and out.with_suffix(".png").stat().st_size > 10_000
    assert "note: the brake map rests on 7 cells" in report  # a short drive: the report asks for a longer one
    new, shipped = load_pedal_map(out), load_pedal_map(ETC / "pedal_maps" / "icev.toml")
    assert new.v_idle_mps == shipped.v_idle_mps  # the drive never crept with the pedals released: kept
    p = CalibrationParams()
    sweeps = run_sweeps(SimVehicleSweep("icev"), p)
    truth = classify(sweeps, estimate_idle_speed(sweeps, p), p)
    drive = pedal_log(us06)
    seen = classify(drive, shipped.v_idle_mps, p, DRIVE_PEDAL_TOLERANCE)
    lines = []
    for name in ("accelerator", "brake"):
        assert getattr(new, name) != getattr(shipped, name)  # refitted from the drive
        cells = covered_cells(drive.v_mps[seen[name]], drive.a_mps2[seen[name]])
        m = truth[name]
        v, a, travel = sweeps.v_mps[m], sweeps.a_mps2[m], np.abs(sweeps.pedal[m])
        ours, theirs = (cell_mean_rmse(mp, name, v, a, travel, cells) for mp in (new, shipped))
        lines.append(f"{name}: {cells.sum()} cells, dyno cell-mean RMSE calibrated {ours:.4f} vs shipped {theirs:.4f}")
        assert cells.sum() >= 5 and ours < theirs + 0.025, lines[-1]
    with capsys.disabled():
        print("\n" + "\n".join(lines))


def test_the_fuel_model_from_one_drive_predicts_another_as_well_as_the_shipped_one(us06, udds, tmp_path):
    out = tmp_path / "energy.toml"
    assert vilrt_main(["calibrate", "fuel", *map(str, us06), "--out", str(out)]) == 0
    new, shipped = load(EnergyConfig, out), load(EnergyConfig, ETC / "energy.toml")
    assert new.battery == shipped.battery and new.fuel.e_f != shipped.fuel.e_f
    rows, burnt_l = fuel_rows(udds)
    error = {k: estimate_fuel_volume_l(rows, c.fuel) / burnt_l - 1.0 for k, c in (("new", new), ("shipped", shipped))}
    assert abs(error["new"]) < abs(error["shipped"]) + 0.01, error


def test_r_s_from_an_ev_drive_and_recordings_without_the_data_are_refused(ev, udds, tmp_path, capsys):
    out = tmp_path / "energy.toml"
    assert vilrt_main(["calibrate", "battery", *map(str, ev), "--out", str(out)]) == 0
    assert tomllib.loads(out.read_text())["battery"]["series_resistance_ohm"] == pytest.approx(0.1, rel=0.1)
    capsys.readouterr()
    assert vilrt_main(["calibrate", "battery", *map(str, udds), "--out", str(tmp_path / "b.toml")]) == 2
    assert vilrt_main(["calibrate", "fuel", *map(str, ev), "--out", str(tmp_path / "f.toml")]) == 2
    assert vilrt_main(["calibrate", "pedals", str(tmp_path / "missing.mcap"), "--out", str(tmp_path / "p.toml")]) == 2
    err = capsys.readouterr().err
    assert "EV-CAN" in err and "MAF" in err and "no such recording" in err
    assert not any((tmp_path / n).exists() for n in ("b.toml", "f.toml", "p.toml"))
