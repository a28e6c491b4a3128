"""What the codecs produce: partial observations of one receiver epoch, merged into an `Epoch`.

A codec turns one frame into `Observation`s: the receiver time of the epoch it belongs to (seconds
of the receiver's own time base: GPS time of week for UBX, UTC seconds of day for NMEA) and the
`Epoch` fields it carries. `EpochAssembler` merges the observations of equal receiver time and
hands out an epoch when the next one starts, or at the end of a read batch once it holds every
field the driver needs (`flush_complete`): a receiver epoch split across two reads is not cut.
Angles are ENU (radians counter-clockwise from East); `FixType` is ordered by quality.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from vilrt.msgs.enums import FixType


@dataclass(slots=True)
class Epoch:
    """One receiver epoch; NaN / None where no message of the epoch carried the field."""

    time_s: float = math.nan
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_m: float = math.nan
    fix: FixType | None = None
    sats: int = 0
    corr_age_s: float = math.nan  # age of the differential corrections
    std_n_m: float = math.nan
    std_e_m: float = math.nan
    std_u_m: float = math.nan
    speed_mps: float = math.nan  # ground speed
    course_rad: float = math.nan  # direction of motion
    speed_std_mps: float = math.nan
    heading_rad: float = math.nan  # vehicle heading (dual antenna, INS attitude)
    heading_std_rad: float = math.nan
    accel_mps2: float = math.nan  # gravity-free longitudinal acceleration (INS)

    def has(self, name: str) -> bool:
        value = getattr(self, name)
        return value is not None and not (isinstance(value, float) and math.isnan(value))


class Observation(NamedTuple):
    time_s: float
    values: dict


class EpochAssembler:
    """Merges observations of one receiver time; `push` returns the finished previous epoch."""

    def __init__(self) -> None:
        self._epoch: Epoch | None = None

    def push(self, obs: Observation) -> Epoch | None:
        done = None
        if self._epoch is not None and obs.time_s != self._epoch.time_s:
            done = self._epoch
            self._epoch = None
        if self._epoch is None:
            self._epoch = Epoch(time_s=obs.time_s)
        for name, value in obs.values.items():
            setattr(self._epoch, name, value)
        return done

    def flush_complete(self, complete: Callable[[Epoch], bool]) -> Epoch | None:
        """The pending epoch if `complete(epoch)` says it is (it is then handed out once)."""
        epoch = self._epoch
        if epoch is None or not complete(epoch):
            return None
        self._epoch = None
        return epoch
