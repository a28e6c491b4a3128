"""How much of the speed-acceleration plane a drive covered, how well a pedal map fits its samples,
and the calibration PNG.

Coverage: the plane 0..``v_max`` m/s x ``a_min``..``a_max`` m/s^2 in cells of 2 m/s x 0.5 m/s^2;
a cell is covered when it holds at least ``min_samples`` steady samples of the map (the samples
`vilrt.control.calibration.classify` keeps). Residual: pedal travel of the map at each sample's
(v, a) minus the pedal commanded there (RMSE).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vilrt.control.calibration import CalibrationLog
from vilrt.control.pedal_map import PedalMapParams, PolySurface

V_EDGES = np.arange(0.0, 30.0 + 1e-9, 2.0)
A_EDGES = np.arange(-4.0, 3.0 + 1e-9, 0.5)
MIN_SAMPLES = 3
MAPS = ("accelerator", "brake", "low_speed")


@dataclass(frozen=True, slots=True)
class MapFit:
    """One map on one set of samples: covered cells, and the RMSE of the new and a reference map."""

    name: str
    samples: int
    cells: int
    rmse: float
    reference_rmse: float


def covered_cells(v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Boolean (speed bin, acceleration bin) grid of the cells holding >= MIN_SAMPLES samples."""
    counts, _, _ = np.histogram2d(v, a, bins=(V_EDGES, A_EDGES))
    return counts >= MIN_SAMPLES


def travel_rmse(params: PedalMapParams, name: str, v: np.ndarray, a: np.ndarray, travel: np.ndarray) -> float:
    """RMSE of map ``name`` (clipped to 0..1 as the controller uses it) against the pedal travel."""
    if v.size == 0:
        return float("nan")
    surface = PolySurface(getattr(params, name))
    predicted = np.clip([surface(x, y) for x, y in zip(v, a)], 0.0, 1.0)
    return float(np.sqrt(np.mean((predicted - travel) ** 2)))


def map_fits(log: CalibrationLog, masks: dict[str, np.ndarray], new: PedalMapParams,
             reference: PedalMapParams) -> list[MapFit]:
    """Coverage and residuals of each map on the classified samples of ``log``."""
    fits = []
    for name in MAPS:
        m = masks[name]
        v, a, travel = log.v_mps[m], log.a_mps2[m], np.abs(log.pedal[m])
        fits.append(MapFit(name, int(m.sum()), int(covered_cells(v, a).sum()), travel_rmse(new, name, v, a, travel),
                           travel_rmse(reference, name, v, a, travel)))
    return fits


def format_fits(fits: list[MapFit]) -> str:
    rows = [f"{'map':<12} {'samples':>8} {'cells':>6} {'rmse':>8} {'shipped':>8}   (cells of 2 m/s x 0.5 m/s^2 "
            f"of {(V_EDGES.size - 1) * (A_EDGES.size - 1)})"]
    rows += [f"{f.name:<12} {f.samples:>8} {f.cells:>6} {f.rmse:>8.4f} {f.reference_rmse:>8.4f}" for f in fits]
    return "\n".join(rows)


def plot_pedal_calibration(log: CalibrationLog, masks: dict[str, np.ndarray], title: str, path: Path) -> Path:
    """The samples of each map over the speed-acceleration plane, on the coverage grid."""
    from matplotlib.figure import Figure  # Agg canvas via savefig: no pyplot, no display

    fig = Figure(figsize=(9, 6), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    for name in ("coast",) + MAPS:
        m = masks[name]
        ax.plot(log.v_mps[m], log.a_mps2[m], ".", markersize=3, label=f"{name} ({int(m.sum())})")
    ax.set_xticks(V_EDGES, minor=True)
    ax.set_yticks(A_EDGES, minor=True)
    ax.grid(True, which="minor", alpha=0.3)
    ax.set_xlim(V_EDGES[0], V_EDGES[-1])
    ax.set_ylim(A_EDGES[0], A_EDGES[-1])
    ax.set_xlabel("speed [m/s]")
    ax.set_ylabel("acceleration [m/s^2]")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    fig.savefig(path)
    return path
