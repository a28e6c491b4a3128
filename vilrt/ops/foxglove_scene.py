"""The 3D scene and the map position of the stack, as Foxglove messages (`foxglove-sdk`).

Everything is in the track frame (`FRAME`, the RTK frame of `vilrt.track`: x east, y north,
metres). Vehicles are boxes whose reference point (the position a topic reports: the ego's
estimate, a virtual vehicle's front bumper on the centre line) is the middle of their front
face. A position that is not finite (no estimate yet, a NaN sensor) draws nothing: the entity
is deleted instead, so a bad record never raises here.

`GeodeticOrigin` maps track (x, y) to latitude/longitude on the WGS-84 ellipsoid with the
local tangent plane at the origin (error well below a centimetre over a few kilometres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from foxglove.messages import (Color, CubePrimitive, LinePrimitive, LinePrimitiveLineType, LocationFix,
                               Point3, Pose, Quaternion, SceneEntity, SceneEntityDeletion,
                               SceneEntityDeletionType, SceneUpdate, TextPrimitive, Timestamp, Vector3)

from vilrt.track import Track

FRAME = "track"
CAR_LENGTH_M, CAR_WIDTH_M, CAR_HEIGHT_M = 4.5, 1.8, 1.5
LANE_WIDTH_M = 3.5
TRACK_POINT_SPACING_M = 5.0  # centre line drawn through a waypoint every this many metres

EGO_COLOUR = Color(r=0.1, g=0.8, b=0.2, a=1.0)
PV_COLOUR = Color(r=1.0, g=0.55, b=0.0, a=1.0)
TRAFFIC_COLOUR = Color(r=0.6, g=0.6, b=0.65, a=1.0)
TRACK_COLOUR = Color(r=0.3, g=0.3, b=0.35, a=0.6)
LABEL_COLOUR = Color(r=1.0, g=1.0, b=1.0, a=1.0)


def stamp(t_ns: int) -> Timestamp:
    t_ns = max(0, int(t_ns))
    return Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


@dataclass(frozen=True, slots=True)
class Vehicle:
    """One vehicle to draw: its entity id, label, reference point and heading in the track frame."""

    entity_id: str
    label: str
    x_m: float
    y_m: float
    heading_rad: float
    colour: Color


def vehicle_entity(v: Vehicle, t_ns: int) -> SceneEntity:
    c, s = math.cos(v.heading_rad), math.sin(v.heading_rad)
    cx, cy = v.x_m - c * CAR_LENGTH_M / 2, v.y_m - s * CAR_LENGTH_M / 2
    yaw = Quaternion(x=0.0, y=0.0, z=math.sin(v.heading_rad / 2), w=math.cos(v.heading_rad / 2))
    label_at = Pose(position=Vector3(x=cx, y=cy, z=CAR_HEIGHT_M + 1.0), orientation=yaw)
    return SceneEntity(timestamp=stamp(t_ns), frame_id=FRAME, id=v.entity_id,
                       cubes=[CubePrimitive(pose=Pose(position=Vector3(x=cx, y=cy, z=CAR_HEIGHT_M / 2),
                                                      orientation=yaw),
                                            size=Vector3(x=CAR_LENGTH_M, y=CAR_WIDTH_M, z=CAR_HEIGHT_M),
                                            color=v.colour)],
                       texts=[TextPrimitive(pose=label_at, billboard=True, font_size=14.0, scale_invariant=True,
                                            color=LABEL_COLOUR, text=v.label)])


def vehicles_update(vehicles: list[Vehicle], t_ns: int, replace_all: bool) -> SceneUpdate:
    """The drawable vehicles; `replace_all` first deletes every entity of the topic (vehicles that
    left the world disappear). Vehicles with a non-finite pose are left out (deleted by id)."""
    drawable = [v for v in vehicles if _finite(v.x_m, v.y_m, v.heading_rad)]
    if replace_all:
        deletions = [SceneEntityDeletion(timestamp=stamp(t_ns), type=SceneEntityDeletionType.All)]
    else:
        deletions = [SceneEntityDeletion(timestamp=stamp(t_ns), type=SceneEntityDeletionType.MatchingId,
                                         id=v.entity_id)
                     for v in vehicles if not _finite(v.x_m, v.y_m, v.heading_rad)]
    return SceneUpdate(deletions=deletions, entities=[vehicle_entity(v, t_ns) for v in drawable])


def world_vehicles(track: Track, ids, s_m, pv_id: int) -> list[Vehicle]:
    """Virtual vehicles at front-bumper positions `s_m` on the centre line (ids < 0 and non-finite
    positions are skipped); `pv_id` highlighted."""
    out = []
    for vid, s in zip(np.asarray(ids).tolist(), np.asarray(s_m, dtype=float).tolist()):
        if vid < 0 or not math.isfinite(s):
            continue
        x, y, heading = track.position(s)
        pv = vid == pv_id
        out.append(Vehicle(f"vehicle-{vid}", f"PV {vid}" if pv else str(vid), x, y, heading,
                           PV_COLOUR if pv else TRAFFIC_COLOUR))
    return out


def track_update(track: Track, t_ns: int) -> SceneUpdate:
    """The centre line as a closed lane-wide strip (entity "track")."""
    stride = max(1, round(TRACK_POINT_SPACING_M / max(track.lap_length_m / track.n_waypoints, 1e-3)))
    points = [Point3(x=float(x), y=float(y), z=0.0) for x, y in zip(track.x_m[::stride], track.y_m[::stride])]
    line = LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=LANE_WIDTH_M, scale_invariant=False,
                         points=points, color=TRACK_COLOUR)
    return SceneUpdate(entities=[SceneEntity(timestamp=stamp(t_ns), frame_id=FRAME, id="track", lines=[line])])


class GeodeticOrigin:
    """Track (x east, y north) [m] -> WGS-84 latitude/longitude [deg] around a configured origin."""

    A_M = 6378137.0  # WGS-84 semi-major axis
    E2 = 6.69437999014e-3  # WGS-84 first eccentricity squared

    def __init__(self, latitude_deg: float, longitude_deg: float, altitude_m: float = 0.0):
        self.latitude_deg, self.longitude_deg, self.altitude_m = latitude_deg, longitude_deg, altitude_m
        phi = math.radians(latitude_deg)
        w = 1.0 - self.E2 * math.sin(phi) ** 2
        self._m_per_rad_lat = self.A_M * (1.0 - self.E2) / w ** 1.5  # meridian radius of curvature
        self._m_per_rad_lon = self.A_M / math.sqrt(w) * math.cos(phi)  # prime vertical x cos(lat)

    def lat_lon(self, x_m: float, y_m: float) -> tuple[float, float]:
        return (self.latitude_deg + math.degrees(y_m / self._m_per_rad_lat),
                self.longitude_deg + math.degrees(x_m / self._m_per_rad_lon))

    def fix(self, x_m: float, y_m: float, t_ns: int, frame_id: str = "ego") -> LocationFix | None:
        """A LocationFix of a track position, or None when the position is not finite."""
        if not _finite(x_m, y_m):
            return None
        lat, lon = self.lat_lon(x_m, y_m)
        return LocationFix(timestamp=stamp(t_ns), frame_id=frame_id, latitude=lat, longitude=lon,
                           altitude=self.altitude_m, color=EGO_COLOUR)
