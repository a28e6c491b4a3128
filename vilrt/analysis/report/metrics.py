"""The signals derived from a run (speed, distance, gap, energy, laps) and the paper's metrics
over the driving window and each lap (definitions: the package docstring)."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np

from vilrt.analysis.report.load import RunData, lap_length_from_config

MOVING_MPS = 0.1  # paper: "data with a velocity below 0.1 m/s is discarded"


# ---------------------------------------------------------------------------------------------
# Derived series


@dataclass(frozen=True)
class Series:
    """One signal over time (sorted ``t_s``, finite ``y``), and where it came from."""

    t_s: np.ndarray
    y: np.ndarray
    source: str

    def at(self, t_s: float | np.ndarray) -> float | np.ndarray:
        return np.interp(t_s, self.t_s, self.y)


def _finite(t_s: np.ndarray, y: np.ndarray, source: str, keep: np.ndarray | None = None) -> Series | None:
    ok = np.isfinite(y) & np.isfinite(t_s)
    if keep is not None:
        ok &= keep
    return Series(t_s[ok], y[ok], source) if ok.any() else None


def ego_speed(run: RunData) -> Series | None:
    """Ego speed [m/s]: the estimator's ``ego.state`` (valid samples), else the bench truth."""
    if run.has("ego.state"):
        ego = run.topics["ego.state"]
        found = _finite(ego["t_s"], ego["v_mps"], "ego.state", ego["valid"] == 1)
        if found is not None:
            return found
    if run.has("plant.truth"):
        truth = run.topics["plant.truth"]
        return _finite(truth["t_s"], truth["v_mps"], "plant.truth")
    return None


def gap(run: RunData) -> Series | None:
    """Gap to the preceding vehicle [m]: ``sim.surroundings`` with a fresh leader, else the plan's gap."""
    if run.has("sim.surroundings"):
        sur = run.topics["sim.surroundings"]
        found = _finite(sur["t_s"], sur["gap_m"], "sim.surroundings", (sur["has_leader"] == 1) & (sur["fresh"] == 1))
        if found is not None:
            return found
    if run.has("planner.plan"):
        plan = run.topics["planner.plan"]
        return _finite(plan["t_s"], plan["gap_m"], "planner.plan")
    return None


def pv_speed(run: RunData) -> Series | None:
    """Speed of the preceding vehicle [m/s] (for the speed plot)."""
    for topic, keep in (("sim.surroundings", "has_leader"), ("planner.plan", None)):
        if run.has(topic):
            data = run.topics[topic]
            found = _finite(data["t_s"], data["pv_v_mps"], topic, None if keep is None else data[keep] == 1)
            if found is not None:
                return found
    return None


def distance(speed: Series) -> Series:
    """Distance driven [m]: trapezoidal integral of the (non-negative) speed."""
    v = np.maximum(speed.y, 0.0)
    steps = 0.5 * (v[1:] + v[:-1]) * np.diff(speed.t_s)
    return Series(speed.t_s, np.concatenate(([0.0], np.cumsum(steps))), speed.source)


def join_restarts(values: np.ndarray, counter: np.ndarray) -> np.ndarray:
    """A cumulative series made continuous across integrator restarts (``counter`` drops): each
    new segment, which starts from 0 again, is shifted by the last value before the restart."""
    restart = np.flatnonzero(np.diff(counter) < 0) + 1
    offset = np.zeros_like(values)
    offset[restart] = values[restart - 1]
    return values + np.cumsum(offset)


def energy_series(run: RunData, column: str) -> Series | None:
    """A cumulative OBD estimate of ``energy`` (``fuel_l`` [L], ``battery_kwh``, ``battery_out_kwh``,
    ``regen_kwh`` [kWh]), joined across obdlogger restarts."""
    if not run.has("energy"):
        return None
    e = run.topics["energy"]
    ok = np.isfinite(e[column])
    if not ok.any():
        return None
    counter = np.where(np.isfinite(e["samples"]), e["samples"], 0.0)
    return Series(e["t_s"][ok], join_restarts(e[column][ok], counter[ok]), "energy")


def truth_series(run: RunData, column: str) -> Series | None:
    """The simulated car's true cumulative ``fuel_l`` [L] or ``battery_kwh`` [kWh] (bench only)."""
    if not run.has("plant.truth"):
        return None
    truth = run.topics["plant.truth"]
    return _finite(truth["t_s"], truth[column], "plant.truth")


def vehicle_kind(run: RunData) -> str | None:
    """"icev" or "ev": the embedded config's experiment.vehicle, else the non-zero energy series."""
    vehicle = run.config.get("experiment", {}).get("vehicle")
    if vehicle in ("icev", "ev"):
        return vehicle
    if not run.has("energy"):
        return None
    e = run.topics["energy"]
    battery_used = np.nanmax(np.abs(np.concatenate((e["battery_kwh"], e["power_kw"], [0.0])))) > 0
    fuel_used = np.nanmax(np.concatenate((e["fuel_l"], [0.0]))) > 0
    return "ev" if battery_used and not fuel_used else "icev"


def driving_window(speed: Series) -> tuple[float, float]:
    """First and last time the ego moved (v >= 0.1 m/s); the whole series if it never did."""
    moving = np.flatnonzero(speed.y >= MOVING_MPS)
    if moving.size == 0:
        return float(speed.t_s[0]), float(speed.t_s[0])
    return float(speed.t_s[moving[0]]), float(speed.t_s[moving[-1]])


def lap_bounds(dist: Series, start_s: float, end_s: float, lap_m: float) -> list[tuple[float, float, bool]]:
    """(start, end, complete) of each lap in the window: lap k ends when the distance driven since
    ``start_s`` reaches k * ``lap_m``; a remainder longer than 1 m is an incomplete last lap."""
    d0 = float(dist.at(start_s))
    driven = float(dist.at(end_s)) - d0
    n_full = int(driven // lap_m)
    ends = [float(t) for t in time_at_distance(dist, d0 + lap_m * np.arange(1, n_full + 1))] if n_full else []
    starts = [start_s] + ends
    if driven - n_full * lap_m > 1.0:
        ends.append(end_s)
    return [(a, b, i < n_full) for i, (a, b) in enumerate(zip(starts, ends))]


def time_at_distance(dist: Series, d_m: np.ndarray) -> np.ndarray:
    """First time the distance driven reaches each of ``d_m`` (linear between samples)."""
    idx = np.clip(np.searchsorted(dist.y, d_m, side="left"), 1, len(dist.y) - 1)
    d0, d1 = dist.y[idx - 1], dist.y[idx]
    t0, t1 = dist.t_s[idx - 1], dist.t_s[idx]
    frac = np.where(d1 > d0, (d_m - d0) / np.where(d1 > d0, d1 - d0, 1.0), 1.0)
    return t0 + np.clip(frac, 0.0, 1.0) * (t1 - t0)


# ---------------------------------------------------------------------------------------------
# Metrics


@dataclass(frozen=True)
class WindowMetrics:
    """The paper's table rows over one time window (the whole drive, or one lap)."""

    start_s: float
    end_s: float
    travel_time_s: float
    distance_m: float | None
    avg_speed_mps: float | None
    avg_headway_s: float | None
    headway_samples: int
    headway_discarded: int  # gap samples with v < 0.1 m/s
    mean_gap_m: float | None
    max_gap_m: float | None
    net_fuel_l: float | None
    net_energy_kwh: float | None
    battery_out_kwh: float | None
    regen_kwh: float | None
    fuel_l_per_100km: float | None
    energy_kwh_per_km: float | None
    complete: bool = True  # False for the last, unfinished lap

    def to_dict(self) -> dict:
        """JSON-ready (NaN and inf become None)."""
        return _json_clean(asdict(self))


@dataclass(frozen=True)
class EstopEvent:
    t_s: float
    reason: str
    source: str


@dataclass(frozen=True)
class TruthComparison:
    """Net OBD estimate against the bench truth over the driving window."""

    quantity: str  # "fuel_l" or "energy_kwh"
    estimate: float
    truth: float
    error: float  # estimate - truth
    error_pct: float | None


@dataclass(frozen=True)
class Metrics:
    recording: str
    complete: bool
    duration_s: float
    vehicle: str | None
    controller: str | None
    scenario: str | None
    speed_source: str | None
    gap_source: str | None
    run: WindowMetrics | None
    laps: tuple[WindowMetrics, ...]
    lap_length_m: float | None
    estop_latches: int | None
    estop_latched_s: float | None
    estop_events: tuple[EstopEvent, ...]
    truth: TruthComparison | None
    missing: tuple[str, ...] = field(default=())
    ended: str | None = None  # "scenario" | "cap" | "early" (`how_it_ended`); None: not known

    def to_dict(self) -> dict:
        """JSON-ready (NaN and inf become None)."""
        return _json_clean(asdict(self))


def _json_clean(value):
    if isinstance(value, dict):
        return {k: _json_clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _net(series: Series | None, start_s: float, end_s: float) -> float | None:
    return None if series is None else float(series.at(end_s) - series.at(start_s))


def _per(value: float | None, dist_m: float | None, per_m: float) -> float | None:
    if value is None or dist_m is None or dist_m < 1.0:
        return None
    return value / dist_m * per_m


@dataclass(frozen=True)
class _Inputs:
    """The series every window is scored from, derived once per run."""

    speed: Series | None
    dist: Series | None
    gap: Series | None
    kind: str | None
    energy: dict[str, Series | None]  # energy_series by column name

    def net(self, column: str, start_s: float, end_s: float) -> float | None:
        return _net(self.energy.get(column), start_s, end_s)


def _window(inp: _Inputs, start_s: float, end_s: float, complete: bool = True) -> WindowMetrics:
    dist_m = _net(inp.dist, start_s, end_s)
    travel = end_s - start_s
    headway, n_head, n_discarded, mean_gap, max_gap = None, 0, 0, None, None
    if inp.gap is not None:
        inside = (inp.gap.t_s >= start_s) & (inp.gap.t_s <= end_s)
        g, tg = inp.gap.y[inside], inp.gap.t_s[inside]
        if g.size:
            mean_gap, max_gap = float(g.mean()), float(g.max())
            if inp.speed is not None:
                v = inp.speed.at(tg)
                moving = v >= MOVING_MPS
                n_head, n_discarded = int(moving.sum()), int((~moving).sum())
                headway = float(np.mean(g[moving] / v[moving])) if n_head else None  # T = Δs / v
    ev = inp.kind == "ev"
    fuel = inp.net("fuel_l", start_s, end_s) if inp.kind == "icev" else None
    energy = inp.net("battery_kwh", start_s, end_s) if ev else None
    out_kwh = inp.net("battery_out_kwh", start_s, end_s) if ev else None
    regen = inp.net("regen_kwh", start_s, end_s) if ev else None
    return WindowMetrics(start_s, end_s, travel, dist_m, dist_m / travel if dist_m is not None and travel > 0 else None,
                         headway, n_head, n_discarded, mean_gap, max_gap, fuel, energy, out_kwh, regen,
                         _per(fuel, dist_m, 100_000.0), _per(energy, dist_m, 1000.0), complete)


def _estop(run: RunData) -> tuple[int | None, float | None, tuple[EstopEvent, ...]]:
    """Operational latches only: the supervisor's own "shutdown: ..." latch at the end of every
    run is not an e-stop event of the drive."""
    if not run.has("estop"):
        return None, None, ()
    e = run.topics["estop"]
    shutdown = np.array([str(r).startswith("shutdown") for r in e["reason"]], dtype=bool)
    latched = (e["latched"] == 1) & ~shutdown
    held = np.diff(np.append(e["t_s"], max(run.end_s, e["t_s"][-1])))
    events, seen = [], set()
    for i in np.flatnonzero(latched):
        key = e["latched_t_ns"][i]
        if key not in seen:
            seen.add(key)
            t = (key - run.t0_ns) * 1e-9 if np.isfinite(key) else e["t_s"][i]
            events.append(EstopEvent(float(t), e["reason"][i], e["source"][i]))
    n = len(events)
    return n, float(np.sum(held[latched])), tuple(events)


def _truth(run: RunData, inp: _Inputs, start_s: float, end_s: float) -> TruthComparison | None:
    column = "fuel_l" if inp.kind == "icev" else "battery_kwh"
    truth, estimate = _net(truth_series(run, column), start_s, end_s), inp.net(column, start_s, end_s)
    if truth is None or estimate is None:
        return None
    error = estimate - truth
    return TruthComparison("fuel_l" if column == "fuel_l" else "energy_kwh", estimate, truth, error,
                           100.0 * error / truth if abs(truth) > 1e-12 else None)


def _controller(run: RunData) -> str | None:
    if run.has("planner.plan"):
        names = [c for c in run.topics["planner.plan"]["controller"] if c]
        if names:
            return Counter(names).most_common(1)[0][0]
    return run.config.get("experiment", {}).get("controller")


CAP_SLACK_S = 2.0  # a recording starts up to this long after its run (the recorder's start in real time)


def duration_cap_s(run: RunData) -> float | None:
    """The run's `--duration` cap from its `vilrt.inputs` metadata (None: uncapped or not recorded)."""
    value = run.metadata.get("vilrt.inputs", {}).get("duration_s", "")
    try:
        return float(value) if value else None
    except ValueError:
        return None


def how_it_ended(run: RunData) -> str | None:
    """"scenario" when the simulation server reported its scenario finished, "cap" when the
    recording reaches the run's `--duration` cap, else "early" (stopped by the operator or a
    signal, given up, or its supervisor killed; a recording that does not say its cap or its
    scenario: None)."""
    if run.has("sim.server") and (run.topics["sim.server"]["finished"] == 1).any():
        return "scenario"
    cap = duration_cap_s(run)
    if cap is not None and run.end_s >= cap - CAP_SLACK_S:
        return "cap"
    return "early" if cap is not None or run.has("sim.server") else None


def metrics(run: RunData, lap_length_m: float | None = None) -> Metrics:
    """Every metric of the module docstring; ``lap_length_m`` overrides the config's track."""
    missing = [f"{t} (no messages)" for t in ("ego.state", "sim.surroundings", "energy", "estop") if not run.has(t)]
    speed = ego_speed(run)
    kind = vehicle_kind(run)
    inp = _Inputs(speed, distance(speed) if speed is not None else None, gap(run), kind,
                  {c: energy_series(run, c) for c in ("fuel_l", "battery_kwh", "battery_out_kwh", "regen_kwh")})
    if speed is None:
        missing.append("ego speed: no travel time, distance, headway or laps")
    if inp.gap is None:
        missing.append("gap to a preceding vehicle: no headway or gap metrics")
    if kind is None or inp.energy["fuel_l" if kind == "icev" else "battery_kwh"] is None:
        missing.append("energy data: no net fuel / energy")
    lap_m = lap_length_m if lap_length_m is not None else lap_length_from_config(run.config)
    run_window, laps, truth = None, (), None
    if speed is not None:
        start_s, end_s = driving_window(speed)
        run_window = _window(inp, start_s, end_s)
        if lap_m is not None and lap_m > 0:
            laps = tuple(_window(inp, a, b, done) for a, b, done in lap_bounds(inp.dist, start_s, end_s, lap_m))
        truth = _truth(run, inp, start_s, end_s) if kind is not None else None
    n_estop, estop_s, events = _estop(run)
    exp = run.config.get("experiment", {})
    return Metrics(str(run.path), run.complete, run.end_s, kind, _controller(run), exp.get("scenario"),
                   speed.source if speed else None, inp.gap.source if inp.gap else None, run_window, laps,
                   lap_m, n_estop, estop_s, events, truth, tuple(missing), how_it_ended(run))
