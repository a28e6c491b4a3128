"""`etc/sensors.toml`: the GNSS and INS drivers (transport, protocols), the local frame, the RTK
plausibility gates and the bench receiver emulator."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from vilrt.config import FieldError

Protocol = Literal["nmea", "ubx"]

# the receivers' default devices: the bench's emulated receivers, pty links that only the simulated
# car creates in the run directory (`vilrt.plant.receivers`)
BENCH_PTY = {"gnss": "gnss.pty", "ins": "ins.pty"}


@dataclass(frozen=True, slots=True)
class ReceiverConfig:
    """Where one receiver's bytes come from and which protocols it speaks."""

    transport: Literal["serial", "tcp", "udp"] = "serial"
    device: str = BENCH_PTY["gnss"]  # serial device; a relative path is in the run directory (the bench pty)
    baud: int = 115200
    host: str = "127.0.0.1"  # tcp: the receiver's address; udp: the local address to bind
    port: int = 0
    protocols: tuple[Protocol, ...] = ("nmea", "ubx")
    backoff_initial_s: float = 0.2  # reopen after a failure, doubling up to backoff_max_s
    backoff_max_s: float = 5.0
    stall_s: float = 2.0  # an open stream silent this long is closed and reopened (0 = never)

    def __post_init__(self) -> None:
        if not self.protocols:
            raise ValueError("protocols must name at least one of 'nmea', 'ubx'")
        if not 0 < self.backoff_initial_s <= self.backoff_max_s:
            raise ValueError("need 0 < backoff_initial_s <= backoff_max_s")

    def device_path(self, run_dir: Path) -> Path:
        return run_dir / self.device


@dataclass(frozen=True, slots=True)
class GeodesyConfig:
    """The track frame's origin (x = East, y = North) and the antenna's place on the car."""

    origin_lat_deg: float = 42.2995  # any fixed point of the track; WGS-84, height above ellipsoid
    origin_lon_deg: float = -83.6990
    origin_alt_m: float = 250.0
    antenna_forward_m: float = 0.0  # antenna ahead of the vehicle reference point
    antenna_left_m: float = 0.0


@dataclass(frozen=True, slots=True)
class RtkGateConfig:
    """Position plausibility and the RTK-fix-loss flag that the e-stop rule reads."""

    max_jump_mps: float = 70.0  # a fix implying a faster move from the last one is a jump (multipath)
    jump_reanchor: int = 10  # after this many consecutive jumps the new position is adopted
    fix_loss_max_age_s: float = 2.0  # no RTK-fixed position for this long while moving: fix_lost
    moving_mps: float = 1.0


@dataclass(frozen=True, slots=True)
class BenchEmitterConfig:
    """The bench car's emulated receivers (`vilrt.plant.receivers`)."""

    sink: Literal["pty", "tcp"] = "pty"  # pty pairs linked in the run dir, or TCP servers on 127.0.0.1:[gnss|ins].port
    seed: int = 7
    rtk_std_m: float = 0.02  # reported (GST / NAV-PVT hAcc) position std in RTK fixed
    float_std_m: float = 0.3  # reported and added position error while RTK float
    fix_changes: bool = False  # seeded RTK fixed -> float -> fixed episodes
    float_per_min: float = 1.0  # mean episodes a minute
    # mean episode length (exponential; the paper gives none): an episode longer than
    # rtk.fix_loss_max_age_s latches the e-stop "RTK fix lost while moving", as on the car, so the
    # mean stays well under it (0.5 s against 2 s: e^-4, 2 % of the episodes)
    float_s: float = 0.5
    dropout_every_s: float = 0.0  # 0 = never; else receivers fall silent this often (seeded)
    dropout_s: float = 1.0


@dataclass(frozen=True, slots=True)
class SensorDriversConfig:
    """Root of `etc/sensors.toml`."""

    gnss: ReceiverConfig = field(default_factory=ReceiverConfig)
    ins: ReceiverConfig = field(default_factory=lambda: ReceiverConfig(device=BENCH_PTY["ins"], protocols=("ubx",)))
    geodesy: GeodesyConfig = field(default_factory=GeodesyConfig)
    rtk: RtkGateConfig = field(default_factory=RtkGateConfig)
    bench: BenchEmitterConfig = field(default_factory=BenchEmitterConfig)

    def __post_init__(self) -> None:
        if self.bench.fix_changes and self.bench.float_s >= self.rtk.fix_loss_max_age_s:
            raise FieldError("bench.float_s", f"the mean RTK float episode (bench.float_s = {self.bench.float_s:g} s) must be "
                             f"shorter than rtk.fix_loss_max_age_s ({self.rtk.fix_loss_max_age_s:g} s): more than a "
                             f"third of the episodes would latch the e-stop 'RTK fix lost while moving'")
