"""From a receiver epoch to the record the stack consumes (`sensors.rtk`, `sensors.ins`).

`RtkSolution`: WGS-84 -> track ENU, lever arm to the reference point, a jump gate (a fix that
implies a move faster than `max_jump_mps` from the last accepted one is multipath: dropped and
counted, until `jump_reanchor` consecutive fixes agree it is real), and the `fix_lost` flag (no
RTK-fixed position for `fix_loss_max_age_s` while faster than `moving_mps`) for the e-stop rule.
An epoch without a position (no fix) is still published, with NaN position, so its fix type and
the flag reach the estimator and the supervisor.

`InsSolution`: speed, gravity-free acceleration and heading (vehicle heading, else the course
over ground) with their standard deviations; NaN speed and heading when the receiver reports
no solution (the estimator counts them as NaN rejections).

Both fill `clock_offset_s` = local clock at reception - receiver time of the epoch (the latency
plus the clock offset; it jumps at the receiver's day or week rollover).
"""

from __future__ import annotations

import math

from vilrt.drivers.gnss.epoch import Epoch, FixType
from vilrt.drivers.gnss.geodesy import LocalFrame, antenna_to_reference
from vilrt.drivers.gnss.sensors_config import GeodesyConfig, RtkGateConfig
from vilrt.drivers.gnss.stream_framing import DropCounter
from vilrt.shm.record_view import RecordView


def _receiver_fields(r: RecordView, epoch: Epoch, now_ns: int) -> None:
    r.t_ns = now_ns
    r.fix_type = FixType.NO_FIX if epoch.fix is None else epoch.fix
    r.sats = min(epoch.sats, 255)
    r.fix_time_s = epoch.time_s
    r.clock_offset_s = now_ns * 1e-9 - epoch.time_s


class RtkSolution:
    """Position epochs -> `sensors.rtk` records (see module docstring)."""

    @staticmethod
    def complete(epoch: Epoch) -> bool:
        """GGA and GST (or NAV-PVT) of one epoch arrived; without a fix there is no GST to wait for."""
        return epoch.fix is not None and (epoch.fix == FixType.NO_FIX or epoch.has("std_n_m"))

    def __init__(self, geodesy: GeodesyConfig, gate: RtkGateConfig, drops: DropCounter) -> None:
        self.frame = LocalFrame(geodesy.origin_lat_deg, geodesy.origin_lon_deg, geodesy.origin_alt_m)
        self.lever = (geodesy.antenna_forward_m, geodesy.antenna_left_m)
        self.gate, self.drops = gate, drops
        self._last: tuple[float, float, float] | None = None  # receiver time, e, n of the last accepted fix
        self._jumps = 0
        self._last_fixed_ns: int | None = None
        self._speed_mps = 0.0

    def fill(self, r: RecordView, epoch: Epoch, now_ns: int) -> bool:
        """Fill record `r` (a writer's `fields`) from `epoch`; False when the epoch is dropped (counted)."""
        if epoch.fix is None:
            self.drops.add("incomplete", f"epoch {epoch.time_s:.3f} s without a fix message")
            return False
        x = y = math.nan
        if epoch.fix != FixType.NO_FIX:
            if not (epoch.has("lat_deg") and epoch.has("lon_deg")):
                self.drops.add("incomplete", f"epoch {epoch.time_s:.3f} s: fix without a position")
                return False
            e, n, _ = self.frame.to_enu(epoch.lat_deg, epoch.lon_deg, epoch.alt_m if epoch.has("alt_m") else 0.0)
            x, y = self._reference(e, n, epoch)
            if not self._plausible(epoch.time_s, x, y):
                return False
        if epoch.has("speed_mps"):
            self._speed_mps = epoch.speed_mps
        _receiver_fields(r, epoch, now_ns)
        r.x_m, r.y_m = x, y
        r.std_e_m, r.std_n_m = epoch.std_e_m, epoch.std_n_m
        r.corr_age_s, r.speed_mps = epoch.corr_age_s, epoch.speed_mps
        r.fix_lost = self._fix_lost(epoch.fix, now_ns)
        return True

    def _reference(self, e: float, n: float, epoch: Epoch) -> tuple[float, float]:
        if self.lever == (0.0, 0.0):
            return e, n
        heading = epoch.heading_rad if epoch.has("heading_rad") else epoch.course_rad
        if not math.isfinite(heading):
            return math.nan, math.nan  # a lever arm needs a heading: no usable position this epoch
        return antenna_to_reference(e, n, heading, *self.lever)

    def _plausible(self, t_s: float, x: float, y: float) -> bool:
        if self._last is not None and math.isfinite(x):
            t0, x0, y0 = self._last
            dt = max(abs(t_s - t0), 0.05)
            implied = math.hypot(x - x0, y - y0) / dt
            if implied > self.gate.max_jump_mps and self._jumps + 1 < self.gate.jump_reanchor:
                self._jumps += 1
                self.drops.add("jump", f"fix at {t_s:.3f} s implies {implied:.0f} m/s")
                return False
            if self._jumps and implied > self.gate.max_jump_mps:
                self.drops.log.warning("position re-anchored after %d consecutive jumps", self._jumps + 1)
        if math.isfinite(x):
            self._last, self._jumps = (t_s, x, y), 0
        return True

    def _fix_lost(self, fix: FixType, now_ns: int) -> bool:
        if fix == FixType.RTK_FIXED or self._last_fixed_ns is None:
            self._last_fixed_ns = now_ns
        return (now_ns - self._last_fixed_ns) * 1e-9 > self.gate.fix_loss_max_age_s and self._speed_mps > self.gate.moving_mps


class InsSolution:
    """Dead-reckoning receiver epochs -> `sensors.ins` records."""

    @staticmethod
    def complete(epoch: Epoch) -> bool:
        """NAV-PVT and a valid ESF-INS of one epoch arrived (or NAV-PVT says there is no solution)."""
        return epoch.has("speed_mps") and (epoch.has("accel_mps2") or epoch.fix == FixType.NO_FIX)

    def __init__(self, drops: DropCounter) -> None:
        self.drops = drops

    def fill(self, r: RecordView, epoch: Epoch, now_ns: int) -> bool:
        if not epoch.has("speed_mps"):
            self.drops.add("incomplete", f"epoch {epoch.time_s:.3f} s without a speed")
            return False
        _receiver_fields(r, epoch, now_ns)
        heading = epoch.heading_rad if epoch.has("heading_rad") else epoch.course_rad
        valid = epoch.fix != FixType.NO_FIX  # no solution: its speed and heading are meaningless
        r.speed_mps, r.heading_rad = (epoch.speed_mps, heading) if valid else (math.nan, math.nan)
        r.accel_mps2 = epoch.accel_mps2
        r.speed_std_mps, r.heading_std_rad = epoch.speed_std_mps, epoch.heading_std_rad
        return True
