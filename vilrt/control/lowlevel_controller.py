"""The 100 Hz low-level layer of paper Fig. LLArchitecture as one library object: Kalman filter,
pedal controller and steering controller wired together (no processes, no shm).

Per sensor sample, call ``on_ins(t_s, v, a, heading[, speed_std])`` /
``on_rtk(t_s, x, y[, std, fix])`` (reported std and fix type: see the estimator); per control tick
call ``step(t_s, a_d)`` (``a_d = nan`` when the plan is missing or stale: the pedal controller then
brakes with its fallback deceleration). The RTK fix is projected onto the track map for the
filter's path position (searching around the previous fix; the whole map after an RTK outage or
when the fix is off the window) and, for steering, moved from the
antenna to the rear axle and extrapolated to ``t_s`` along the INS heading with ``v_hat`` (RTK
runs at ~10 Hz, steering at 100 Hz).

The track is the shared waypoint map of :mod:`vilrt.track`, normally
``Track.from_csv("etc/track_waypoints.csv")`` (the same map the simulation server uses).

``LowLevelParams`` is the ``etc/lowlevel.toml`` root: tables ``estimator`` (with
``ins_accel / ins_speed / rtk_position``), ``pedal`` (with ``pid``), ``steering`` and
``calibration``; the vehicle's calibrated map is ``pedal_maps/<vehicle>.toml`` of the run's etc/.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from vilrt.control.calibration import CalibrationParams
from vilrt.control.estimator import EstimateOut, EstimatorParams, SpeedEstimator
from vilrt.control.pedal_controller import PedalCommand, PedalController, PedalControllerParams
from vilrt.control.pedal_map import PedalMap, PedalMapParams
from vilrt.control.pure_pursuit import PurePursuit, PurePursuitParams, SteeringCommand
from vilrt.drivers.gnss.epoch import FixType
from vilrt.track import Track


@dataclass(frozen=True, slots=True)
class LowLevelParams:
    """Root of ``etc/lowlevel.toml``."""

    antenna_to_rear_axle_m: float = 0.0  # RTK antenna ahead of the rear axle, along heading
    rtk_projection_window: int = 40      # waypoints searched around the previous fix
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    pedal: PedalControllerParams = field(default_factory=PedalControllerParams)
    steering: PurePursuitParams = field(default_factory=PurePursuitParams)
    calibration: CalibrationParams = field(default_factory=CalibrationParams)


@dataclass(slots=True)
class LowLevelOutput:
    estimate: EstimateOut
    pedal: PedalCommand
    steering: SteeringCommand


class LowLevelController:
    """Estimator + pedal controller + pure pursuit for one vehicle on one track."""

    def __init__(self, params: LowLevelParams, pedal_map: PedalMapParams, track: Track) -> None:
        self.params = params
        self.track = track
        est_params = dataclasses.replace(params.estimator, wrap_length_m=track.lap_length_m)
        self.estimator = SpeedEstimator(est_params)
        self.pedal = PedalController(params.pedal, PedalMap(pedal_map))
        self.steering = PurePursuit(params.steering, track.x_m, track.y_m)
        self._heading_rad = math.nan
        self._fix = (math.nan, math.nan, math.nan)  # t_s, x, y of the last usable RTK fix
        self._track_index: int | None = None
        self._last_step_s: float | None = None
        self._pose = (math.nan, math.nan, math.nan)

    def on_ins(self, t_s: float, v_mps: float, a_mps2: float, heading_rad: float, speed_std: float = math.nan) -> None:
        self.estimator.update_speed(t_s, v_mps, speed_std)
        self.estimator.update_acceleration(t_s, a_mps2)
        if math.isfinite(heading_rad):
            self._heading_rad = heading_rad

    def on_rtk(self, t_s: float, x_m: float, y_m: float, std_m: float = math.nan, fix: int = FixType.RTK_FIXED) -> None:
        """One RTK fix with its reported std (the larger of East and North; NaN if none) and fix type."""
        if not (math.isfinite(t_s) and math.isfinite(x_m) and math.isfinite(y_m)):
            self.estimator.update_position(t_s, math.nan, std_m, fix)  # counted as a fix or NaN rejection
            return
        hint = None if self.estimator.stale(t_s)[2] else self._track_index
        s_m, lateral_m, index = self.track.project(
            x_m, y_m, hint_index=hint, window=self.params.rtk_projection_window)
        if hint is not None and abs(lateral_m) > self.params.steering.relocalize_distance_m:
            s_m, lateral_m, index = self.track.project(x_m, y_m)  # lost the window: full search
        self._track_index = index
        if self.estimator.update_position(t_s, s_m, std_m, fix):
            self._fix = (t_s, x_m, y_m)

    def step(self, t_s: float, a_d: float) -> LowLevelOutput:
        dt = math.nan if self._last_step_s is None else t_s - self._last_step_s
        self._last_step_s = t_s
        est = self.estimator.estimate(t_s)
        pedal = self.pedal.step(a_d, est.v_mps, est.a_mps2, dt, est.valid)
        t_fix, x, y = self._fix
        h = self._heading_rad
        if est.stale[2] or not math.isfinite(h):
            x = y = math.nan  # no usable pose: steering holds its last command, flagged
        else:
            ahead = est.v_mps * (t_s - t_fix) - self.params.antenna_to_rear_axle_m
            x += ahead * math.cos(h)
            y += ahead * math.sin(h)
        self._pose = (x, y, h)
        steer = self.steering.step(x, y, h, est.v_mps)
        return LowLevelOutput(est, pedal, steer)

    def pose(self) -> tuple[float, float, float]:
        """(x, y, heading) of the rear axle at the last step: the RTK fix dead-reckoned to now
        (NaN without a usable fix) -- what the vehicle reports to the simulation (V2Sim)."""
        return self._pose
