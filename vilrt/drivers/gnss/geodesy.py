"""WGS-84 <-> the track's local East-North-Up frame about a configured origin (pymap3d), and the
antenna lever arm to the vehicle reference point.

The track frame of vilrt is this ENU frame: x = East, y = North, headings counter-clockwise from
East. The same `LocalFrame` turns the bench car's true (x, y) into the WGS-84 coordinates its
emulated receiver reports, so bench and car share one conversion.
"""

from __future__ import annotations

import math

import pymap3d


class LocalFrame:
    """ENU about (lat0, lon0, alt0) on the WGS-84 ellipsoid (heights above the ellipsoid)."""

    def __init__(self, lat0_deg: float, lon0_deg: float, alt0_m: float = 0.0) -> None:
        self.origin = (lat0_deg, lon0_deg, alt0_m)

    def to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, *self.origin)
        return float(e), float(n), float(u)

    def to_geodetic(self, e_m: float, n_m: float, u_m: float = 0.0) -> tuple[float, float, float]:
        lat, lon, alt = pymap3d.enu2geodetic(e_m, n_m, u_m, *self.origin)
        return float(lat), float(lon), float(alt)


def antenna_to_reference(e_m: float, n_m: float, heading_rad: float, forward_m: float, left_m: float) -> tuple[float, float]:
    """The reference point of a vehicle whose antenna sits `forward_m` ahead of and `left_m` left
    of it, from the antenna's (e, n) and the heading (ENU)."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return e_m - (forward_m * c - left_m * s), n_m - (forward_m * s + left_m * c)


def reference_to_antenna(e_m: float, n_m: float, heading_rad: float, forward_m: float, left_m: float) -> tuple[float, float]:
    """Inverse of `antenna_to_reference` (the bench receiver's antenna from the car's position)."""
    return antenna_to_reference(e_m, n_m, heading_rad, -forward_m, -left_m)
