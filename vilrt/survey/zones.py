"""Speed-limit zones of a surveyed centre line from its curvature and a lateral-acceleration limit
(paper Fig. TestTrack: 22.3 m/s on the straights, 7.0 m/s in the U-turns).

A waypoint is in a curve zone where the curve speed sqrt(a_lat / |curvature|) is below the track's
top speed; runs of such waypoints closer than ``merge_m`` become one zone, and zones shorter than
``min_zone_m`` are dropped. A zone's limit is the curve speed at its 75th-percentile curvature
(robust to survey noise and to the ramps at its ends), rounded to 0.1 m/s. With the default a_lat = 1.47 m/s^2 the paper's
U-turns (105 m semicircles, radius 33.4 m) give its 7.0 m/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class ZoneParams:
    lat_accel_mps2: float = 1.47  # 7.0 m/s on the paper's 33.4 m U-turn radius
    top_speed_mps: float = 22.3  # paper v0_bar: the limit outside curve zones
    merge_m: float = 10.0
    min_zone_m: float = 5.0


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last + 1) index of each run of True in a closed (wrapping) mask, in order of first."""
    n = mask.size
    if mask.all():
        return [(0, n)]
    start = int(np.argmin(mask))  # a False: no run wraps past it
    rolled = np.roll(mask, -start)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], rolled.astype(int), [0]])))
    return sorted(((a + start) % n, (a + start) % n + (b - a)) for a, b in zip(edges[::2], edges[1::2]))


def curve_zones(curvature_1pm: np.ndarray, spacing_m: float, p: ZoneParams = ZoneParams()) -> list[tuple[int, int, float]]:
    """(first, end, limit) of each curve zone in waypoint indices (end may pass n: the zone wraps)."""
    n = curvature_1pm.size
    k = np.abs(curvature_1pm)
    slow = k > p.lat_accel_mps2 / p.top_speed_mps**2
    gap = max(int(round(p.merge_m / spacing_m)), 0)
    for a, b in _runs(~slow):  # short fast gaps between curve runs join them
        if b - a <= gap and not slow.all() and slow.any():
            slow[np.arange(a, b) % n] = True
    zones = []
    for a, b in _runs(slow):
        if b - a < p.min_zone_m / spacing_m or b - a == n:
            continue
        k75 = float(np.percentile(k[np.arange(a, b) % n], 75))
        zones.append((a, b, min(round(float(np.sqrt(p.lat_accel_mps2 / k75)), 1), p.top_speed_mps)))
    return zones


def speed_limits(n: int, zones: list[tuple[int, int, float]], top_speed_mps: float) -> np.ndarray:
    """Per-waypoint speed limit: the zone's limit inside a zone, the top speed elsewhere."""
    v = np.full(n, top_speed_mps)
    for a, b, limit in zones:
        v[np.arange(a, b) % n] = limit
    return v


def start_index(n: int, zones: list[tuple[int, int, float]]) -> int:
    """Where s = 0 goes: the start of the longest stretch outside the zones (the paper's track starts
    at its first straight), so that no zone spans the lap seam; 0 without zones."""
    if not zones:
        return 0
    ends = [(b % n, (zones[(i + 1) % len(zones)][0] - b) % n) for i, (_, b, _) in enumerate(zones)]
    return max(ends, key=lambda e: e[1])[0]
