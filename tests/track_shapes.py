"""True tracks of other shapes than the paper's stadium, for the survey tests: a rounded rectangle
(straights `lx`, `ly`, four 90-degree left corners of radius `r`), sampled at 1 m, written as a
track directory's waypoint map."""

import math
import shutil
from pathlib import Path

import numpy as np

from vilrt.config import DEFAULT_CONFIG
from vilrt.track import Track

CORNER_LIMIT_MPS = 7.7  # sqrt(1.47 m/s^2 * 40 m), as the survey's default lateral-acceleration rule gives
TOP_LIMIT_MPS = 22.3


def rounded_rectangle(out: Path, lx: float = 60.0, ly: float = 30.0, r: float = 40.0, spacing_m: float = 1.0) -> Track:
    """Write `out/waypoints.csv` of the rounded rectangle, counter-clockwise from the start of the
    bottom straight at (0, 0) heading east; returns the track as the stack loads it."""
    arc = math.pi * r / 2.0
    pieces = [("line", lx), ("arc", arc), ("line", ly), ("arc", arc)] * 2
    lap = 2.0 * (lx + ly) + 4.0 * arc
    n = round(lap / spacing_m)
    rows = []
    for s in np.arange(n) * (lap / n):
        x = y = psi = 0.0
        rest = s
        for kind, length in pieces:
            step = min(rest, length)
            if kind == "line":
                x, y = x + step * math.cos(psi), y + step * math.sin(psi)
            else:
                dpsi = step / r
                x += r * (math.sin(psi + dpsi) - math.sin(psi))
                y -= r * (math.cos(psi + dpsi) - math.cos(psi))
                psi += dpsi
            in_arc = kind == "arc" and rest < length
            rest -= step
            if rest <= 0:
                break
        rows.append((s, x, y, math.atan2(math.sin(psi), math.cos(psi)), CORNER_LIMIT_MPS if in_arc else TOP_LIMIT_MPS))
    out.mkdir(parents=True, exist_ok=True)
    Track(np.array(rows), lap, ()).write_csv(out / "waypoints.csv")
    return Track.from_csv(out / "waypoints.csv")


def etc_copy(tmp_path: Path, num_vehicles: int) -> Path:
    """A copy of etc/ whose SUMO ring holds `num_vehicles`; returns its vilrt.toml."""
    etc = tmp_path / "etc"
    shutil.copytree(DEFAULT_CONFIG.parent, etc)
    server = etc / "sim_server.toml"
    server.write_text(server.read_text().replace("num_vehicles = 74", f"num_vehicles = {num_vehicles}"))
    return etc / "vilrt.toml"
