"""The paper's run metrics from a vilrt recording (MCAP), as a table, as JSON and as PNG plots.

API: ``run = load_run(path)`` (numpy arrays per topic), ``m = metrics(run)`` (a :class:`Metrics`
dataclass, ``m.to_dict()`` for JSON), ``render_table(m)`` (a rich renderable), ``plot(run, out_dir)``
(PNG paths). ``vilrt report RUN.mcap`` wires them together.

Definitions (paper section "VIL experimental results for energy efficiency and traffic flow" and
its tables VILcomparisonmazda ... uddscomparison_nissan). Time ``t_s`` is a record's ``t_ns``
relative to the first message of the recording.

- *Driving window*: from the first to the last ``ego.state`` sample with ``v >= 0.1 m/s``. Every
  metric of the run is computed over this window, so idling on the bench before the start and
  after the end of the drive is not scored (stops inside the drive are). The paper scores its
  runs from start to the completed laps; it does not say how the bench idle is treated: our choice.
- *Travel time* [s]: the length of the driving window (paper tables "Travel Time", shown m' s").
- *Distance* [m]: integral of the ego speed over time (trapezoid over ``ego.state``, speed clipped
  at 0). Chosen over differences of ``s_m`` because it is immune to the track's wrap-around and to
  an estimator restart.
- *Average headway* [s]: the sample mean of ``T = gap / v`` over the gap samples in the window
  where ``v >= 0.1 m/s``; samples below are discarded "to avoid the singularity" (paper, start of
  the results section). The gap is the simulation's bumper-to-bumper gap to the preceding vehicle
  (``sim.surroundings`` where ``has_leader`` and ``fresh``: a stale link's gap is outdated;
  fallback ``planner.plan.gap_m``), sampled at its own 10 Hz; ``v`` is the ego speed
  (``ego.state``, fallback ``plant.truth``) linearly interpolated to the gap sample's time.
- *Mean gap* / *max gap* [m]: mean and maximum of the same gap samples, all speeds included.
- *Net fuel* [L] (ICEV) / *net energy* [kWh] (EV): increase of the OBD estimate (``energy.fuel_l``,
  paper eqs. fuelest, mafcorrdef; ``energy.battery_kwh``, paper eq. ebattery, discharge plus the
  negative regen) over the window, both cumulative series linearly interpolated at the window's
  ends. A restarted obdlogger starts its integrators from 0 again (its ``samples`` counter
  drops); the segments are joined end to start, so only the energy while it was down is lost.
  Which of the two is reported follows ``experiment.vehicle`` of the embedded config, or, without
  one, whichever series is non-zero.
- *Energy economy*: net fuel per distance [L/100 km] or net energy per distance [kWh/km].
- *E-stop*: number of operational latches in the recording (distinct latch times; the
  supervisor's "shutdown" latch at the end of a run is not counted), total latched time (sample-and-hold of ``estop.latched`` up to
  the end of the recording) and each latch's time, reason and source.
- *Estimate vs truth* (bench only, when ``plant.truth`` is recorded): the net OBD estimate minus
  the net simulated truth (``plant.truth.fuel_l`` / ``battery_kwh``) over the same window, in
  absolute and in percent of the truth (paper table fuelval compares the same way).
- *Laps* (optional): when the embedded config has a ``[track]`` table (``lap_length_m``, or
  ``straight_length_m`` and ``uturn_length_m`` as in ``etc/sim_server.toml``: lap = 2 (straight +
  U-turn)), or the caller gives ``lap_length_m``, lap k is the window in which the distance
  driven goes from (k-1) L to k L, counted from the start of the driving window; the last lap is
  marked incomplete when it is shorter. Each lap gets the same window metrics as the run (the
  paper discards lap 1 of the microsimulation and scores laps 2-6 together: add them up).

Missing topics never fail a report: a metric that cannot be computed is ``None`` and
``Metrics.missing`` says which input was absent.
"""

from __future__ import annotations

import json
import logging
import math
import tomllib
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from rich.console import Group
from rich.table import Table
from rich.text import Text

from vilrt.analysis.recording import read_messages, read_metadata
from vilrt.energy.fuel import FuelModelParams
from vilrt.formatting import value_or_dash

log = logging.getLogger(__name__)

MOVING_MPS = 0.1  # paper: "data with a velocity below 0.1 m/s is discarded"
MCAP_MAGIC = b"\x89MCAP0\r\n"

# The fields the report reads, per topic (every other topic and field is skipped).
FIELDS: dict[str, tuple[str, ...]] = {
    "ego.state": ("s_m", "v_mps", "a_mps2", "valid"),
    "plant.truth": ("s_m", "v_mps", "fuel_l", "battery_kwh"),
    "planner.plan": ("gap_m", "pv_v_mps", "a_d_mps2", "v_d_mps", "controller", "mode", "flags"),
    "sim.surroundings": ("fresh", "has_leader", "gap_m", "pv_v_mps"),
    "energy": ("fuel_l", "fuel_rate_lph", "battery_kwh", "battery_out_kwh", "regen_kwh", "power_kw", "samples"),
    "estop": ("latched", "latch_count", "latched_t_ns", "reason", "source"),
}
STRING_FIELDS = frozenset({"controller", "mode", "reason", "source"})


class RecordingError(Exception):
    """The file is missing, unreadable, not an MCAP recording, or holds no messages."""


# ---------------------------------------------------------------------------------------------
# Loading


@dataclass(frozen=True)
class RunData:
    """The topics a report needs, as columns: ``topics[name][field]`` numpy arrays plus ``"t_s"``.

    Strings are object arrays, JSON nulls (NaN on the writer's side) are NaN, a field absent from
    a message is NaN. ``counts`` has the message count of every topic in the file.
    """

    path: Path
    t0_ns: int
    end_s: float  # last message time of any topic
    topics: dict[str, dict[str, np.ndarray]]
    counts: dict[str, int]
    config: dict  # the embedded runtime config, parsed ({} when absent or unparsable)
    metadata: dict[str, dict[str, str]]
    complete: bool  # the file was finished (closing magic); False when cut short by a crash

    def has(self, topic: str) -> bool:
        return topic in self.topics and len(self.topics[topic]["t_s"]) > 0


def _check_file(path: Path) -> bool:
    """RecordingError unless ``path`` starts like an MCAP file; True if it also ends like one
    (a finished file), False if it was cut short (crash, power cut, still being written)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(MCAP_MAGIC))
            fh.seek(max(0, path.stat().st_size - len(MCAP_MAGIC)))
            tail = fh.read()
    except FileNotFoundError:
        raise RecordingError(f"no such recording: {path}") from None
    except IsADirectoryError:
        raise RecordingError(f"{path} is a directory, not a recording") from None
    except OSError as exc:
        raise RecordingError(f"cannot read {path}: {exc.strerror}") from None
    if not head:
        raise RecordingError(f"{path} is empty (0 bytes)")
    if head != MCAP_MAGIC:
        raise RecordingError(f"{path} is not an MCAP recording (bad magic bytes)")
    return tail == MCAP_MAGIC and path.stat().st_size > len(MCAP_MAGIC)


def _column(values: list, name: str) -> np.ndarray:
    if name in STRING_FIELDS:
        return np.array(["" if v is None else str(v) for v in values], dtype=object)
    return np.array([math.nan if v is None else v for v in values], dtype=float)


def load_run(path: Path | str) -> RunData:
    """Read a recording (possibly cut short by a crash) into columns; RecordingError if unusable."""
    path = Path(path)
    complete = _check_file(path)
    rows: dict[str, list[tuple]] = {topic: [] for topic in FIELDS}
    counts: Counter[str] = Counter()
    t_first, t_last = None, None
    for topic, log_time, msg in read_messages(path):
        counts[topic] += 1
        t_first = log_time if t_first is None else min(t_first, log_time)
        t_last = log_time if t_last is None else max(t_last, log_time)
        fields = FIELDS.get(topic)
        if fields is not None:
            rows[topic].append((log_time, *(msg.get(f) for f in fields)))
    if t_first is None:
        raise RecordingError(f"{path} holds no messages (empty or cut short before the first flush)")
    topics = {}
    for topic, fields in FIELDS.items():
        cols = list(zip(*rows[topic])) if rows[topic] else [[] for _ in range(len(fields) + 1)]
        data = {"t_s": (np.array(cols[0], dtype=np.int64) - t_first) * 1e-9}
        data.update({f: _column(list(c), f) for f, c in zip(fields, cols[1:])})
        order = np.argsort(data["t_s"], kind="stable")
        topics[topic] = {k: v[order] for k, v in data.items()}
    metadata = read_metadata(path)
    return RunData(path, t_first, (t_last - t_first) * 1e-9, topics, dict(counts),
                   _effective_config(metadata.get("vilrt", {})), metadata, complete)


def _effective_config(meta: dict[str, str]) -> dict:
    """The embedded config file, with what the recorder says was in effect on top of it: the
    experiment after command-line overrides, and the track's lap length."""
    try:
        config = tomllib.loads(meta["config"]) if meta.get("config") else {}
    except tomllib.TOMLDecodeError as exc:
        log.warning("the recording's embedded config is not valid TOML (%s): metrics without it", exc)
        config = {}
    try:
        if "experiment" in meta:
            config["experiment"] = json.loads(meta["experiment"])
        if "lap_length_m" in meta:
            config["track"] = {"lap_length_m": float(meta["lap_length_m"])}
    except ValueError as exc:
        log.warning("the recording's experiment or lap length metadata is unreadable (%s): ignored", exc)
    return config


def lap_length_from_config(config: dict) -> float | None:
    """Lap length [m] from a ``[track]`` table (top level or one level down, e.g. [simserver.track])."""
    tables = [config.get("track")] + [v.get("track") for v in config.values() if isinstance(v, dict)]
    for track in tables:
        if not isinstance(track, dict):
            continue
        if isinstance(track.get("lap_length_m"), (int, float)):
            return float(track["lap_length_m"])
        straight, uturn = track.get("straight_length_m"), track.get("uturn_length_m")
        if isinstance(straight, (int, float)) and isinstance(uturn, (int, float)):
            return 2.0 * (straight + uturn)  # two straights and two U-turns (vilrt.sim.track)
    return None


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
                   lap_m, n_estop, estop_s, events, truth, tuple(missing))


# ---------------------------------------------------------------------------------------------
# Table


def format_duration(seconds: float) -> str:
    """The paper's travel-time format: 9' 20"."""
    total = int(round(seconds))
    return f"{total // 60}' {total % 60:02d}\""


def _rows(w: WindowMetrics, kind: str | None) -> list[tuple[str, str]]:
    rows = [("Travel Time", format_duration(w.travel_time_s)),
            ("Avg. Headway [s]", value_or_dash(w.avg_headway_s, ".2f", dash="—")),
            ("Mean Gap [m]", value_or_dash(w.mean_gap_m, ".1f", dash="—")),
            ("Max. Gap [m]", value_or_dash(w.max_gap_m, ".1f", dash="—"))]
    if kind == "ev":
        rows += [("Net Energy [kWh]", value_or_dash(w.net_energy_kwh, ".3f", dash="—")), ("Economy [kWh/km]", value_or_dash(w.energy_kwh_per_km, ".3f", dash="—"))]
    else:
        rows += [("Net Fuel [L]", value_or_dash(w.net_fuel_l, ".3f", dash="—")), ("Economy [L/100 km]", value_or_dash(w.fuel_l_per_100km, ".2f", dash="—"))]
    rows += [("Distance [km]", value_or_dash(None if w.distance_m is None else w.distance_m / 1000, ".3f", dash="—"))]
    return rows


def render_table(m: Metrics) -> Group:
    """The run's metrics like the paper's tables, a per-lap table, and what was missing."""
    title = " · ".join(x for x in (m.controller, m.vehicle, m.scenario) if x) or "run"
    main = Table(title=f"vilrt report: {title}", show_header=True, header_style="bold")
    main.add_column("metric")
    main.add_column("value", justify="right")
    rows: list[tuple[str, str]] = []
    if m.run is not None:
        rows += _rows(m.run, m.vehicle)
        rows += [("Avg. Speed [m/s]", value_or_dash(m.run.avg_speed_mps, ".2f", dash="—")),
                 ("Headway samples (discarded v<0.1)", f"{m.run.headway_samples} ({m.run.headway_discarded})")]
        if m.vehicle == "ev":
            rows.append(("Battery out / regen [kWh]", f"{value_or_dash(m.run.battery_out_kwh, '.3f', dash='—')} / {value_or_dash(m.run.regen_kwh, '.3f', dash='—')}"))
    rows += [("E-stop latches", "—" if m.estop_latches is None else str(m.estop_latches)),
             ("E-stop latched [s]", value_or_dash(m.estop_latched_s, ".1f", dash="—"))]
    if m.truth is not None:
        unit = "L" if m.truth.quantity == "fuel_l" else "kWh"
        rows.append((f"OBD estimate vs truth [{unit}]", f"{m.truth.estimate:.3f} vs {m.truth.truth:.3f} "
                     f"({m.truth.error:+.3f}, {value_or_dash(m.truth.error_pct, '+.1f', dash='—')} %)"))
    rows.append(("Recording", f"{m.duration_s:.1f} s, {'complete' if m.complete else 'INCOMPLETE (cut short)'}"))
    for name, value in rows:
        main.add_row(Text(name), Text(value))
    parts: list = [main]
    if m.laps:
        laps = Table(title=f"laps ({m.lap_length_m:.0f} m)", header_style="bold")
        laps.add_column("metric")
        for i, lap in enumerate(m.laps, 1):
            laps.add_column(f"lap {i}" + ("" if lap.complete else " (part)"), justify="right")
        names = [name for name, _ in _rows(m.laps[0], m.vehicle)]
        values = [[v for _, v in _rows(lap, m.vehicle)] for lap in m.laps]
        for r, name in enumerate(names):
            laps.add_row(Text(name), *(Text(col[r]) for col in values))
        parts.append(laps)
    for event in m.estop_events:
        parts.append(Text(f"e-stop at {event.t_s:.1f} s: {event.reason} ({event.source})", style="red"))
    for item in m.missing:
        parts.append(Text(f"missing: {item}", style="yellow"))
    return Group(*parts)


# ---------------------------------------------------------------------------------------------
# Plots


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
