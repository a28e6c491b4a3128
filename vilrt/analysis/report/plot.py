"""PNG plots of a run: speed, gap and headway, energy rate (matplotlib, imported on use)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vilrt.analysis.report.load import RunData, lap_length_from_config
from vilrt.analysis.report.metrics import (MOVING_MPS, Series, _finite, distance, driving_window, ego_speed, gap,
                                           lap_bounds, pv_speed, vehicle_kind)
from vilrt.energy.fuel import FuelModelParams


def plot(run: RunData, out_dir: Path | str, x_axis: str = "time", lap_length_m: float | None = None,
         stem: str | None = None) -> list[Path]:
    """PNG plots of speed (ego and PV), gap and headway, and the energy rate (fuel [g/s] like paper
    Fig. vilmf, or battery power [kW] like Fig. us06bat), over ``x_axis`` "time" [s] or
    "position" (distance driven [m]). A plot whose data are missing is skipped. Lap boundaries
    are dashed lines, e-stop latched intervals are shaded."""
    from matplotlib.figure import Figure  # Agg canvas via savefig: no pyplot, no display

    if x_axis not in ("time", "position"):
        raise ValueError(f"x_axis must be 'time' or 'position', not {x_axis!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = stem or run.path.stem
    speed = ego_speed(run)
    dist = distance(speed) if speed is not None else None
    if x_axis == "position" and dist is None:
        return []
    to_x = (lambda t: t) if x_axis == "time" else dist.at
    x_label = "time [s]" if x_axis == "time" else "position (distance driven) [m]"
    marks = _lap_marks(run, speed, dist, lap_length_m)
    shaded = _latched_intervals(run)
    paths: list[Path] = []

    def save(name: str, panels: list[tuple[str, list[tuple[Series, str]]]]) -> None:
        fig = Figure(figsize=(10, 3.2 * len(panels)), dpi=100, layout="constrained")
        axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
        for ax, (y_label, lines) in zip(axes, panels):
            for series, label in lines:
                ax.plot(to_x(series.t_s), series.y, label=label, linewidth=1.0)
            for t in marks:
                ax.axvline(to_x(t), color="grey", linestyle="--", linewidth=0.8)
            for a, b in shaded:
                ax.axvspan(to_x(a), to_x(b), color="red", alpha=0.15)
            ax.set_ylabel(y_label)
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right")
        axes[-1].set_xlabel(x_label)
        axes[0].set_title(f"{run.path.name}: {name}")
        path = out_dir / f"{stem}-{name}.png"
        fig.savefig(path)
        paths.append(path)

    pv = pv_speed(run)
    if speed is not None:
        save("speed", [("speed [m/s]", [(speed, f"ego ({speed.source})")] + ([(pv, "preceding vehicle")] if pv else []))])
    g = gap(run)
    if g is not None:
        panels = [("gap [m]", [(g, f"gap ({g.source})")])]
        if speed is not None:
            v = speed.at(g.t_s)
            moving = v >= MOVING_MPS
            if moving.any():
                panels.append(("headway [s]", [(Series(g.t_s[moving], g.y[moving] / v[moving], g.source), "T = gap / v (v ≥ 0.1 m/s)")]))
        save("gap", panels)
    rate = energy_rate(run)
    if rate is not None:
        save("energy_rate", [rate])
    return paths


def energy_rate(run: RunData) -> tuple[str, list[tuple[Series, str]]] | None:
    """(axis label, [(series, label)]) of the energy rate: fuel [g/s] (ICEV) or battery power [kW] (EV)."""
    kind = vehicle_kind(run)
    if kind is None or not run.has("energy"):
        return None
    e = run.topics["energy"]
    if kind == "ev":
        power = _finite(e["t_s"], e["power_kw"], "energy")
        return None if power is None else ("battery power [kW]", [(power, "battery power (+ out, − regen)")])
    density_kgpl = FuelModelParams().fuel_density_kgpl
    rate = _finite(e["t_s"], e["fuel_rate_lph"] * density_kgpl * 1000.0 / 3600.0, "energy")  # L/h -> g/s
    return None if rate is None else ("fuel rate [g/s]", [(rate, "OBD fuel rate (paper eq. fuelest)")])


def _lap_marks(run: RunData, speed: Series | None, dist: Series | None, lap_length_m: float | None) -> list[float]:
    lap_m = lap_length_m if lap_length_m is not None else lap_length_from_config(run.config)
    if speed is None or dist is None or not lap_m:
        return []
    return [end for _, end, done in lap_bounds(dist, *driving_window(speed), lap_m) if done]


def _latched_intervals(run: RunData) -> list[tuple[float, float]]:
    if not run.has("estop"):
        return []
    e = run.topics["estop"]
    latched = np.concatenate(([0], (e["latched"] == 1).astype(int), [0]))
    t = np.append(e["t_s"], max(run.end_s, e["t_s"][-1]))
    rises, falls = np.flatnonzero(np.diff(latched) == 1), np.flatnonzero(np.diff(latched) == -1)
    return [(float(t[a]), float(t[b])) for a, b in zip(rises, falls)]
