"""Pure-pursuit steering on the closed test-track waypoint map (paper section "Low-level
steering controller design").

    psi = k * atan(2 L sin(alpha) / l_d)          # paper eq. for psi
    l_d = l_d_min + k_l * v                         # paper eq. for l_d

``alpha`` is the angle between the vehicle heading and the direction from the rear axle to the
look-ahead point; the look-ahead point is the first point *ahead along the closed loop* whose
distance from the rear axle equals ``l_d`` (circle / polyline intersection, interpolated inside
the segment), so the search wraps from the last waypoint to the first.

Choices where the paper is silent (documented defaults, all in ``etc/lowlevel.toml``):
- The reference point is the rear axle (the classic pure-pursuit geometry, Amidi 1991); the
  caller converts its RTK antenna position with ``antenna_to_rear_axle_m`` (along heading).
- ``psi`` is the road-wheel angle in rad, clamped to ``max_steer_rad``; the steering motor's
  set-point is the steering-wheel angle ``psi * steering_ratio`` (``steering_wheel_rad``, the
  ``STEER_CMD.SteerPosCmd`` signal of ``actuators.dbc``).
- The path is any closed waypoint polyline (``vilrt.track.Track`` holds the test
  track's waypoint map).
- The nearest waypoint is tracked from call to call by local descent from the previous index (at
  most ``search_window`` waypoints per call; safe because the track never comes back within
  ``relocalize_distance_m`` of itself); if the vehicle is farther than ``relocalize_distance_m``
  from the waypoint found (first call, RTK jump) the whole map is searched and the result flagged.
- Gains: l_d_min = 4 m, k_l = 0.25 s (l_d = 5.75 m at 7 m/s, 9.6 m at 22.3 m/s), k = 1.
- Bad input (NaN pose or speed) returns the previous steering command with ``valid=False``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class PurePursuitParams:
    """Pure-pursuit parameters (paper eqs. for psi and l_d; values chosen here, see docstring)."""

    wheelbase_m: float = 2.75  # Mazda CX-7 wheelbase (public spec); the Leaf is 2.70 m
    steering_ratio: float = 15.9  # steering-wheel / road-wheel angle (CX-7; Leaf 15.6)
    gain_k: float = 1.0
    lookahead_min_m: float = 4.0
    lookahead_gain_s: float = 0.25
    max_steer_rad: float = 0.55
    search_window: int = 30
    relocalize_distance_m: float = 10.0


@dataclass(slots=True)
class SteeringCommand:
    """Result of one pure-pursuit step."""

    steer_rad: float
    steering_wheel_rad: float
    lookahead_m: float
    alpha_rad: float
    target_x_m: float
    target_y_m: float
    nearest_index: int
    relocalized: bool
    valid: bool


class PurePursuit:
    """Stateful pure-pursuit tracker (keeps the nearest-waypoint index between calls)."""

    def __init__(self, params: PurePursuitParams, x_m, y_m) -> None:
        """``x_m, y_m``: waypoints of the closed path in driving order (e.g. ``Track.x_m/y_m``)."""
        if params.wheelbase_m <= 0 or params.lookahead_min_m <= 0 or params.steering_ratio <= 0:
            raise ValueError("wheelbase_m, lookahead_min_m and steering_ratio must be positive")
        if len(x_m) != len(y_m) or len(x_m) < 3:
            raise ValueError("need at least 3 waypoints with matching x and y")
        self.params = params
        self._x_arr = np.asarray(x_m, dtype=float)
        self._y_arr = np.asarray(y_m, dtype=float)
        # Plain Python lists: the per-call walk touches a handful of points, where list indexing
        # is several times cheaper than numpy scalar access.
        self._x = self._x_arr.tolist()
        self._y = self._y_arr.tolist()
        self._n = len(self._x)
        self._index: int | None = None
        self._last_steer_rad = 0.0

    def reset(self) -> None:
        self._index = None
        self._last_steer_rad = 0.0

    def _nearest_index(self, x_m: float, y_m: float) -> tuple[int, bool]:
        xs, ys, n = self._x, self._y, self._n
        if self._index is not None:
            # Local descent from the previous index: walk forward (or back) while the next
            # waypoint is closer, at most search_window steps.
            i = self._index
            d2 = (xs[i] - x_m) ** 2 + (ys[i] - y_m) ** 2
            for step in (1, -1):
                for _ in range(self.params.search_window):
                    j = (i + step) % n
                    dj = (xs[j] - x_m) ** 2 + (ys[j] - y_m) ** 2
                    if dj >= d2:
                        break
                    i, d2 = j, dj
            if d2 <= self.params.relocalize_distance_m**2:
                return i, False
        d2_all = (self._x_arr - x_m) ** 2 + (self._y_arr - y_m) ** 2
        return int(np.argmin(d2_all)), True

    def _lookahead_point(self, start: int, x_m: float, y_m: float, l_d: float):
        """First point ahead of waypoint ``start`` on the closed loop at distance ``l_d``."""
        xs, ys, n = self._x, self._y, self._n
        l2 = l_d * l_d
        i = start
        for _ in range(n):
            j = i + 1 if i + 1 < n else 0
            dxj, dyj = xs[j] - x_m, ys[j] - y_m
            if dxj * dxj + dyj * dyj >= l2:
                # Intersect the circle |p - c| = l_d with segment i -> j (take the far root).
                dxi, dyi = xs[i] - x_m, ys[i] - y_m
                ex, ey = xs[j] - xs[i], ys[j] - ys[i]
                a = ex * ex + ey * ey
                b = 2.0 * (dxi * ex + dyi * ey)
                c = dxi * dxi + dyi * dyi - l2
                disc = max(b * b - 4.0 * a * c, 0.0)
                t = min(max((-b + math.sqrt(disc)) / (2.0 * a), 0.0), 1.0)
                return xs[i] + t * ex, ys[i] + t * ey
            i = j
        return xs[start], ys[start]  # map smaller than l_d: degenerate, caller still gets a point

    def step(self, x_m: float, y_m: float, heading_rad: float, speed_mps: float) -> SteeringCommand:
        """One steering update from the rear-axle pose and the estimated speed."""
        p = self.params
        if not (math.isfinite(x_m) and math.isfinite(y_m) and math.isfinite(heading_rad)
                and math.isfinite(speed_mps)):
            idx = -1 if self._index is None else self._index
            return SteeringCommand(self._last_steer_rad, self._last_steer_rad * p.steering_ratio,
                                   math.nan, math.nan, math.nan, math.nan, idx, False, False)
        idx, relocalized = self._nearest_index(x_m, y_m)
        self._index = idx
        l_d = p.lookahead_min_m + p.lookahead_gain_s * max(speed_mps, 0.0)  # paper eq. l_d
        tx, ty = self._lookahead_point(idx, x_m, y_m, l_d)
        alpha = math.atan2(ty - y_m, tx - x_m) - heading_rad
        alpha = (alpha + math.pi) % (2.0 * math.pi) - math.pi
        steer = p.gain_k * math.atan(2.0 * p.wheelbase_m * math.sin(alpha) / l_d)  # paper eq. psi
        steer = min(max(steer, -p.max_steer_rad), p.max_steer_rad)
        self._last_steer_rad = steer
        return SteeringCommand(steer, steer * p.steering_ratio, l_d, alpha, tx, ty, idx,
                               relocalized, True)
