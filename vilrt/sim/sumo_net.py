"""The test track as a SUMO network: a single-lane closed loop written directly as ``.net.xml``
(no netconvert; REFERENCE.md "SUMO").

Four edges follow the track's four zones -- ``s1`` (straight, 22.3 m/s), ``u1`` (U-turn,
7.0 m/s), ``s2``, ``u2`` -- with lane shapes taken from the waypoint map, so a SUMO lane
position and the track's along-track ``s`` are the same quantity offset by the edge's start.
Junctions are ``unregulated`` with one incoming and one outgoing lane and no internal lanes:
nothing to decide there, and vehicles pass straight through.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from vilrt.track import Track


@dataclass(frozen=True, slots=True)
class LoopEdge:
    edge_id: str
    start_s_m: float
    length_m: float
    speed_mps: float

    @property
    def lane_id(self) -> str:
        return f"{self.edge_id}_0"


def loop_edges(track: Track) -> list[LoopEdge]:
    """Zone boundaries of the track as edges, in driving order from s = 0."""
    bounds = sorted({0.0, *[b for zone in track.uturns for b in zone]} - {track.lap_length_m})
    bounds.append(track.lap_length_m)
    edges = []
    counts = {"s": 0, "u": 0}
    for a, b in zip(bounds[:-1], bounds[1:]):
        speed = track.speed_limit(0.5 * (a + b))
        kind = "u" if speed < track.speed_limit_mps.max() else "s"
        counts[kind] += 1
        edges.append(LoopEdge(f"{kind}{counts[kind]}", a, b - a, speed))
    return edges


def _shape(track: Track, a: float, b: float) -> str:
    inner = track.s_m[(track.s_m > a) & (track.s_m < b)]
    pts = [track.position(s)[:2] for s in (a, *inner[:: max(1, len(inner) // 60)], b - 1e-6)]
    return " ".join(f"{x:.3f},{y:.3f}" for x, y in pts)


def write_loop_net(track: Track, path: str | Path) -> list[LoopEdge]:
    """Write the loop network to ``path``; returns its edges."""
    edges = loop_edges(track)
    xy = track.xy_m
    lo, hi = xy.min(axis=0) - 10.0, xy.max(axis=0) + 10.0
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="-1">',
        f'  <location netOffset="0.00,0.00" convBoundary="{lo[0]:.2f},{lo[1]:.2f},{hi[0]:.2f},{hi[1]:.2f}" '
        f'origBoundary="{lo[0]:.2f},{lo[1]:.2f},{hi[0]:.2f},{hi[1]:.2f}" projParameter="!"/>',
    ]
    n = len(edges)
    for i, e in enumerate(edges):
        lines.append(f'  <edge id="{e.edge_id}" from="j{i}" to="j{(i + 1) % n}" priority="1">')
        lines.append(f'    <lane id="{e.lane_id}" index="0" speed="{e.speed_mps:.2f}" length="{e.length_m:.3f}" '
                     f'shape={quoteattr(_shape(track, e.start_s_m, e.start_s_m + e.length_m))}/>')
        lines.append("  </edge>")
    for i, e in enumerate(edges):
        x, y, _ = track.position(e.start_s_m)
        incoming = edges[(i - 1) % n]
        lines.append(f'  <junction id="j{i}" type="unregulated" x="{x:.3f}" y="{y:.3f}" '
                     f'incLanes="{incoming.lane_id}" intLanes="" shape="{x - 1:.3f},{y - 1:.3f} {x + 1:.3f},{y + 1:.3f}"/>')
    for i, e in enumerate(edges):
        nxt = edges[(i + 1) % n]
        lines.append(f'  <connection from="{e.edge_id}" to="{nxt.edge_id}" fromLane="0" toLane="0" dir="s" state="M"/>')
    lines.append("</net>")
    Path(path).write_text("\n".join(lines) + "\n")
    return edges


def lane_position(edges: list[LoopEdge], lap_length_m: float, s_m: float) -> tuple[LoopEdge, float]:
    """Track position -> (edge, position on its lane)."""
    s = s_m % lap_length_m
    starts = np.array([e.start_s_m for e in edges])
    k = int(np.searchsorted(starts, s, side="right")) - 1
    e = edges[k]
    return e, min(s - e.start_s_m, e.length_m - 1e-3)
