"""What a recording holds for each calibration, as the fits take it.

- pedals: ``ego.state`` (estimated speed and acceleration) joined on ``t_ns`` with the pedal the
  low level commanded that cycle (``lowlevel.status``), one segment per recording; samples with a
  non-finite value are dropped.
- fuel: ``obd.samples`` MAF, commanded lambda, short / long term trims turned into
  :class:`vilrt.energy.fuel.FuelRow` (sample and hold, as the OBD logger does), and the fuel
  burnt according to ``plant.truth`` when the recording has it (the bench's known volume).
- battery: the Leaf EV-CAN pseudo-PIDs on ``obd.samples`` (voltage, current, SOC), sample and hold
  on each current sample.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np

from vilrt.analysis.recording import read_messages, read_metadata
from vilrt.control.calibration import CalibrationLog
from vilrt.energy.fuel import FuelRow, FuelRowAssembler

log = logging.getLogger(__name__)


class DriveDataError(ValueError):
    """A recording is unreadable or lacks the topics a calibration needs."""


def recorded_messages(path: Path, topics: set[str]):
    """(topic, log time [ns], record) of `topics` in a recording; DriveDataError with `vilrt report`'s
    message when it is missing, empty or not MCAP, and a warning when it was read only up to damage
    or a cut (crash)."""
    from vilrt.analysis.report.load import RecordingError, _check_file  # the report's checks of the file

    def damaged(exc: Exception) -> None:
        log.warning("WARNING: %s is damaged or cut short (%s%s): read only up to the damage", path,
                    type(exc).__name__, f": {exc}" if str(exc) else "")

    try:
        _check_file(Path(path))
        yield from ((topic, t, r) for topic, t, r in read_messages(path, decode=topics, damaged=damaged)
                    if topic in topics)
    except RecordingError as exc:
        raise DriveDataError(str(exc)) from None
    except OSError as exc:
        raise DriveDataError(f"cannot read {path}: {exc.strerror or exc}") from None


def _number(value) -> float:
    return math.nan if value is None else float(value)


def recorded_vehicles(paths: list[Path]) -> dict[Path, str | None]:
    """The ``experiment.vehicle`` each recording ran (its "vilrt" metadata: the experiment in
    effect), None where it names none."""
    vehicles = {}
    for path in paths:
        try:
            experiment = json.loads(read_metadata(path).get("vilrt", {}).get("experiment", "{}"))
        except ValueError:
            experiment = {}
        vehicles[path] = experiment.get("vehicle") if isinstance(experiment, dict) else None
    return vehicles


def pedal_log(paths: list[Path]) -> CalibrationLog:
    """``ego.state`` and the commanded pedal of the recordings as one log (a segment per recording)."""
    rows = []
    for k, path in enumerate(paths):
        state: dict[int, tuple[float, float]] = {}
        pedal: dict[int, float] = {}
        for topic, t_ns, r in recorded_messages(path, {"ego.state", "lowlevel.status"}):
            if topic == "ego.state":
                state[t_ns] = (_number(r["v_mps"]), _number(r["a_mps2"]))
            else:
                pedal[t_ns] = _number(r["pedal"])
        rows += [(t_ns * 1e-9, v, a, pedal[t_ns], k) for t_ns, (v, a) in sorted(state.items()) if t_ns in pedal]
    arr = np.array(rows, dtype=float).reshape(-1, 5)
    arr = arr[np.all(np.isfinite(arr), axis=1)]
    if len(arr) == 0:
        raise DriveDataError(f"{', '.join(map(str, paths))}: no ego.state records with a speed and acceleration "
                             "and a lowlevel.status pedal of the same cycle")
    return CalibrationLog(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4].astype(int))


def fuel_rows(paths: list[Path]) -> tuple[list[FuelRow], float]:
    """OBD fuel rows of the recordings and the fuel burnt by the bench car (NaN without plant.truth)."""
    rows: list[FuelRow] = []
    burnt = 0.0
    have_truth = False
    for path in paths:
        assembler = FuelRowAssembler()
        fuel = []
        for topic, t_ns, r in recorded_messages(path, {"obd.samples", "plant.truth"}):
            if topic == "plant.truth":
                fuel.append(_number(r["fuel_l"]))
                continue
            row = assembler.add(t_ns * 1e-9, str(r["name"]), _number(r["value"]))
            if row is not None:
                rows.append(row)
        fuel = np.array(fuel)[np.isfinite(fuel)] if fuel else np.zeros(0)
        if fuel.size:
            have_truth = True
            burnt += float(fuel[-1] - fuel[0])
    if not rows:
        raise DriveDataError(f"{', '.join(map(str, paths))}: no OBD MAF samples (an ICEV drive with the obdlogger running?)")
    return rows, burnt if have_truth else math.nan


def battery_series(paths: list[Path]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, voltage, current, SOC) of the Leaf EV-CAN samples, one row per current sample."""
    rows = []
    for path in paths:
        latest = {"voltage_v": math.nan, "soc_pct": math.nan}
        for _, t_ns, r in recorded_messages(path, {"obd.samples"}):
            name, value = str(r["name"]), _number(r["value"])
            if name in latest:
                latest[name] = value
            elif name == "current_a":
                rows.append((t_ns * 1e-9, latest["voltage_v"], value, latest["soc_pct"]))
    arr = np.array(rows, dtype=float).reshape(-1, 4)
    arr = arr[np.all(np.isfinite(arr), axis=1)]
    if len(arr) < 3:
        raise DriveDataError(f"{', '.join(map(str, paths))}: no EV-CAN voltage / current / SOC (an EV drive?)")
    return arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3]
