"""A track directory, ``etc/tracks/NAME/`` (written by ``vilrt track survey``, loaded by the stack
when ``experiment.track`` / ``vilrt start --track`` names it). Format: ``docs/track_format.md``.

    waypoints.csv   s_m,x_m,y_m,heading_rad,speed_limit_mps,curvature_1pm  (one row per ~1 m, loop closes
                    from the last row to the first; x east, y north in the track frame of [geodesy])
    track.net.xml   the SUMO network of the loop (``vilrt.sim.sumo_net``: one edge per speed zone)
    survey.toml     lap length, laps, speed zones, fit residuals, rejected fixes, parameters, sources
    survey.png      summary plot

Only ``waypoints.csv`` is read back: every process takes its :class:`vilrt.track.Track` from it, and
the SUMO world rebuilds its network from that same track.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vilrt.config import find_config
from vilrt.sim.sumo_net import write_loop_net
from vilrt.track import Track

WAYPOINTS = "waypoints.csv"
NETWORK = "track.net.xml"
SUMMARY = "survey.toml"
PLOT = "survey.png"
_HEADER = "s_m,x_m,y_m,heading_rad,speed_limit_mps,curvature_1pm"


def track_directory(name: str, etc: Path) -> Path:
    """``tracks/NAME`` of `etc`, else of the packaged defaults (`vilrt.config.find_config`), for a
    bare name; a name with a ``/`` is a directory path itself."""
    return Path(name) if "/" in name else find_config(f"tracks/{name}", etc)


def load_track(name: str, etc: Path) -> Track:
    """The track of a track directory (raises OSError / ValueError naming the file)."""
    return Track.from_csv(track_directory(name, etc) / WAYPOINTS)


def write_track_directory(out: Path, waypoints: np.ndarray, summary_toml: str) -> Track:
    """Write ``waypoints.csv`` ((n, 6) rows as above), the SUMO network and ``survey.toml``; returns the
    track as the stack will load it."""
    out.mkdir(parents=True, exist_ok=True)
    np.savetxt(out / WAYPOINTS, waypoints, delimiter=",", header=_HEADER, comments="", fmt="%.5f")
    track = Track.from_csv(out / WAYPOINTS)
    write_loop_net(track, out / NETWORK)
    (out / SUMMARY).write_text(summary_toml)
    return track
