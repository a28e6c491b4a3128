"""The centre line of a closed track from the RTK fixes of one or more recorded drives (paper
section "Simulation-reality synchronization": the desired geometry is driven, its RTK positions
are recorded and mapped one-to-one onto the simulation road).

    fixes ──(fix type, std, speed gate)──> points ──(returns to the start)──> laps
    lap 1, smoothed = first reference ──> project every point of every lap onto it (s, lateral)
          ──> mean lateral offset per 1 m bin (lap averaging), smoothed along s (periodic
              Gaussian: the loop closes) ──> reference shifted by it ──> residual outliers out ──> repeat
    ──> resampled at ``spacing_m`` (the lap length over an integer number of segments):
        x, y, heading, curvature

Choices: laps are cut where the drive comes back within ``close_m`` of its first usable point after
having been more than ``3 close_m`` away (any closed shape, either direction); a drive is used only
from that first point to its last complete lap. The offsets are smoothed (Gaussian of ``smooth_m``
along the loop), not the line itself, which would shrink a curve of radius R by about
smooth_m**2 / (2 R) (2 m on a 40 m corner: 5 cm); so the fit converges onto the fixes' mean. A
fix more than ``outlier_m`` from the running median of its 9 neighbours in time is a ``jump``
(multipath) and dropped before anything else; after each fit a point whose residual exceeds
``outlier_m`` or 5 robust standard deviations is an ``outlier``, and the fit is repeated
``iterations`` times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vilrt.track import Track


class SurveyError(ValueError):
    """The fixes do not describe a closed track (no complete lap, too few usable points)."""


@dataclass(frozen=True, slots=True)
class SurveyParams:
    """How fixes become a centre line (defaults: an RTK-fixed drive at 1 m spacing)."""

    min_fix: int = 5  # FixType.RTK_FIXED: float / DGPS / single fixes are not surveyed
    max_std_m: float = 0.10  # fixes reporting a larger horizontal std are dropped
    min_speed_mps: float = 0.5  # a standing car piles fixes onto one spot
    close_m: float = 5.0  # a lap ends where the drive comes back this close to its start
    smooth_m: float = 2.0  # std of the Gaussian smoothing along the loop
    curvature_smooth_m: float = 5.0  # and of the curvature's (second differences amplify the fixes' noise)
    outlier_m: float = 0.5  # residuals beyond max(this, 5 robust std) are outliers
    iterations: int = 3
    spacing_m: float = 1.0


@dataclass(slots=True)
class Fixes:
    """One drive's fixes (arrays of equal length): x, y [m], fix type, horizontal std [m], speed."""

    x_m: np.ndarray
    y_m: np.ndarray
    fix_type: np.ndarray
    std_m: np.ndarray
    speed_mps: np.ndarray


@dataclass(slots=True)
class CentreLine:
    """The fitted closed centre line and what went into it."""

    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    curvature_1pm: np.ndarray
    lap_length_m: float
    laps: int
    points_used: int
    rejected: dict[str, int] = field(default_factory=dict)  # by reason: nan, fix, std, slow, jump, outlier, partial_lap
    residual_rms_m: float = math.nan  # lateral residual of the used points (drive-to-line spread)
    residual_max_m: float = math.nan
    lap_lengths_m: tuple[float, ...] = ()  # each driven lap's own length
    points_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # the used points
    residuals_m: np.ndarray = field(default_factory=lambda: np.zeros(0))  # their lateral residuals

    @property
    def s_m(self) -> np.ndarray:
        return np.arange(self.x_m.size) * (self.lap_length_m / self.x_m.size)


def usable_points(fixes: Fixes, p: SurveyParams, rejected: dict[str, int]) -> np.ndarray:
    """(n, 2) points of the fixes that pass the gates; the others are counted in ``rejected``."""
    finite = np.isfinite(fixes.x_m) & np.isfinite(fixes.y_m)
    gates = (("nan", finite), ("fix", fixes.fix_type >= p.min_fix),
             ("std", ~(fixes.std_m > p.max_std_m)), ("slow", ~(fixes.speed_mps < p.min_speed_mps)))
    keep = np.ones(fixes.x_m.size, dtype=bool)
    for reason, ok in gates:
        rejected[reason] = rejected.get(reason, 0) + int(np.count_nonzero(keep & ~ok))
        keep &= ok
    points = np.column_stack([fixes.x_m[keep], fixes.y_m[keep]])
    steady = ~_jumps(points, p.outlier_m)
    rejected["jump"] = rejected.get("jump", 0) + int(np.count_nonzero(~steady))
    return points[steady]


def _jumps(points: np.ndarray, limit_m: float, half_window: int = 4) -> np.ndarray:
    """Points farther than ``limit_m`` from the running median of their neighbours in time."""
    if len(points) <= 2 * half_window:
        return np.zeros(len(points), dtype=bool)
    padded = np.pad(points, ((half_window, half_window), (0, 0)), mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half_window + 1, axis=0)
    return np.hypot(*(points - np.median(windows, axis=2)).T) > limit_m


def split_laps(points: np.ndarray, close_m: float) -> list[np.ndarray]:
    """The complete laps of one drive (each from one return to the start to the next)."""
    if len(points) < 2:
        return []
    dist = np.hypot(*(points - points[0]).T)
    ends, armed, best = [0], False, None
    for i, d in enumerate(dist):
        if d > 3.0 * close_m:
            armed, best = True, None
        elif armed and d < close_m:
            if best is None or d < dist[best]:
                best = i
        if armed and best is not None and (d >= close_m or i == len(dist) - 1):
            ends.append(best)
            armed, best = False, None
    return [points[a:b + 1] for a, b in zip(ends[:-1], ends[1:])]


def closed_length(xy: np.ndarray) -> float:
    """Length of the closed polyline through ``xy``."""
    return float(np.sum(np.hypot(*(np.roll(xy, -1, axis=0) - xy).T)))


def resample_closed(xy: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points at equal arc length (the closed length over an integer count near ``spacing_m``)."""
    seg = np.hypot(*(np.roll(xy, -1, axis=0) - xy).T)
    keep = seg > 1e-9
    xy, seg = xy[keep], seg[keep]
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(int(round(s[-1] / spacing_m)), 8)
    s_new = np.arange(n) * (s[-1] / n)
    loop = np.vstack([xy, xy[:1]])
    return np.column_stack([np.interp(s_new, s, loop[:, 0]), np.interp(s_new, s, loop[:, 1])])


def smooth_closed(values: np.ndarray, sigma_samples: float) -> np.ndarray:
    """Periodic Gaussian smoothing along axis 0 (FFT: the loop has no ends)."""
    if sigma_samples <= 0:
        return values
    n = values.shape[0]
    freq = np.fft.rfftfreq(n)
    gain = np.exp(-2.0 * (math.pi * sigma_samples * freq) ** 2)
    shape = (-1,) + (1,) * (values.ndim - 1)
    return np.fft.irfft(np.fft.rfft(values, axis=0) * gain.reshape(shape), n=n, axis=0)


def heading_and_curvature(xy: np.ndarray, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Heading (central differences) and curvature d(heading)/ds of an equally spaced closed line."""
    d = (np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)) / (2.0 * spacing_m)
    heading = np.arctan2(d[:, 1], d[:, 0])
    dpsi = np.mod(np.roll(heading, -1) - np.roll(heading, 1) + math.pi, 2 * math.pi) - math.pi
    return heading, dpsi / (2.0 * spacing_m)


def _as_track(xy: np.ndarray) -> Track:
    """A closed polyline as a Track (for its projection)."""
    ds = closed_length(xy) / len(xy)
    heading, _ = heading_and_curvature(xy, ds)
    wp = np.column_stack([np.arange(len(xy)) * ds, xy, heading, np.zeros(len(xy))])
    return Track(wp, closed_length(xy), ())


def _project(line: Track, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(s, lateral) of each point on ``line``, following the previous point's segment."""
    s = np.empty(len(points))
    lat = np.empty(len(points))
    hint = None
    for i, (x, y) in enumerate(points):
        s[i], lat[i], hint = line.project(x, y, hint, 20 if hint is not None else 0)
        if abs(lat[i]) > 10.0:  # lost the window (a jump): full search
            s[i], lat[i], hint = line.project(x, y)
    return s, lat


def _shift(line: Track, s: np.ndarray, lat: np.ndarray, sigma_samples: float) -> np.ndarray:
    """The line moved sideways by the mean lateral offset of the points in each bin along s,
    smoothed along the loop (the offset is smoothed, not the line: curves do not shrink)."""
    n = line.n_waypoints
    ds = line.lap_length_m / n
    k = np.minimum((s / ds).astype(int), n - 1)
    count = np.bincount(k, minlength=n)
    total = np.bincount(k, weights=lat, minlength=n)
    have = count > 0
    idx = np.arange(n)
    offset = smooth_closed(np.interp(idx, idx[have], total[have] / count[have], period=n), sigma_samples)
    normal = np.column_stack([-np.sin(line.heading_rad), np.cos(line.heading_rad)])
    return line.xy_m + offset[:, None] * normal


def fit_centre_line(drives: list[Fixes], p: SurveyParams = SurveyParams()) -> CentreLine:
    """The closed centre line of the laps in ``drives`` (see the module docstring)."""
    rejected: dict[str, int] = {}
    laps = []
    for fixes in drives:
        points = usable_points(fixes, p, rejected)
        drive_laps = split_laps(points, p.close_m)
        rejected["partial_lap"] = rejected.get("partial_lap", 0) + len(points) - sum(len(lap) - 1 for lap in drive_laps)
        laps += drive_laps
    if not laps and not rejected["partial_lap"]:
        raise SurveyError(f"no fix passed the filters (min fix type {p.min_fix}, std <= {p.max_std_m} m, speed >= "
                          f"{p.min_speed_mps} m/s, multipath jumps; rejected: {rejected})")
    if not laps:
        raise SurveyError(f"no complete lap: the drive never came back within {p.close_m} m of its first usable fix "
                          f"(rejected: {rejected})")
    points = np.vstack([lap[:-1] for lap in laps])
    sigma = p.smooth_m / p.spacing_m
    xy = resample_closed(smooth_closed(resample_closed(laps[0], p.spacing_m), sigma), p.spacing_m)
    keep = np.ones(len(points), dtype=bool)
    for _ in range(max(p.iterations, 1)):
        line = _as_track(xy)
        s, lat = _project(line, points)
        xy = resample_closed(_shift(line, s[keep], lat[keep], sigma), p.spacing_m)
        s, lat = _project(_as_track(xy), points)
        robust = 1.4826 * float(np.median(np.abs(lat[keep] - np.median(lat[keep]))))
        keep = np.abs(lat) <= max(p.outlier_m, 5.0 * robust)
    rejected["outlier"] = int(np.count_nonzero(~keep))
    length = closed_length(xy)
    heading, curvature = heading_and_curvature(xy, length / len(xy))
    used = lat[keep]
    return CentreLine(xy[:, 0].copy(), xy[:, 1].copy(), heading, smooth_closed(curvature, p.curvature_smooth_m / p.spacing_m),
                      length, len(laps),
                      int(np.count_nonzero(keep)), rejected, float(np.sqrt(np.mean(used**2))), float(np.max(np.abs(used))),
                      tuple(closed_length(lap[:-1]) for lap in laps), points[keep], used)
