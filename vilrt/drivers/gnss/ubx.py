"""u-blox UBX codec (pyubx2): NAV-PVT, NAV-COV, NAV-RELPOSNED, NAV-ATT and ESF-INS.

Devices: u-blox ZED-F9P (RTK: NAV-PVT carrSoln, NAV-COV, NAV-RELPOSNED of a moving-base pair
for heading), ZED-F9R / NEO-M8L / NEO-M8U dead-reckoning receivers with sensor fusion (the INS
driver: NAV-PVT speed and vehicle heading, NAV-ATT attitude, ESF-INS gravity-free acceleration
at up to 30 Hz on the F9R, higher on the M8U/F9K-class units). A frame is sync 0xB5 0x62, class,
id, little-endian payload length, payload, 8-bit Fletcher checksum. Checksum failures resync
after the marker; unknown ids, wrong payload lengths and non-finite values are counted drops.
The two messages of every INS epoch are decoded on layouts precompiled from pyubx2's own
definitions (`vilrt.drivers.gnss.ubx_layout`), the rest by pyubx2.
"""

from __future__ import annotations

import math

from pyubx2 import GET, VALCKSUM, UBXReader
from pyubx2.exceptions import UBXMessageError, UBXParseError, UBXTypeError

from vilrt.drivers.gnss.epoch import FixType, Observation
from vilrt.drivers.gnss.nmea import ned_deg_to_enu_rad
from vilrt.drivers.gnss.stream_framing import DropCounter
from vilrt.drivers.gnss.ubx_layout import UbxLayout, fletcher_ok

MAX_PAYLOAD = 4096


def pvt_fix(msg) -> FixType:
    """NAV-PVT fixType / gnssFixOk / diffSoln / carrSoln as one `FixType`."""
    if msg.fixType == 1:
        return FixType.DEAD_RECKONING
    if msg.fixType not in (2, 3, 4) or not msg.gnssFixOk:
        return FixType.NO_FIX
    if msg.carrSoln == 2:
        return FixType.RTK_FIXED
    if msg.carrSoln == 1:
        return FixType.RTK_FLOAT
    return FixType.DGPS if msg.diffSoln else FixType.SINGLE


def _pvt(msg) -> dict:
    values = {"fix": pvt_fix(msg), "sats": int(msg.numSV), "speed_mps": msg.gSpeed * 1e-3,
              "speed_std_mps": msg.sAcc * 1e-3, "course_rad": ned_deg_to_enu_rad(msg.headMot)}
    if values["fix"] >= FixType.SINGLE:
        h_std = msg.hAcc * 1e-3  # u-blox's horizontal accuracy estimate, taken per axis
        values.update(lat_deg=float(msg.lat), lon_deg=float(msg.lon), alt_m=msg.height * 1e-3,
                      std_n_m=h_std, std_e_m=h_std, std_u_m=msg.vAcc * 1e-3)
    if msg.headVehValid:
        values.update(heading_rad=ned_deg_to_enu_rad(msg.headVeh), heading_std_rad=math.radians(msg.headAcc))
    return values


def _cov(msg) -> dict:
    values = {}
    if msg.posCovValid:
        values.update(std_n_m=math.sqrt(msg.posCovNN), std_e_m=math.sqrt(msg.posCovEE), std_u_m=math.sqrt(msg.posCovDD))
    if msg.velCovValid:
        values["speed_std_mps"] = math.sqrt(0.5 * (msg.velCovNN + msg.velCovEE))
    return values


def _relposned(msg) -> dict:
    if not (msg.relPosValid and msg.relPosHeadingValid):
        return {}
    return {"heading_rad": ned_deg_to_enu_rad(msg.relPosHeading), "heading_std_rad": math.radians(msg.accHeading)}


def _att(msg) -> dict:
    return {"heading_rad": ned_deg_to_enu_rad(msg.heading), "heading_std_rad": math.radians(msg.accHeading)}


def _esf_ins(msg) -> dict:
    return {"accel_mps2": float(msg.xAccel)} if msg.xAccelValid else {}


HANDLERS = {"NAV-PVT": _pvt, "NAV-COV": _cov, "NAV-RELPOSNED": _relposned, "NAV-ATT": _att, "ESF-INS": _esf_ins}


PRECOMPILED = ("NAV-PVT", "ESF-INS")  # every epoch of the INS (100 Hz on the bench): decoded without pyubx2


class UbxCodec:
    name = "UBX"
    sync = b"\xb5\x62"

    def __init__(self) -> None:
        self._layouts = {(lay.msg_class, lay.msg_id, 8 + lay.length): lay for lay in map(UbxLayout, PRECOMPILED)}

    def frame_length(self, buf: bytearray, start: int) -> int:
        if len(buf) - start < 6:
            return 0
        length = buf[start + 4] | buf[start + 5] << 8
        if length > MAX_PAYLOAD:
            return -1
        n = 8 + length
        return n if len(buf) - start >= n else 0

    @staticmethod
    def _parse(frame: bytes, drops: DropCounter):
        """pyubx2's message, or None (bad checksum) / [] (malformed), each counted."""
        try:
            return UBXReader.parse(frame, validate=VALCKSUM, msgmode=GET)
        except UBXParseError as exc:
            if "checksum" in str(exc).lower():
                drops.add("checksum", f"UBX class 0x{frame[2]:02x} id 0x{frame[3]:02x}")
                return None
            drops.add("malformed", str(exc))
            return []
        except (UBXMessageError, UBXTypeError, ValueError, KeyError) as exc:
            drops.add("malformed", str(exc))
            return []

    def decode(self, frame: bytes, drops: DropCounter) -> list[Observation] | None:
        layout = self._layouts.get((frame[2], frame[3], len(frame)))
        if layout is not None and fletcher_ok(frame):
            msg = layout.parse(frame[6:-2])
        else:  # every other message, and a precompiled one with a bad checksum (counted there)
            msg = self._parse(frame, drops)
            if msg is None or isinstance(msg, list):
                return msg
        handler = HANDLERS.get(msg.identity)
        if handler is None:
            drops.add("unknown", f"UBX {msg.identity}")
            return []
        try:
            values = handler(msg)
        except (AttributeError, TypeError, ValueError) as exc:  # a payload of the wrong length or version
            drops.add("malformed", f"UBX {msg.identity}: {exc}")
            return []
        if not all(map(math.isfinite, values.values())):  # values are numbers (a FixType is an int)
            drops.add("nan", f"UBX {msg.identity}")
            return []
        return [Observation(msg.iTOW * 1e-3, values)] if values else []
