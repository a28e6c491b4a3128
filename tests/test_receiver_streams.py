"""The bench receivers' byte streams against their straightforward formulation (datetime calendar
fields, a struct per payload, pyubx2's checksum, pynmea2 rendering: the oracles): byte for byte
over random epochs, across second, day and GPS-week rollovers, negative plant times, negative
speeds and invalid fixes; and the shared UBX Fletcher checksum against pyubx2's."""

import datetime
import math
import struct

import pynmea2
from hypothesis import given, settings
from hypothesis import strategies as st
from pyubx2.ubxhelpers import calc_checksum

from vilrt.drivers.gnss.epoch import FixType
from vilrt.drivers.gnss.nmea import KNOT_MPS
from vilrt.drivers.gnss.ubx_layout import fletcher, fletcher_ok
from vilrt.plant.receivers import (ESF_INS, NAV_PVT, NMEA_QUALITY, RECEIVER_EPOCH, enu_rad_to_ned_deg, nmea_epoch,
                                   receiver_time, ubx_epoch, ubx_frame)

S = 10**9
DAY = 86400 * S
# plant times near the receiver's rollovers: its midnight (16 h after 08:00), Saturday -> Sunday
# (the GPS week; RECEIVER_EPOCH is a Monday), a month end, the plant's start; and anywhere
ROLLOVERS = (0, 16 * 3600 * S, 5 * DAY + 16 * 3600 * S, 29 * DAY + 16 * 3600 * S, -8 * 3600 * S)
TIMES = st.one_of(st.sampled_from(ROLLOVERS).flatmap(lambda t0: st.integers(t0 - 2 * S, t0 + 2 * S)),
                  st.integers(-400 * DAY, 400 * DAY), st.integers(0, 3600 * 100).map(lambda k: k * 10_000_000))
FINITE = dict(allow_nan=False, allow_infinity=False)


def reference_time(t_ns: int) -> datetime.datetime:
    return RECEIVER_EPOCH + datetime.timedelta(microseconds=t_ns // 1000)


def reference_tow_ms(when: datetime.datetime) -> int:
    return round(((when.weekday() + 1) % 7 * 86400 + when.hour * 3600 + when.minute * 60 + when.second) * 1000
                 + when.microsecond / 1000)


def reference_frame(cls: int, msg_id: int, payload: bytes) -> bytes:
    body = struct.pack("<BBH", cls, msg_id, len(payload)) + payload
    return b"\xb5\x62" + body + calc_checksum(body)


def reference_ubx_epoch(t_ns, lat, lon, alt, valid, speed_mps, accel_mps2, heading_rad, std_m) -> bytes:
    when = reference_time(t_ns)
    itow = reference_tow_ms(when)
    heading = round(enu_rad_to_ned_deg(heading_rad) * 1e5) if valid else 0
    flags = (0x01 | 0x20 | 2 << 6) if valid else 0
    mm = round(alt * 1e3)
    pvt = NAV_PVT.pack(itow, when.year, when.month, when.day, when.hour, when.minute, when.second, 0x07, 20,
                       0, 4 if valid else 0, flags, 0, 14 if valid else 0, round(lon * 1e7), round(lat * 1e7), mm, mm,
                       round(std_m * 1e3), round(2 * std_m * 1e3), 0, 0, 0,
                       round(max(speed_mps, 0.0) * 1e3) if valid else 0, heading, 20, 20000, 120, 0, heading, 0, 0)
    ins = ESF_INS.pack(1 | (1 << 11 if valid else 0), itow, 0, 0, 0, round(accel_mps2 * 100) if valid else 0, 0, 0)
    return reference_frame(0x01, 0x07, pvt) + reference_frame(0x10, 0x15, ins)


def rendered(talker, kind, fields) -> bytes:
    return (str(getattr(pynmea2, kind)(talker, kind, fields)) + "\r\n").encode()


def ddmm(deg, hemispheres, width):
    a = abs(deg)
    d = int(a)
    return f"{d:0{width}d}{(a - d) * 60.0:011.8f}", hemispheres[0] if deg >= 0 else hemispheres[1]


def reference_nmea_epoch(t_ns, lat, lon, alt, fix, std_m, speed_mps, heading_rad) -> bytes:
    when = reference_time(t_ns)
    hms = when.strftime("%H%M%S.") + f"{when.microsecond // 10000:02d}"
    if fix == FixType.NO_FIX:
        return (rendered("GN", "GGA", (hms, "", "", "", "", "0", "00", "99.99", "", "M", "", "M", "", ""))
                + rendered("GN", "RMC", (hms, "V", "", "", "", "", "", "", when.strftime("%d%m%y"), "", "", "N", "V")))
    la, ns = ddmm(lat, "NS", 2)
    lo, ew = ddmm(lon, "EW", 3)
    course = enu_rad_to_ned_deg(heading_rad)
    knots = max(speed_mps, 0.0) / KNOT_MPS
    s = f"{std_m:.3f}"
    return b"".join(rendered("GN", kind, fields) for kind, fields in (
        ("GGA", (hms, la, ns, lo, ew, str(NMEA_QUALITY[fix]), "14", "0.6", f"{alt:.3f}", "M", "0.000", "M", "1.0", "0001")),
        ("GST", (hms, s, s, s, "0.0", s, s, f"{2 * std_m:.3f}")),
        ("RMC", (hms, "A", la, ns, lo, ew, f"{knots:.3f}", f"{course:.2f}", when.strftime("%d%m%y"), "", "", "R", "V")),
        ("VTG", (f"{course:.2f}", "T", "", "M", f"{knots:.3f}", "N", f"{max(speed_mps, 0.0) * 3.6:.3f}", "K", "R")),
        ("HDT", (f"{course:.2f}", "T"))))


@settings(max_examples=3000, deadline=None)
@given(t_ns=TIMES)
def test_receiver_time_is_the_calendar_and_the_time_of_week(t_ns):
    when = reference_time(t_ns)
    mine = receiver_time(t_ns)
    assert mine[:7] == (when.year, when.month, when.day, when.hour, when.minute, when.second, when.microsecond)
    assert mine.tow_ms == reference_tow_ms(when)


@settings(max_examples=3000, deadline=None)
@given(t_ns=TIMES, lat=st.floats(-89.9, 89.9), lon=st.floats(-179.9, 179.9), alt=st.floats(-500, 9000),
       valid=st.booleans(), speed=st.floats(-5, 80), accel=st.floats(-15, 15), heading=st.floats(-20, 20),
       std=st.sampled_from((0.02, 0.3)) | st.floats(0, 20))
def test_ubx_epoch_is_the_reference_byte_for_byte(t_ns, lat, lon, alt, valid, speed, accel, heading, std):
    args = (t_ns, lat, lon, alt, valid, speed, accel, heading, std)
    assert ubx_epoch(*args) == reference_ubx_epoch(*args)


@settings(max_examples=2000, deadline=None)
@given(t_ns=TIMES, lat=st.floats(-89.9, 89.9), lon=st.floats(-179.9, 179.9), alt=st.floats(-500, 9000),
       fix=st.sampled_from(FixType), std=st.floats(0, 20), speed=st.floats(-5, 80), heading=st.floats(-20, 20))
def test_nmea_epoch_is_pynmea2s_rendering_byte_for_byte(t_ns, lat, lon, alt, fix, std, speed, heading):
    args = (t_ns, lat, lon, alt, fix, std, speed, heading)
    assert nmea_epoch(*args) == reference_nmea_epoch(*args)


@settings(max_examples=2000, deadline=None)
@given(body=st.binary(min_size=4, max_size=1200))
def test_fletcher_is_pyubx2s_checksum(body):
    assert bytes(fletcher(body)) == calc_checksum(body) == bytes(fletcher(memoryview(body)))
    frame = b"\xb5\x62" + body + calc_checksum(body)
    assert fletcher_ok(frame) and fletcher_ok(bytearray(frame))
    assert not fletcher_ok(frame[:-1] + bytes([frame[-1] ^ 1]))


@settings(max_examples=500, deadline=None)
@given(cls=st.integers(0, 255), msg_id=st.integers(0, 255), payload=st.binary(max_size=300))
def test_ubx_frame_is_the_reference(cls, msg_id, payload):
    assert ubx_frame(cls, msg_id, payload) == reference_frame(cls, msg_id, payload)


def test_the_edges_of_the_formats():
    """No fix, a negative speed, a heading of exactly North, a week's last millisecond."""
    week_end = (5 * 86400 + 16 * 3600) * S - 1
    for t_ns in (0, week_end, week_end + 1, -1, -S):
        for args in ((t_ns, 40.0, -83.0, 200.0, False, -1.0, 0.0, math.pi / 2, 0.02),
                     (t_ns, -33.9, 151.2, -20.0, True, 0.0, -9.81, -math.pi, 0.3)):
            assert ubx_epoch(*args) == reference_ubx_epoch(*args)
        for fix in FixType:
            args = (t_ns, -33.9, 151.2, 12.0, fix, 0.02, -3.0, math.pi / 2)
            assert nmea_epoch(*args) == reference_nmea_epoch(*args)
