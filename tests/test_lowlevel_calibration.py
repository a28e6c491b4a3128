"""Calibration: sweeps on the in-test vehicle, classification, fit quality, map files, tool."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lowlevel_plant import ICEV, MiniPlant

from vilrt.control.calibration import (CalibrationParams, classify, fit_maps, load_pedal_map,
                                       read_log_csv, run_sweeps, write_log_csv)
from vilrt.control.pedal_map import PedalMap
from vilrt.toml_dump import to_toml

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def icev_log():
    return run_sweeps(MiniPlant(ICEV), CalibrationParams())


@pytest.fixture(scope="module")
def icev_fit(icev_log):
    return fit_maps(icev_log, CalibrationParams(), "icev")


def true_idle_speed() -> float:
    plant = MiniPlant(ICEV)
    for _ in range(6000):
        plant.step(0.0, 0.01)
    return plant.v_mps


def steady_acceleration(pedal: float, v_mps: float) -> float:
    """Acceleration the plant settles to with ``pedal`` held, sampled when passing ``v_mps``."""
    plant = MiniPlant(ICEV)
    plant.reset(v_mps=v_mps - 2.0 if pedal > 0 else v_mps + 2.0)
    plant.pedal = pedal
    while (plant.v_mps < v_mps) if pedal > 0 else (plant.v_mps > v_mps):
        plant.step(pedal, 0.01)
    return plant.a_mps2


def test_sweeps_classified_and_fitted(icev_log, icev_fit):
    params = CalibrationParams()
    maps, reports = icev_fit
    assert maps.v_idle_mps == pytest.approx(true_idle_speed(), abs=0.05)
    masks = classify(icev_log, maps.v_idle_mps, params)
    assert all(masks[k].sum() > 500 for k in masks)
    assert not np.any(masks["brake"] & masks["low_speed"])
    assert np.all(icev_log.pedal[masks["accelerator"]] >= 0)
    by_name = {r.name: r for r in reports}
    for name in ("accelerator", "brake", "low_speed"):
        assert by_name[name].cv_rmse < 0.05  # pedal travel
        assert 1 <= by_name[name].order_v <= params.max_order
    assert by_name["coast"].order_a == 0


@pytest.mark.parametrize("pedal,v_mps", [(0.3, 8.0), (0.5, 15.0), (-0.2, 15.0), (-0.4, 8.0)])
def test_maps_invert_the_vehicle(icev_fit, pedal, v_mps):
    """The map returns the pedal that produces a given steady acceleration at a given speed."""
    maps, _ = icev_fit
    a = steady_acceleration(pedal, v_mps)
    pm = PedalMap(maps)
    p_map, _ = pm.command(v_mps, a)
    assert p_map == pytest.approx(pedal, abs=0.05)
    assert (p_map > 0) == (pedal > 0)


def test_map_file_round_trip_and_log_path(icev_log, icev_fit, tmp_path):
    params = CalibrationParams()
    maps, _ = icev_fit
    path = tmp_path / "icev.toml"
    path.write_text(to_toml(maps, ["test header", "second line"]))
    assert load_pedal_map(path) == maps
    csv_path = tmp_path / "log.csv"
    write_log_csv(icev_log, csv_path)
    from_log, _ = fit_maps(read_log_csv(csv_path), params, "icev")
    assert from_log.v_idle_mps == pytest.approx(maps.v_idle_mps)
    assert from_log.accelerator.order_v == maps.accelerator.order_v


def test_tool_writes_map_from_log(icev_log, tmp_path):
    csv_path = tmp_path / "dyno.csv"
    write_log_csv(icev_log, csv_path)
    out = tmp_path / "maps" / "icev.toml"
    res = subprocess.run([sys.executable, str(REPO / "tools" / "calibrate_pedals.py"),
                          "--vehicle", "icev", "--log", str(csv_path), "--out", str(out),
                          "--config", str(REPO / "etc" / "lowlevel.toml")],
                         cwd=REPO, capture_output=True, text=True, timeout=60,
                         env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr
    assert "accelerator" in res.stdout and "cv_rmse" in res.stdout
    loaded = load_pedal_map(out)
    assert loaded.vehicle == "icev" and loaded.accelerator.n_samples > 500
