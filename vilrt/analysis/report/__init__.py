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

- *How the run ended* (``Metrics.ended``): at its scenario's end (``sim.server.finished``), at its
  ``--duration`` cap (``vilrt.inputs`` metadata), or early (stopped, given up, its supervisor
  killed: a recording the recorder closed cleanly is still complete).

Missing topics never fail a report: a metric that cannot be computed is ``None`` and
``Metrics.missing`` says which input was absent.
"""

# The functions `metrics` and `plot` shadow their modules as attributes of this package: import
# from the modules with `from vilrt.analysis.report.metrics import ...`.
from vilrt.analysis.report.load import (FIELDS, MCAP_MAGIC, STRING_FIELDS, RecordingError, RunData,
                                        lap_length_from_config, load_run)
from vilrt.analysis.report.metrics import (MOVING_MPS, EstopEvent, Metrics, Series, TruthComparison, WindowMetrics,
                                           distance, driving_window, ego_speed, energy_series, gap, join_restarts,
                                           lap_bounds, metrics, pv_speed, time_at_distance, truth_series, vehicle_kind)
from vilrt.analysis.report.plot import energy_rate, plot
from vilrt.analysis.report.render import format_duration, render_table

__all__ = ["FIELDS", "MCAP_MAGIC", "MOVING_MPS", "STRING_FIELDS", "EstopEvent", "Metrics", "RecordingError", "RunData",
           "Series", "TruthComparison", "WindowMetrics", "distance", "driving_window", "ego_speed", "energy_rate",
           "energy_series", "format_duration", "gap", "join_restarts", "lap_bounds", "lap_length_from_config",
           "load_run", "metrics", "plot", "pv_speed", "render_table", "time_at_distance", "truth_series",
           "vehicle_kind"]
