"""Pedal-map calibration (paper section "Data-driven feedforward control"): chassis-dyno-style
sweeps on a vehicle, classification of the samples by region, polynomial-surface fits with
orders chosen by fit error, and the TOML map file the pedal controller loads.

Sweeps (:func:`run_sweeps`, on any object with ``reset()`` to standstill and
``step(pedal, dt_s) -> (v_mps, a_mps2)``; signed pedal, > 0 accelerator, < 0 brake):
- idle: pedals released from standstill -> idle (creep) speed;
- accelerator: from standstill through each ``accel_positions`` up to ``v_max_mps``;
- coast: from ``v_max_mps`` with pedals released down to idle speed;
- brake: from ``v_max_mps`` to standstill through each ``brake_positions``;
- low speed: from idle speed to standstill through each ``low_speed_brake_positions``
(the paper: "accelerated from standing to maximum speed through a range of accelerator
positions ... decelerating the vehicle from maximum speed to standing through a range of brake
positions ... brought to idle speed and then stopped through a range of brake positions").
A recorded log (CSV ``t_s,v_mps,a_mps2,pedal``) goes through the same classification and fit, and
so does a recorded closed-loop drive (``vilrt calibrate pedals``), where the pedal counts as held
while it stays within ``pedal_tolerance`` of where it was.

Classification (:func:`classify`): samples within ``settle_s`` of a pedal change or below
``v_stop_mps`` are dropped (transients and standstill carry no steady-state information); the
rest is decimated to ``sample_period_s``. Released-pedal samples define the coast line and the
idle speed and are added with ``P = 0`` to the map of their side, so the accelerator and brake
maps both meet zero at the coast line (continuous hand-over, as Autoware keeps its maps).

Order selection (:func:`fit_surface`): every (order_v, order_a) in ``1..max_order`` is fitted by
least squares and scored by cross-validated RMSE with whole sweeps held out (a held-out pedal
position must be predicted from its neighbours), and the minimum wins. The paper says "the
order ... was selected such that the surface fitting error is the minimum"; on training error
alone that is always the highest order, so held-out error is the deliberate reading here.
"""

from __future__ import annotations

import csv
import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Protocol

import numpy as np

from vilrt.control.pedal_map import PedalMapParams, PolySurfaceParams


class SweepPlant(Protocol):
    def reset(self) -> None: ...

    def step(self, pedal: float, dt_s: float) -> tuple[float, float]: ...


@dataclass(frozen=True, slots=True)
class CalibrationParams:
    """Sweep and fit settings (``etc/lowlevel.toml`` table ``calibration``; chosen here)."""

    dt_s: float = 0.01
    v_max_mps: float = 25.0
    max_sweep_s: float = 120.0
    idle_time_s: float = 40.0
    accel_positions: tuple[float, ...] = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0)
    brake_positions: tuple[float, ...] = (0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8)
    low_speed_brake_positions: tuple[float, ...] = (0.02, 0.04, 0.06, 0.08, 0.1, 0.15, 0.2, 0.3)
    approach_pedal: float = 1.0
    settle_s: float = 1.0
    v_stop_mps: float = 0.2
    sample_period_s: float = 0.1
    idle_accel_tol_mps2: float = 0.02
    idle_speed_max_mps: float = 5.0
    max_order: int = 5
    folds: int = 5
    hysteresis_v_mps: float = 0.3
    hysteresis_a_mps2: float = 0.08


@dataclass(slots=True)
class CalibrationLog:
    """Time series of one calibration run; ``segment`` numbers the sweeps (resets)."""

    t_s: np.ndarray
    v_mps: np.ndarray
    a_mps2: np.ndarray
    pedal: np.ndarray
    segment: np.ndarray


@dataclass(slots=True)
class FitReport:
    name: str
    order_v: int
    order_a: int
    n_samples: int
    rmse: float
    cv_rmse: float


# -- sweeps ----------------------------------------------------------------------------------
class _Recorder:
    def __init__(self, plant: SweepPlant, dt_s: float) -> None:
        self.plant, self.dt_s = plant, dt_s
        self.t = 0.0
        self.segment = -1
        self.rows: list[tuple[float, float, float, float, int]] = []
        self.v = 0.0

    def start(self) -> None:
        self.plant.reset()
        self.segment += 1
        self.v = 0.0

    def hold(self, pedal: float, duration_s: float, stop=None, record: bool = True) -> None:
        for _ in range(int(round(duration_s / self.dt_s))):
            v, a = self.plant.step(pedal, self.dt_s)
            self.t += self.dt_s
            self.v = v
            if record:
                self.rows.append((self.t, v, a, pedal, self.segment))
            if stop is not None and stop(v):
                return


def run_sweeps(plant: SweepPlant, p: CalibrationParams) -> CalibrationLog:
    """Drive the dyno-style sweeps of the module docstring and return the recorded log."""
    rec = _Recorder(plant, p.dt_s)
    rec.start()
    rec.hold(0.0, p.idle_time_s)
    v_idle = rec.v

    def approach() -> None:
        rec.hold(p.approach_pedal, p.max_sweep_s, stop=lambda v: v >= p.v_max_mps, record=False)

    for pos in p.accel_positions:
        rec.start()
        rec.hold(pos, p.max_sweep_s, stop=lambda v: v >= p.v_max_mps)
    rec.start()
    approach()
    rec.hold(0.0, p.max_sweep_s, stop=lambda v: v <= 1.05 * v_idle + 0.05)
    for pos in p.brake_positions:
        rec.start()
        approach()
        rec.hold(-pos, p.max_sweep_s, stop=lambda v: v <= 0.0)
    for pos in p.low_speed_brake_positions:
        rec.start()
        rec.hold(0.0, p.idle_time_s, record=False)
        rec.hold(-pos, p.max_sweep_s, stop=lambda v: v <= 0.0)
    arr = np.array(rec.rows, dtype=float)
    return CalibrationLog(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4].astype(int))


def read_log_csv(path: str | Path) -> CalibrationLog:
    """Read a recorded dyno-style log with columns ``t_s,v_mps,a_mps2,pedal`` (signed pedal).

    The pedal must be held constant during each sweep (samples within ``settle_s`` of a pedal
    change are discarded); a sweep ends where the pedal changes or the log has a gap > 1 s.
    """
    with open(path, newline="") as fh:
        rows = [(float(r["t_s"]), float(r["v_mps"]), float(r["a_mps2"]), float(r["pedal"]))
                for r in csv.DictReader(fh)]
    arr = np.array(rows, dtype=float)
    keep = np.all(np.isfinite(arr), axis=1)
    arr = arr[keep]
    brk = np.r_[False, (np.diff(arr[:, 3]) != 0) | (np.diff(arr[:, 0]) > 1.0)]
    return CalibrationLog(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], np.cumsum(brk))


def write_log_csv(log: CalibrationLog, path: str | Path) -> None:
    """Write a log in the format :func:`read_log_csv` reads."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("t_s", "v_mps", "a_mps2", "pedal"))
        for row in zip(log.t_s, log.v_mps, log.a_mps2, log.pedal):
            w.writerow(tuple(repr(float(x)) for x in row))


# -- classification --------------------------------------------------------------------------
def _pedal_changes(log: CalibrationLog, tolerance: float) -> np.ndarray:
    """Where the pedal changes (or a sweep starts): any change with ``tolerance`` 0 (held pedals of
    a dyno sweep), else a move of more than ``tolerance`` from the pedal of the last change (the
    continuously adjusted pedal of a recorded closed-loop drive)."""
    change = np.r_[True, (np.diff(log.pedal) != 0) | (np.diff(log.segment) != 0)]
    if tolerance <= 0.0:
        return change
    anchor = log.pedal[0] if log.pedal.size else 0.0
    for i in range(1, log.pedal.size):
        change[i] = bool(change[i] and (abs(log.pedal[i] - anchor) > tolerance or log.segment[i] != log.segment[i - 1]))
        if change[i]:
            anchor = log.pedal[i]
    return change


def _steady_mask(log: CalibrationLog, p: CalibrationParams, pedal_tolerance: float = 0.0) -> np.ndarray:
    """Samples at least ``settle_s`` after a pedal change / sweep start, moving, decimated."""
    n = log.t_s.size
    change = _pedal_changes(log, pedal_tolerance)
    last_change_t = np.maximum.accumulate(np.where(change, log.t_s, -np.inf))
    steady = (log.t_s - last_change_t >= p.settle_s) & (log.v_mps > p.v_stop_mps)
    bucket = np.floor(log.t_s / p.sample_period_s).astype(np.int64)
    first_in_bucket = np.r_[True, np.diff(bucket) != 0] if n else np.zeros(0, bool)
    return steady & first_in_bucket & np.isfinite(log.a_mps2) & np.isfinite(log.v_mps)


def estimate_idle_speed(log: CalibrationLog, p: CalibrationParams) -> float:
    """Steady creep speed with the pedals released (0 if the vehicle does not creep)."""
    m = ((log.pedal == 0) & (np.abs(log.a_mps2) < p.idle_accel_tol_mps2)
         & (log.v_mps > p.v_stop_mps) & (log.v_mps < p.idle_speed_max_mps))
    return float(np.median(log.v_mps[m])) if np.any(m) else 0.0


def classify(log: CalibrationLog, v_idle_mps: float, p: CalibrationParams,
             pedal_tolerance: float = 0.0) -> dict[str, np.ndarray]:
    """Boolean sample masks per map (and the coast line) - see module docstring."""
    steady = _steady_mask(log, p, pedal_tolerance)
    released = np.abs(log.pedal) <= pedal_tolerance if pedal_tolerance > 0.0 else log.pedal == 0
    above_idle = log.v_mps >= v_idle_mps
    return {
        "coast": steady & released,
        "accelerator": steady & (log.pedal >= 0),
        "brake": steady & (log.pedal <= 0) & above_idle,
        "low_speed": steady & (log.pedal <= 0) & ~above_idle,
    }


# -- fitting ---------------------------------------------------------------------------------
def _design(vn: np.ndarray, an: np.ndarray, order_v: int, order_a: int) -> np.ndarray:
    vp = vn[:, None] ** np.arange(order_v + 1)
    ap = an[:, None] ** np.arange(order_a + 1)
    return (vp[:, :, None] * ap[:, None, :]).reshape(vn.size, -1)


def _normalise(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return (x - 0.5 * (hi + lo)) / (0.5 * (hi - lo))


def fit_surface(name: str, v: np.ndarray, a: np.ndarray, target: np.ndarray, groups: np.ndarray,
                max_order: int, folds: int, orders_a: tuple[int, ...] | None = None):
    """Fit ``target(v, a)`` with the (order_v, order_a) of least cross-validated RMSE.

    ``groups`` (one label per sample, e.g. the sweep number) are held out together.
    Returns ``(PolySurfaceParams, FitReport)``.
    """
    if v.size < 4:
        raise ValueError(f"{name}: only {v.size} calibration samples")
    v_lo, v_hi = float(v.min()), float(v.max())
    a_lo, a_hi = float(a.min()), float(a.max())
    if v_hi - v_lo < 1e-6:
        v_hi = v_lo + 1.0
    if a_hi - a_lo < 1e-6:
        a_lo, a_hi = a_lo - 1.0, a_lo + 1.0
    vn, an = _normalise(v, v_lo, v_hi), _normalise(a, a_lo, a_hi)
    labels = np.unique(groups)
    if labels.size >= folds:
        fold = np.searchsorted(labels, groups) % folds
    else:  # too few sweeps to hold whole ones out: interleaved blocks of 20 samples
        fold = (np.arange(v.size) // 20) % folds
    # Per-fold Gram matrices of the largest design: every candidate order is then scored with
    # small (n_terms x n_terms) solves instead of refitting the samples.
    a_orders = orders_a if orders_a is not None else tuple(range(1, max_order + 1))
    max_a = max(a_orders)
    X_full = _design(vn, an, max_order, max_a)
    grams, rhs, yy, counts = [], [], [], []
    for k in range(folds):
        m = fold == k
        Xk, yk = X_full[m], target[m]
        grams.append(Xk.T @ Xk)
        rhs.append(Xk.T @ yk)
        yy.append(float(yk @ yk))
        counts.append(int(m.sum()))
    G_all, b_all = sum(grams), sum(rhs)
    best = None
    for order_v in range(1, max_order + 1):
        for order_a in a_orders:
            cols = np.array([i * (max_a + 1) + j for i in range(order_v + 1) for j in range(order_a + 1)])
            sq_err, count = 0.0, 0
            for k in range(folds):
                if counts[k] == 0 or v.size - counts[k] < cols.size:
                    continue
                G = (G_all - grams[k])[np.ix_(cols, cols)]
                b = (b_all - rhs[k])[cols]
                coef = np.linalg.lstsq(G, b, rcond=None)[0]
                Gt = grams[k][np.ix_(cols, cols)]
                sq_err += yy[k] - 2.0 * float(coef @ rhs[k][cols]) + float(coef @ Gt @ coef)
                count += counts[k]
            if count == 0:
                continue
            cv = math.sqrt(max(sq_err, 0.0) / count)
            if best is None or cv < best[0]:
                best = (cv, order_v, order_a)
    if best is None:
        raise ValueError(f"{name}: not enough samples for any polynomial order")
    cv, order_v, order_a = best
    X = _design(vn, an, order_v, order_a)
    coef, *_ = np.linalg.lstsq(X, target, rcond=None)
    rmse = float(np.sqrt(np.mean((X @ coef - target) ** 2)))
    params = PolySurfaceParams(order_v, order_a, v_lo, v_hi, a_lo, a_hi,
                               tuple(float(c) for c in coef), rmse, int(v.size))
    return params, FitReport(name, order_v, order_a, int(v.size), rmse, cv)


def fit_maps(log: CalibrationLog, p: CalibrationParams, vehicle: str, v_idle_mps: float | None = None,
             pedal_tolerance: float = 0.0,
             fallback: PedalMapParams | None = None) -> tuple[PedalMapParams, list[FitReport]]:
    """Classify the log and fit the coast line and the three maps (``pedal_tolerance``: see
    :func:`_pedal_changes`). A surface with too few samples raises ValueError, or with a
    ``fallback`` map keeps that map's surface (its report is named "<name> (kept)")."""
    v_idle = estimate_idle_speed(log, p) if v_idle_mps is None else v_idle_mps
    masks = classify(log, v_idle, p, pedal_tolerance)
    surfaces, reports = {}, []
    for name in ("coast", "accelerator", "brake", "low_speed"):
        m = masks[name]
        v, a = log.v_mps[m], log.a_mps2[m]
        # the coast line is a(v) (zero acceleration input); the maps are pedal travel(v, a)
        x_a, target, orders = (np.zeros(v.size), a, (0,)) if name == "coast" else (a, np.abs(log.pedal[m]), None)
        try:
            surfaces[name], rep = fit_surface(name, v, x_a, target, log.segment[m], p.max_order, p.folds, orders_a=orders)
        except ValueError:
            if fallback is None:
                raise
            surfaces[name] = getattr(fallback, name)  # too little of the drive in this region
            rep = FitReport(f"{name} (kept)", surfaces[name].order_v, surfaces[name].order_a, int(v.size), math.nan, math.nan)
        reports.append(rep)
    params = PedalMapParams(vehicle=vehicle, v_idle_mps=v_idle, hysteresis_v_mps=p.hysteresis_v_mps,
                            hysteresis_a_mps2=p.hysteresis_a_mps2, **surfaces)
    return params, reports


# -- map files (written with vilrt.toml_dump.to_toml) -----------------------------------------
def load_pedal_map(path: str | Path) -> PedalMapParams:
    """Build :class:`PedalMapParams` from a map file written by :func:`vilrt.toml_dump.to_toml` (the
    lead's config loader does the validating load; this is the plain constructor)."""
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    kwargs = {}
    for f in fields(PedalMapParams):
        if f.name not in data:
            continue
        value = data[f.name]
        if isinstance(value, dict):
            value = PolySurfaceParams(**{k: tuple(v) if isinstance(v, list) else v
                                         for k, v in value.items()})
        kwargs[f.name] = value
    return PedalMapParams(**kwargs)


def format_report(reports: list[FitReport], v_idle_mps: float) -> str:
    """Human-readable fit table (pedal-travel RMSE; the coast line's RMSE is in m/s^2)."""
    rows = [f"idle speed v_idle = {v_idle_mps:.3f} m/s",
            f"{'map':<12} {'order_v':>7} {'order_a':>7} {'samples':>8} {'rmse':>9} {'cv_rmse':>9}"]
    rows += [f"{r.name:<12} {r.order_v:>7} {r.order_a:>7} {r.n_samples:>8} {r.rmse:>9.4f} "
             f"{r.cv_rmse:>9.4f}" for r in reports]
    return "\n".join(rows)
