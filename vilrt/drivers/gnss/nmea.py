"""NMEA 0183 codec (pynmea2): GGA, GST, RMC, VTG, HDT and THS into `Observation`s.

Devices: every GNSS receiver speaks it (u-blox F9P/F9R, Septentrio mosaic/AsteRx, Trimble,
NovAtel, Emlid Reach); dual-antenna and INS units add HDT/THS heading. A sentence must carry
its checksum (`*hh`); checksum, syntax, unknown type and non-finite fields are counted drops.
Sentences without a time field (VTG, HDT, THS) belong to the epoch of the last timed one.
"""

from __future__ import annotations

import math

import pynmea2

from vilrt.drivers.gnss.epoch import FixType, Observation
from vilrt.drivers.gnss.stream_framing import DropCounter

MAX_SENTENCE = 120  # NMEA allows 82 bytes; receivers' proprietary sentences run somewhat longer
KNOT_MPS = 1852.0 / 3600.0
GGA_FIX = {0: FixType.NO_FIX, 1: FixType.SINGLE, 2: FixType.DGPS, 3: FixType.DGPS, 4: FixType.RTK_FIXED,
           5: FixType.RTK_FLOAT, 6: FixType.DEAD_RECKONING}


class THS(pynmea2.TalkerSentence):
    """True heading and status (IEC 61162-1; the successor of HDT), missing from pynmea2."""

    fields = (("Heading", "heading", float), ("Mode indicator", "mode"))


def ned_deg_to_enu_rad(deg: float) -> float:
    """A bearing (degrees clockwise from true North) as an ENU angle (radians from East, CCW)."""
    return math.remainder(math.pi / 2 - math.radians(deg), math.tau)


def _seconds_of_day(ts) -> float:
    return ts.hour * 3600.0 + ts.minute * 60.0 + ts.second + ts.microsecond * 1e-6


def _float(text: str) -> float | None:
    return float(text) if text not in ("", None) else None


class NmeaCodec:
    name = "NMEA"
    sync = b"$"

    def __init__(self) -> None:
        self._time_s = math.nan  # receiver time of the last timed sentence

    def frame_length(self, buf: bytearray, start: int) -> int:
        end = buf.find(b"\n", start, start + MAX_SENTENCE)
        restart = buf.find(b"$", start + 1, end if end >= 0 else start + MAX_SENTENCE)
        if restart >= 0:
            return -1  # a new sentence began before this one ended
        if end >= 0:
            return end + 1 - start
        return -1 if len(buf) - start >= MAX_SENTENCE else 0

    def decode(self, frame: bytes, drops: DropCounter) -> list[Observation] | None:
        line = frame.decode("ascii", "replace").strip()
        try:
            msg = pynmea2.parse(line, check=True)
        except pynmea2.ChecksumError:
            drops.add("checksum", line)
            return []
        except pynmea2.SentenceTypeError:
            drops.add("unknown", line[:16])
            return []
        except (pynmea2.ParseError, ValueError) as exc:
            drops.add("malformed", f"{line}: {exc}")
            return []
        try:
            values = self._values(msg)
        except (ValueError, TypeError, AttributeError) as exc:
            drops.add("malformed", f"{line}: {exc}")
            return []
        if values is None:
            drops.add("unknown", line[:16])
            return []
        if not all(map(math.isfinite, values.values())):  # values are numbers (a FixType is an int)
            drops.add("nan", line)
            return []
        if not values:
            return []
        if math.isnan(self._time_s):
            drops.add("untimed", line[:16])  # no timed sentence yet: no epoch to attach it to
            return []
        return [Observation(self._time_s, values)]

    def _values(self, msg) -> dict | None:
        """The epoch fields of one sentence (None: a sentence type this driver does not use)."""
        kind = msg.sentence_type
        if getattr(msg, "timestamp", None) is not None:
            self._time_s = _seconds_of_day(msg.timestamp)
        if kind == "GGA":
            fix = GGA_FIX.get(int(msg.gps_qual or 0), FixType.NO_FIX)
            values: dict = {"fix": fix, "sats": int(msg.num_sats or 0)}
            if fix != FixType.NO_FIX:
                values.update(lat_deg=float(msg.latitude), lon_deg=float(msg.longitude),
                              alt_m=float(msg.altitude or 0.0) + float(_float(msg.geo_sep) or 0.0))
            if (age := _float(msg.age_gps_data)) is not None:
                values["corr_age_s"] = age
            return values
        if kind == "GST":
            pairs = (("std_n_m", msg.std_dev_latitude), ("std_e_m", msg.std_dev_longitude), ("std_u_m", msg.std_dev_altitude))
            return {k: float(v) for k, v in pairs if v is not None}
        if kind == "RMC":
            if msg.status != "A":
                return {}
            return self._motion(msg.spd_over_grnd, msg.true_course)
        if kind == "VTG":
            return self._motion(msg.spd_over_grnd_kts, msg.true_track)
        if kind in ("HDT", "THS"):
            if kind == "THS" and msg.mode == "V":
                return {}
            return {"heading_rad": ned_deg_to_enu_rad(float(msg.heading))} if msg.heading not in (None, "") else {}
        return None

    @staticmethod
    def _motion(knots, course_deg) -> dict:
        values = {}
        if knots not in (None, ""):
            values["speed_mps"] = float(knots) * KNOT_MPS
        if course_deg not in (None, ""):
            values["course_rad"] = ned_deg_to_enu_rad(float(course_deg))
        return values
