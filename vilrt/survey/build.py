"""A surveyed track from recorded drives: centre line (`centreline`), speed zones (`zones`), s = 0 at
the start of the longest straight, and the summary that goes into ``survey.toml``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vilrt.survey.centreline import CentreLine, Fixes, SurveyParams, fit_centre_line
from vilrt.survey.zones import ZoneParams, curve_zones, speed_limits, start_index
from vilrt.toml_dump import to_toml


@dataclass(frozen=True, slots=True)
class SurveySummary:
    """What the survey found (``survey.toml``): lengths in m, zones as (entry s, exit s, limit m/s)."""

    lap_length_m: float
    waypoints: int
    laps: int
    lap_lengths_m: tuple[float, ...]
    points_used: int
    residual_rms_m: float  # lateral spread of the used fixes about the centre line
    residual_max_m: float
    zones: tuple[tuple[float, float, float], ...]
    rejected_nan: int
    rejected_fix: int
    rejected_std: int
    rejected_slow: int
    rejected_jump: int
    rejected_outlier: int
    rejected_partial_lap: int
    recordings: tuple[str, ...]
    survey: SurveyParams = field(default_factory=SurveyParams)
    zone: ZoneParams = field(default_factory=ZoneParams)

    def to_toml(self) -> str:
        return to_toml(self, ["Track survey (vilrt track survey): docs/track_format.md"])


@dataclass(slots=True)
class SurveyedTrack:
    waypoints: np.ndarray  # (n, 6): s, x, y, heading, speed limit, curvature
    line: CentreLine
    summary: SurveySummary


def survey_track(drives: list[Fixes], recordings: tuple[str, ...] = (), sp: SurveyParams = SurveyParams(),
                 zp: ZoneParams = ZoneParams()) -> SurveyedTrack:
    """Fit the centre line, find the zones, put s = 0 at the start of the longest straight."""
    line = fit_centre_line(drives, sp)
    n = line.x_m.size
    ds = line.lap_length_m / n
    roll = -start_index(n, curve_zones(line.curvature_1pm, ds, zp))
    x, y, heading, kappa = (np.roll(a, roll) for a in (line.x_m, line.y_m, line.heading_rad, line.curvature_1pm))
    zones = curve_zones(kappa, ds, zp)
    limits = speed_limits(n, zones, zp.top_speed_mps)
    waypoints = np.column_stack([np.arange(n) * ds, x, y, heading, limits, kappa])
    r = line.rejected
    summary = SurveySummary(
        round(line.lap_length_m, 3), n, line.laps, tuple(round(v, 3) for v in line.lap_lengths_m), line.points_used,
        round(line.residual_rms_m, 4), round(line.residual_max_m, 4),
        tuple((round(float(a * ds), 2), round(float(b * ds), 2), float(v)) for a, b, v in zones),
        *(r.get(k, 0) for k in ("nan", "fix", "std", "slow", "jump", "outlier", "partial_lap")), recordings, sp, zp)
    return SurveyedTrack(waypoints, line, summary)
