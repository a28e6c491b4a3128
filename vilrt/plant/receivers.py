"""The bench car's GNSS and INS receivers: its sensor samples as NMEA and UBX byte streams.

`BenchReceivers.step` turns the plant's (already noisy, seeded) INS and RTK samples into what a
u-blox ZED-F9P (RTK: NMEA GGA, GST, RMC, VTG, HDT at the RTK rate) and a dead-reckoning u-blox
(INS: UBX NAV-PVT + ESF-INS at the INS rate) would send, and writes them to one link per
receiver (`PtyLink`: a pseudo-terminal pair whose slave is linked as `<run dir>/gnss.pty` and
`ins.pty`, opened by the drivers with pyserial like `/dev/ttyACM0`; or `TcpServerLink` on
127.0.0.1). Switchable realism, all seeded (`[bench]` of etc/sensors.toml): RTK fixed -> float
episodes (the position then carries an extra offset of `float_std_m`, and the reported std says
so) and receiver dropouts. The NAN_INS / NAN_RTK fault switches make the receivers report no
valid solution (GGA quality 0; NAV-PVT fixType 0, ESF-INS acceleration invalid).

Like a real serial line, bytes written while no driver has the port open are discarded (and
counted); `bench.receivers` announces each link's generation and bytes written, so a driver in
lock-step can wait for exactly the bytes of a tick (the pty delivers them asynchronously).
"""

from __future__ import annotations

import dataclasses
import datetime
import errno
import functools
import math
import operator
import os
import random
import select
import socket
import struct
import tty
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from vilrt.config import load_etc
from vilrt.drivers.gnss.epoch import FixType
from vilrt.drivers.gnss.geodesy import LocalFrame, reference_to_antenna
from vilrt.drivers.gnss.nmea import KNOT_MPS
from vilrt.drivers.gnss.sensors_config import BENCH_PTY, BenchEmitterConfig, GeodesyConfig, SensorDriversConfig
from vilrt.drivers.gnss.ubx_layout import fletcher
from vilrt.plant.sensors import InsSample, RtkSample
from vilrt.shm.record_view import RecordView

if TYPE_CHECKING:
    from vilrt.core.runner import ProcessContext

RECEIVER_EPOCH = datetime.datetime(2026, 6, 1, 8, 0, 0)  # receiver time at plant time 0 (a Monday)
NMEA_QUALITY = {FixType.NO_FIX: 0, FixType.SINGLE: 1, FixType.DGPS: 2, FixType.RTK_FIXED: 4,
                FixType.RTK_FLOAT: 5, FixType.DEAD_RECKONING: 6}


def enu_rad_to_ned_deg(rad: float) -> float:
    return math.degrees(math.pi / 2 - rad) % 360.0


class PtyLink:
    """A pseudo-terminal pair standing in for a USB receiver; `replug()` makes a new one."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self.generation = 0
        self.written = self.dropped = 0
        self._master = -1
        self._open()

    def _open(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # a serial port carries bytes, not lines: no echo, no line discipline
        path = os.ttyname(slave)
        os.close(slave)
        os.set_blocking(master, False)
        tmp = self.link.with_suffix(".tmp")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(path)
        tmp.replace(self.link)
        self._master = master
        self._hangup = select.poll()  # one poll object per pty, asked before every write
        self._hangup.register(master, select.POLLHUP)
        self.generation += 1
        self.written = 0

    def reader_present(self) -> bool:
        return not self._hangup.poll(0)  # POLLHUP while no process has the slave open

    def write(self, data: bytes) -> None:
        if not self.reader_present():
            self.dropped += len(data)
            return
        try:
            n = os.write(self._master, data)
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EIO):
                raise
            n = 0
        self.written += n
        self.dropped += len(data) - n

    def replug(self) -> None:
        """Unplug (the driver's port fails) and plug in again as a new device."""
        os.close(self._master)
        self._open()

    def close(self) -> None:
        os.close(self._master)
        self.link.unlink(missing_ok=True)


class TcpServerLink:
    """A receiver streaming over TCP (127.0.0.1:port): every connected client gets every byte."""

    def __init__(self, port: int) -> None:
        self._server = socket.create_server(("127.0.0.1", port))
        self._server.setblocking(False)
        self.port = self._server.getsockname()[1]
        self._clients: list[socket.socket] = []
        self.generation, self.written, self.dropped = 1, 0, 0

    def write(self, data: bytes) -> None:
        try:
            while True:
                client, _ = self._server.accept()
                client.setblocking(False)
                self._clients.append(client)
        except BlockingIOError:
            pass
        if not self._clients:
            self.dropped += len(data)
        for client in list(self._clients):
            try:
                n = client.send(data)
            except (BlockingIOError, OSError):
                n = -1
            if n != len(data):  # a client that cannot keep up (or is gone) is disconnected
                self._clients.remove(client)
                client.close()
                self.dropped += len(data)
            else:
                self.written += n

    def close(self) -> None:
        for client in self._clients:
            client.close()
        self._server.close()


class FixSchedule:
    """Seeded receiver condition over time: RTK float episodes and dropouts (both switchable)."""

    def __init__(self, cfg: BenchEmitterConfig, seed: int) -> None:
        self.cfg = cfg
        self._rng = random.Random(seed)
        self._next_float_s = self._draw_gap(cfg.float_per_min / 60.0, 0.0)
        self._float_until_s = -math.inf
        self._dropout_until_s = -math.inf
        self._next_dropout_s = self._draw_gap(1.0 / cfg.dropout_every_s, 0.0) if cfg.dropout_every_s > 0 else math.inf
        self.offset = (0.0, 0.0)

    def _draw_gap(self, rate_per_s: float, t_s: float) -> float:
        return t_s + self._rng.expovariate(rate_per_s) if rate_per_s > 0 else math.inf

    def at(self, t_s: float) -> tuple[FixType, bool]:
        """(fix type, silent) at plant time `t_s` (call with increasing times)."""
        cfg = self.cfg
        if cfg.fix_changes and t_s >= self._next_float_s:
            self._float_until_s = t_s + self._rng.expovariate(1.0 / cfg.float_s)
            self._next_float_s = self._draw_gap(cfg.float_per_min / 60.0, self._float_until_s)
            self.offset = (self._rng.gauss(0.0, cfg.float_std_m), self._rng.gauss(0.0, cfg.float_std_m))
        if t_s >= self._next_dropout_s:
            self._dropout_until_s = t_s + cfg.dropout_s
            self._next_dropout_s = self._draw_gap(1.0 / cfg.dropout_every_s, self._dropout_until_s)
        fix = FixType.RTK_FLOAT if t_s < self._float_until_s else FixType.RTK_FIXED
        return fix, t_s < self._dropout_until_s


class ReceiverTime(NamedTuple):
    """The receiver's clock at one plant time: its UTC calendar fields and GPS time of week."""

    year: int
    month: int
    day: int
    hour: int
    minute: int
    second: int
    microsecond: int
    tow_ms: int  # GPS time of week [ms] (the week starts on Sunday)


_DAY_US = 86_400_000_000
_EPOCH_US_OF_DAY = (RECEIVER_EPOCH.hour * 3600 + RECEIVER_EPOCH.minute * 60 + RECEIVER_EPOCH.second) * 1_000_000


@functools.lru_cache(maxsize=4)
def _receiver_day(day: int) -> tuple[int, int, int, int]:
    """(year, month, day, seconds from the start of the GPS week to 0:00) of the `day`-th day
    after RECEIVER_EPOCH's: the only calendar arithmetic, once a day, not per epoch."""
    date = RECEIVER_EPOCH.date() + datetime.timedelta(days=day)
    return date.year, date.month, date.day, (date.weekday() + 1) % 7 * 86400


def receiver_time(t_ns: int) -> ReceiverTime:
    """The receiver time at plant time `t_ns`: RECEIVER_EPOCH at 0, in whole microseconds
    (`t_ns // 1000`), the time of week rounded to the millisecond (`round`: half to even)."""
    day, us_of_day = divmod(t_ns // 1000 + _EPOCH_US_OF_DAY, _DAY_US)
    year, month, mday, week_s = _receiver_day(day)
    s, microsecond = divmod(us_of_day, 1_000_000)
    hour, minute_s = divmod(s, 3600)
    minute, second = divmod(minute_s, 60)
    return ReceiverTime(year, month, mday, hour, minute, second, microsecond,
                        round((week_s + s) * 1000 + microsecond / 1000))


def _ddmm(deg: float, hemispheres: str, width: int) -> tuple[str, str]:
    a = abs(deg)
    d = int(a)
    return f"{d:0{width}d}{(a - d) * 60.0:011.8f}", hemispheres[0] if deg >= 0 else hemispheres[1]


def nmea_epoch(t_ns: int, lat: float, lon: float, alt: float, fix: FixType, std_m: float,
               speed_mps: float, heading_rad: float) -> bytes:
    """GGA, GST, RMC, VTG and HDT of one RTK epoch (a ZED-F9P configured for them)."""
    when = receiver_time(t_ns)
    hms = f"{when.hour:02d}{when.minute:02d}{when.second:02d}.{when.microsecond // 10000:02d}"
    date = f"{when.day:02d}{when.month:02d}{when.year % 100:02d}"
    if fix == FixType.NO_FIX:
        gga = ("GN", "GGA", (hms, "", "", "", "", "0", "00", "99.99", "", "M", "", "M", "", ""))
        rmc = ("GN", "RMC", (hms, "V", "", "", "", "", "", "", date, "", "", "N", "V"))
        return _render(*gga) + _render(*rmc)
    la, ns = _ddmm(lat, "NS", 2)
    lo, ew = _ddmm(lon, "EW", 3)
    course = enu_rad_to_ned_deg(heading_rad)
    knots = max(speed_mps, 0.0) / KNOT_MPS  # speed over ground is never negative
    sentences = (
        ("GN", "GGA", (hms, la, ns, lo, ew, str(NMEA_QUALITY[fix]), "14", "0.6", f"{alt:.3f}", "M", "0.000", "M", "1.0", "0001")),
        ("GN", "GST", (hms, f"{std_m:.3f}", f"{std_m:.3f}", f"{std_m:.3f}", "0.0", f"{std_m:.3f}", f"{std_m:.3f}", f"{2 * std_m:.3f}")),
        ("GN", "RMC", (hms, "A", la, ns, lo, ew, f"{knots:.3f}", f"{course:.2f}", date, "", "", "R", "V")),
        ("GN", "VTG", (f"{course:.2f}", "T", "", "M", f"{knots:.3f}", "N", f"{max(speed_mps, 0.0) * 3.6:.3f}", "K", "R")),
        ("GN", "HDT", (f"{course:.2f}", "T")),
    )
    return b"".join(_render(*s) for s in sentences)


def _render(talker: str, kind: str, fields: tuple[str, ...]) -> bytes:
    """One sentence as pynmea2 renders it (`str(pynmea2.GGA(talker, kind, fields))`, the tests'
    oracle): `$`, talker + type, the fields, `*` and the XOR of the characters between, CR LF."""
    body = f"{talker}{kind},{','.join(fields)}".encode()
    return b"$%s*%02X\r\n" % (body, functools.reduce(operator.xor, body, 0))


UBX_SYNC = b"\xb5\x62"
_UBX_HEADER = "<2sBBH"  # sync, class, id, payload length
NAV_PVT = struct.Struct("<IHBBBBBBIiBBBBiiiiIIiiiiiIIHH4xihH")  # UBX-NAV-PVT payload (92 bytes)
ESF_INS = struct.Struct("<I4xIiiiiii")  # UBX-ESF-INS payload (36 bytes)
_NAV_PVT_FRAME = struct.Struct(_UBX_HEADER + NAV_PVT.format[1:])  # the frame up to its checksum
_ESF_INS_FRAME = struct.Struct(_UBX_HEADER + ESF_INS.format[1:])


def _with_checksum(frame: bytes) -> bytes:
    """A UBX frame from sync to payload, with its checksum over class..payload appended."""
    return frame + bytes(fletcher(frame[2:]))  # a copy of the body sums faster than a memoryview


def ubx_frame(cls: int, msg_id: int, payload: bytes) -> bytes:
    """One UBX frame: sync, class, id, length, payload, 8-bit Fletcher checksum over class..payload."""
    return _with_checksum(struct.pack(_UBX_HEADER, UBX_SYNC, cls, msg_id, len(payload)) + payload)


def ubx_epoch(t_ns: int, lat: float, lon: float, alt: float, valid: bool, speed_mps: float, accel_mps2: float,
              heading_rad: float, std_m: float) -> bytes:
    """NAV-PVT and ESF-INS of one INS epoch (a dead-reckoning u-blox in fusion mode, RTK fixed).
    Packed here with struct, header and payload of each frame in one (the receiver's side, 100 Hz
    on the plant's budget); the driver decodes them on layouts precompiled from pyubx2's
    definitions (`vilrt.drivers.gnss.ubx_layout`)."""
    when = receiver_time(t_ns)
    itow = when.tow_ms
    heading = round(enu_rad_to_ned_deg(heading_rad) * 1e5) if valid else 0
    flags = (0x01 | 0x20 | 2 << 6) if valid else 0  # gnssFixOK, headVehValid, carrSoln = fixed
    mm = round(alt * 1e3)
    pvt = _NAV_PVT_FRAME.pack(UBX_SYNC, 0x01, 0x07, NAV_PVT.size,
                              itow, when.year, when.month, when.day, when.hour, when.minute, when.second, 0x07, 20,
                              0, 4 if valid else 0, flags, 0, 14 if valid else 0, round(lon * 1e7), round(lat * 1e7), mm, mm,
                              round(std_m * 1e3), round(2 * std_m * 1e3), 0, 0, 0,
                              round(max(speed_mps, 0.0) * 1e3) if valid else 0, heading, 20, 20000, 120, 0, heading, 0, 0)
    ins = _ESF_INS_FRAME.pack(UBX_SYNC, 0x10, 0x15, ESF_INS.size,
                              1 | (1 << 11 if valid else 0), itow, 0, 0, 0, round(accel_mps2 * 100) if valid else 0, 0, 0)
    return _with_checksum(pvt) + _with_checksum(ins)


class BenchReceivers:
    """The emulated receivers of the bench car, fed with the plant's samples each tick."""

    def __init__(self, cfg: BenchEmitterConfig, geodesy: GeodesyConfig, run_dir: Path, gnss: bool, ins: bool,
                 tcp_ports: tuple[int, int] = (0, 0)) -> None:
        self.cfg, self.geodesy = cfg, geodesy
        self.frame = LocalFrame(geodesy.origin_lat_deg, geodesy.origin_lon_deg, geodesy.origin_alt_m)
        self.gnss = self._link(run_dir / BENCH_PTY["gnss"], tcp_ports[0]) if gnss else None
        self.ins = self._link(run_dir / BENCH_PTY["ins"], tcp_ports[1]) if ins else None
        self.gnss_schedule = FixSchedule(cfg, cfg.seed)
        self.ins_schedule = FixSchedule(dataclasses.replace(cfg, fix_changes=False), cfg.seed + 1)  # dropouts only
        self._motion = (0.0, 0.0)  # speed, heading of the last INS sample (for RMC / VTG / HDT)
        self._last_fix = self.frame.to_geodetic(0.0, 0.0, 0.0)  # the last RTK position (the INS's NAV-PVT position)
        self.fix = FixType.RTK_FIXED
        self.silent = False

    def _link(self, path: Path, port: int) -> PtyLink | TcpServerLink:
        return PtyLink(path) if self.cfg.sink == "pty" else TcpServerLink(port)

    def step(self, t_ns: int, ins: InsSample | None, rtk: RtkSample | None, ins_valid: bool, rtk_valid: bool) -> None:
        t_s = t_ns * 1e-9
        if ins is not None:
            self._motion = (ins.speed_mps, ins.heading_rad)
            _, silent = self.ins_schedule.at(t_s)
            if self.ins is not None and not silent:
                self.ins.write(ubx_epoch(ins.t_ns, *self._last_fix, ins_valid, ins.speed_mps, ins.accel_mps2,
                                         ins.heading_rad, self.cfg.rtk_std_m))
        if rtk is not None:
            self._last_fix = self._geodetic(rtk.x_m, rtk.y_m)
            fix, self.silent = self.gnss_schedule.at(t_s)
            self.fix = fix if rtk_valid else FixType.NO_FIX
            if self.gnss is not None and not self.silent:
                de, dn = self.gnss_schedule.offset if fix == FixType.RTK_FLOAT else (0.0, 0.0)
                lat, lon, alt = self._geodetic(rtk.x_m + de, rtk.y_m + dn) if de or dn else self._last_fix
                std = self.cfg.float_std_m if fix == FixType.RTK_FLOAT else self.cfg.rtk_std_m
                self.gnss.write(nmea_epoch(rtk.t_ns, lat, lon, alt, self.fix, std, *self._motion))

    def _geodetic(self, x_m: float, y_m: float) -> tuple[float, float, float]:
        """WGS-84 of the antenna of a car whose reference point is at (x, y) (pymap3d: ~0.2 ms)."""
        e, n = reference_to_antenna(x_m, y_m, self._motion[1], self.geodesy.antenna_forward_m, self.geodesy.antenna_left_m)
        return self.frame.to_geodetic(e, n, 0.0)

    def fill_status(self, r: RecordView) -> None:
        """The `bench.receivers` record (link generations and bytes written, for lock-step), through
        the writer's `fields` view."""
        gnss, ins = self.gnss, self.ins
        r.gnss_link, r.gnss_bytes = (0, 0) if gnss is None else (gnss.generation, gnss.written)
        r.ins_link, r.ins_bytes = (0, 0) if ins is None else (ins.generation, ins.written)
        r.dropped_bytes = (0 if gnss is None else gnss.dropped) + (0 if ins is None else ins.dropped)
        r.fix_type, r.dropout = self.fix, self.silent

    def close(self) -> None:
        for link in (self.gnss, self.ins):
            if link is not None:
                link.close()



def bench_receivers(ctx: ProcessContext) -> BenchReceivers | None:
    """The plant's emulated receivers for the sensor topics a driver process writes (None: the
    drivers are not in the process table and the plant publishes `sensors.*` itself)."""
    gnss, ins = (ctx.topics[t].writer != "plant" for t in ("sensors.rtk", "sensors.ins"))
    if not (gnss or ins):
        return None
    cfg = load_etc(SensorDriversConfig, "sensors.toml")
    return BenchReceivers(cfg.bench, cfg.geodesy, ctx.run_dir, gnss, ins, (cfg.gnss.port, cfg.ins.port))


def direct_defaults(ins: np.void | None, rtk: np.void | None) -> None:
    """Receiver fields of the plant's own `sensors.*` records (drivers off): an RTK-fixed
    receiver reporting no standard deviations (the estimator then uses its configured ones)."""
    for r in (ins, rtk):
        if r is not None:
            r["fix_type"], r["sats"] = FixType.RTK_FIXED, 14
            r["fix_time_s"] = r["clock_offset_s"] = 0.0
    if ins is not None:
        ins["speed_std_mps"] = ins["heading_std_rad"] = math.nan
    if rtk is not None:
        rtk["std_e_m"] = rtk["std_n_m"] = rtk["corr_age_s"] = rtk["speed_mps"] = math.nan
