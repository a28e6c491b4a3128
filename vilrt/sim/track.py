"""The test track as a closed loop and its waypoint map (paper sections "Simulation-reality
synchronization" and "Experimental scenario description", Fig. TestTrack).

The paper maps RTK positions one-to-one onto the simulation road, (x, y)_RTK -> (x, y)_Sim, from
waypoints driven on the track.  vilrt keeps that as a waypoint map (CSV: ``s_m,x_m,y_m,
heading_rad,speed_limit_mps``) and maps between (x, y) and the along-track position s by nearest
segment projection.  ``s`` runs from 0 at the start of the first straight; the loop is
straight, U-turn, straight, U-turn (left turns), so a lap is 2 (L_straight + L_uturn).

The default map is generated from :class:`TrackParams` (U-turns as semicircles of length
L_uturn) and written to ``etc/track_waypoints.csv`` with ``python -m vilrt.sim.track OUT.csv``; a
map recorded on a real track can replace it (``Track.from_csv``).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from vilrt.sim.params import TrackParams

_CSV_HEADER = "s_m,x_m,y_m,heading_rad,speed_limit_mps"


class Track:
    """Closed-loop waypoint map with (x, y) <-> s mapping and the speed-limit zones."""

    def __init__(self, waypoints: np.ndarray, lap_length_m: float, uturns: tuple[tuple[float, float], ...]):
        """``waypoints``: (n, 5) array of s, x, y, heading, speed limit; ``uturns``: (entry, exit)
        along-track positions of the low-speed zones."""
        self.waypoints = np.ascontiguousarray(waypoints, dtype=float)
        self.s_m = self.waypoints[:, 0]
        self.xy_m = np.ascontiguousarray(self.waypoints[:, 1:3])
        self.heading_rad = self.waypoints[:, 3]
        self.speed_limit_mps = self.waypoints[:, 4]
        self.lap_length_m = float(lap_length_m)
        self.uturns = uturns
        seg = np.roll(self.xy_m, -1, axis=0) - self.xy_m
        self._seg = seg
        self._seg_len2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
        self._seg_ds = np.diff(np.append(self.s_m, self.lap_length_m))

    # --- construction -------------------------------------------------------------------------
    @classmethod
    def from_params(cls, p: TrackParams) -> "Track":
        ls, lu = p.straight_length_m, p.uturn_length_m
        lap = 2.0 * (ls + lu)
        radius = lu / math.pi
        n = max(int(round(lap / p.waypoint_spacing_m)), 8)
        s = np.arange(n) * (lap / n)
        x = np.empty(n)
        y = np.empty(n)
        psi = np.empty(n)
        vlim = np.empty(n)
        for i, si in enumerate(s):
            x[i], y[i], psi[i], vlim[i] = _stadium_point(si, ls, lu, radius, p)
        c, sn = math.cos(p.heading_rad), math.sin(p.heading_rad)
        xr = p.origin_x_m + c * x - sn * y
        yr = p.origin_y_m + sn * x + c * y
        heading = np.mod(psi + p.heading_rad + math.pi, 2 * math.pi) - math.pi
        wp = np.column_stack([s, xr, yr, heading, vlim])
        return cls(wp, lap, ((ls, ls + lu), (2 * ls + lu, lap)))

    @classmethod
    def from_csv(cls, path: str | Path) -> "Track":
        """Load a waypoint map; the loop closes from the last waypoint back to the first, and the
        low-speed zones are the runs of waypoints below the highest speed limit."""
        wp = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        if wp.shape[1] != 5 or wp.shape[0] < 8 or np.any(np.diff(wp[:, 0]) <= 0):
            raise ValueError(f"{path}: expected >= 8 rows of '{_CSV_HEADER}' with increasing s_m")
        closing = float(np.hypot(*(wp[0, 1:3] - wp[-1, 1:3])))
        lap = wp[-1, 0] + closing
        slow = wp[:, 4] < wp[:, 4].max()
        zones = []
        i = 0
        while i < len(wp):
            if slow[i]:
                j = i
                while j + 1 < len(wp) and slow[j + 1]:
                    j += 1
                end = wp[j + 1, 0] if j + 1 < len(wp) else lap
                zones.append((float(wp[i, 0]), float(end)))
                i = j + 1
            else:
                i += 1
        return cls(wp, lap, tuple(zones))

    def write_csv(self, path: str | Path) -> None:
        np.savetxt(path, self.waypoints, delimiter=",", header=_CSV_HEADER, comments="", fmt="%.4f")

    # --- queries ------------------------------------------------------------------------------
    def wrap(self, s_m: float) -> float:
        return s_m % self.lap_length_m

    def project(self, x_m: float, y_m: float) -> tuple[float, float]:
        """(x, y) -> (s along the loop, signed lateral offset, left positive)."""
        d = self.xy_m - (x_m, y_m)
        i = int(np.argmin(np.einsum("ij,ij->i", d, d)))
        best = None
        for k in (i - 1, i):
            k %= len(self.s_m)
            rel = np.array((x_m, y_m)) - self.xy_m[k]
            u = min(max(float(rel @ self._seg[k]) / self._seg_len2[k], 0.0), 1.0)
            foot = self.xy_m[k] + u * self._seg[k]
            off = (x_m - foot[0], y_m - foot[1])
            dist2 = off[0] ** 2 + off[1] ** 2
            if best is None or dist2 < best[0]:
                cross = self._seg[k][0] * off[1] - self._seg[k][1] * off[0]
                lateral = math.copysign(math.sqrt(dist2), cross) if dist2 > 0 else 0.0
                best = (dist2, self.s_m[k] + u * self._seg_ds[k], lateral)
        return float(self.wrap(best[1])), float(best[2])

    def position(self, s_m: float) -> tuple[float, float, float]:
        """s -> (x, y, heading) by interpolation between waypoints."""
        s = self.wrap(s_m)
        k = int(np.searchsorted(self.s_m, s, side="right")) - 1
        u = (s - self.s_m[k]) / self._seg_ds[k]
        x, y = self.xy_m[k] + u * self._seg[k]
        return float(x), float(y), float(self.heading_rad[k])

    def speed_limit(self, s_m: float) -> float:
        s = self.wrap(s_m)
        for entry, exit_ in self.uturns:
            if entry <= s < exit_:
                return float(self.speed_limit_mps.min())
        return float(self.speed_limit_mps.max())

    def distance_ahead(self, s_from_m: float, s_to_m: float) -> float:
        """Along-track distance from ``s_from`` forward to ``s_to`` in [0, lap)."""
        return (s_to_m - s_from_m) % self.lap_length_m


def _stadium_point(s: float, ls: float, lu: float, r: float, p: TrackParams) -> tuple[float, float, float, float]:
    """Local frame: first straight along +x from (0, 0), U-turns turning left (counter-clockwise)."""
    v0, v1 = p.straight_speed_limit_mps, p.uturn_speed_limit_mps
    if s < ls:
        return s, 0.0, 0.0, v0
    if s < ls + lu:
        phi = (s - ls) / r
        return ls + r * math.sin(phi), r - r * math.cos(phi), phi, v1
    if s < 2 * ls + lu:
        return ls - (s - ls - lu), 2 * r, math.pi, v0
    phi = (s - 2 * ls - lu) / r
    return -r * math.sin(phi), r + r * math.cos(phi), math.pi + phi, v1


def main(argv: list[str] | None = None) -> int:
    """Write the default waypoint map: ``python -m vilrt.sim.track etc/track_waypoints.csv``."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m vilrt.sim.track OUT.csv", file=sys.stderr)
        return 2
    Track.from_params(TrackParams()).write_csv(args[0])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
