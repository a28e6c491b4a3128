"""The fits behind ``vilrt calibrate`` (`vilrt.ops.calibrate_command`): each takes the parsed
arguments and returns the TOML to write and the report's lines, and writes the PNG next to it.
A module of its own so that `vilrt` loads the fitting and plotting code only when it calibrates."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from vilrt.calibrate.coverage import format_fits, map_fits, plot_pedal_calibration
from vilrt.calibrate.drive_data import DriveDataError, battery_series, fuel_rows, pedal_log, recorded_vehicles
from vilrt.calibrate.energy import calibrate_battery, calibrate_fuel
from vilrt.config import find_config, load, load_etc
from vilrt.control.calibration import classify, estimate_idle_speed, fit_maps, format_report, load_pedal_map
from vilrt.energy.energy_config import EnergyConfig
from vilrt.toml_dump import to_toml

FEW_CELLS = 10  # fewer covered cells than this: the report suggests a longer drive (docs/calibration.md)
WINDOW = "window: the whole of each recording (vilrt report scores its driving window only)"  # energy reports' line


def vehicle_of(recordings: list[Path], given: str | None) -> str:
    """The vehicle the recordings name (`recorded_vehicles`), which `given` (--vehicle) must match;
    `given` for recordings that name none. DriveDataError for a mix, a mismatch, or neither."""
    named = {p: v for p, v in recorded_vehicles(recordings).items() if v is not None}
    kinds = sorted(set(named.values()))
    if len(kinds) > 1:
        raise DriveDataError("the recordings are of different vehicles: "
                             + ", ".join(f"{p} ({v})" for p, v in named.items()))
    if given is not None and kinds and kinds != [given]:
        raise DriveDataError(f"--vehicle {given}, but {', '.join(map(str, named))} recorded the {kinds[0]}")
    if given is None and not kinds:
        raise DriveDataError(f"{', '.join(map(str, recordings))}: no experiment.vehicle in the recording's "
                             "metadata: give --vehicle icev|ev")
    return given or kinds[0]


def pedals(args: argparse.Namespace) -> tuple[str, list[str]]:
    from vilrt.control.lowlevel_controller import LowLevelParams  # here: its Kalman filter library takes seconds to import

    params = load_etc(LowLevelParams, "lowlevel.toml").calibration
    log = pedal_log(args.recordings)
    vehicle = vehicle_of(args.recordings, args.vehicle)
    shipped = load_pedal_map(find_config(f"pedal_maps/{vehicle}.toml"))
    v_idle = estimate_idle_speed(log, params) or shipped.v_idle_mps  # drives rarely creep with the pedals released
    maps, reports = fit_maps(log, params, vehicle, v_idle, args.pedal_tolerance, fallback=shipped)
    masks = classify(log, maps.v_idle_mps, params, args.pedal_tolerance)
    fits = map_fits(log, masks, maps, shipped)
    report = format_report(reports, maps.v_idle_mps) + "\n" + format_fits(fits)
    for fit in fits:
        if fit.name != "low_speed" and fit.cells < FEW_CELLS:
            report += (f"\nnote: the {fit.name} map rests on {fit.cells} cells of the plane; about 400 s of driving with "
                       "stops and varied braking (a UDDS or US06 pass) covers 11 to 21 (docs/calibration.md)")
    plot_pedal_calibration(log, masks, f"pedal calibration samples, {vehicle}", args.out.with_suffix(".png"))
    header = [f"Pedal maps for {vehicle}, calibrated by vilrt calibrate pedals from "
              + ", ".join(p.name for p in args.recordings), *report.splitlines()]
    return to_toml(maps, header), report.splitlines()


def energy_base(out: Path) -> tuple[EnergyConfig, str]:
    """The energy models a calibration starts from, and where from: the ``--out`` file when it
    exists (ConfigError when it is not a valid energy.toml), else the run's ``energy.toml``."""
    if out.exists():
        return load(EnergyConfig, out), str(out)
    return load_etc(EnergyConfig, "energy.toml"), str(find_config("energy.toml"))


def energy_plot(path: Path, title: str, x: np.ndarray, series: list[tuple[np.ndarray, str]], x_label: str,
                 y_label: str) -> None:
    from matplotlib.figure import Figure  # Agg canvas via savefig: no pyplot, no display

    fig = Figure(figsize=(8, 4), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    for y, label in series:
        ax.plot(x, y, ".-" if len(x) < 50 else ".", markersize=3, label=label)
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.savefig(path)


def fuel(args: argparse.Namespace) -> tuple[str, list[str]]:
    base, source = energy_base(args.out)
    rows, burnt_l = fuel_rows(args.recordings)
    known = args.known_volume_l if args.known_volume_l is not None else burnt_l
    if not (math.isfinite(known) and known > 0):
        raise DriveDataError("no known fuel volume: give --known-volume-l (the recordings have no plant.truth)")
    config, lines = calibrate_fuel(rows, known, base, args.bin_width_gps)
    f = config.fuel
    centres = np.array(f.trim_factor_maf_gps)
    energy_plot(args.out.with_suffix(".png"), "E_A_bar per MAF bin", centres,
                 [(np.array(f.trim_factor) - f.e_f, "calibrated"),
                  (np.interp(centres, base.fuel.trim_factor_maf_gps, base.fuel.trim_factor) - base.fuel.e_f, "before")],
                 "MAF [g/s]", "E_A_bar")
    lines += [WINDOW, f"[fuel] E_A_bar bins and e_F fitted; [battery] and the other [fuel] parameters kept from {source}"]
    return to_toml(config, ["Calibrated by vilrt calibrate fuel", "vilrt.energy.energy_config.EnergyConfig"]), lines


def battery(args: argparse.Namespace) -> tuple[str, list[str]]:
    base, source = energy_base(args.out)
    t, v, i, soc = battery_series(args.recordings)
    config, lines = calibrate_battery(t, v, i, soc, base)
    energy_plot(args.out.with_suffix(".png"), "terminal voltage vs current", i, [(v, "measured")],
                 "current [A] (> 0 discharge)", "voltage [V]")
    lines += [WINDOW, f"[battery] R_s fitted; [fuel] and the other [battery] parameters kept from {source}"]
    return to_toml(config, ["Calibrated by vilrt calibrate battery", "vilrt.energy.energy_config.EnergyConfig"]), lines
