"""GNSS / INS drivers on a real pty pair: every message kind parsed into the sensor records, and
every kind of bad input a counted drop (never an exception), the stream carrying on after it."""

import math

import pytest

from gnss_helpers import Rig, nmea, ubx
from vilrt.drivers.gnss.epoch import FixType
from vilrt.drivers.gnss.geodesy import LocalFrame
from vilrt.drivers.gnss.sensors_config import GeodesyConfig
from vilrt.plant.receivers import ubx_epoch

GEO = GeodesyConfig()
FRAME = LocalFrame(GEO.origin_lat_deg, GEO.origin_lon_deg, GEO.origin_alt_m)
LAT, LON, ALT = FRAME.to_geodetic(120.0, -35.0, 0.0)  # 120 m East, 35 m South of the origin


def ddmm(deg, width):
    a = abs(deg)
    return f"{int(a):0{width}d}{(a - int(a)) * 60:011.8f}"


def gga(hms="101500.00", quality=4, lat=LAT, lon=LON, lat_text=None):
    pos = f"{lat_text or ddmm(lat, 2)},{'N' if lat >= 0 else 'S'},{ddmm(lon, 3)},{'E' if lon >= 0 else 'W'}" if quality else ",,,"
    return nmea(f"GNGGA,{hms},{pos},{quality},12,0.7,{ALT:.3f},M,0.0,M,1.4,0001")


def gst(hms="101500.00", n="0.012", e="0.018"):
    return nmea(f"GNGST,{hms},0.02,0.02,0.01,0.0,{n},{e},0.030")


@pytest.fixture
def gnss(tmp_path):
    rig = Rig(tmp_path)
    yield rig
    rig.close()


@pytest.fixture
def ins(tmp_path):
    rig = Rig(tmp_path, "ins", protocols=("ubx",))
    yield rig
    rig.close()


def test_nmea_epoch_gga_gst_rmc_vtg_hdt_gives_one_rtk_record(gnss):
    gnss.send(gga() + gst() + nmea(f"GNRMC,101500.00,A,{ddmm(LAT, 2)},N,{ddmm(-LON, 3)},W,19.438,90.00,150626,,,R,V")
              + nmea("GNVTG,90.00,T,,M,19.438,N,36.000,K,R") + nmea("GNHDT,90.00,T"))
    [r] = gnss.poll()
    assert r["x_m"] == pytest.approx(120.0, abs=1e-3) and r["y_m"] == pytest.approx(-35.0, abs=1e-3)
    assert r["fix_type"] == FixType.RTK_FIXED and r["sats"] == 12 and r["corr_age_s"] == pytest.approx(1.4)
    assert (r["std_n_m"], r["std_e_m"]) == (pytest.approx(0.012), pytest.approx(0.018))
    assert r["speed_mps"] == pytest.approx(10.0, abs=1e-3)  # 19.438 kn
    assert r["fix_time_s"] == 10 * 3600 + 15 * 60
    assert r["clock_offset_s"] == pytest.approx(gnss.now_ns * 1e-9 - r["fix_time_s"])
    assert gnss.drops.total() == 0


@pytest.mark.parametrize("quality, fix", [(1, FixType.SINGLE), (2, FixType.DGPS), (5, FixType.RTK_FLOAT),
                                          (6, FixType.DEAD_RECKONING), (0, FixType.NO_FIX)])
def test_gga_quality_maps_to_the_fix_type_and_no_fix_is_published_without_a_position(gnss, quality, fix):
    gnss.send(gga(quality=quality) + gst())
    [r] = gnss.poll()
    assert r["fix_type"] == fix
    assert math.isnan(r["x_m"]) == (fix == FixType.NO_FIX)


def test_ths_heading_carries_the_lever_arm_to_the_reference_point(tmp_path):
    from dataclasses import replace

    rig = Rig(tmp_path, geodesy=replace(GEO, antenna_forward_m=1.5))
    try:
        rig.send(gga() + gst() + nmea("GNTHS,0.00,A"))  # heading North: the reference point is 1.5 m South
        [r] = rig.poll()
        assert r["x_m"] == pytest.approx(120.0, abs=1e-3) and r["y_m"] == pytest.approx(-36.5, abs=1e-3)
    finally:
        rig.close()


def test_ubx_nav_pvt_and_esf_ins_give_one_ins_record(ins):
    ins.send(ubx_epoch(3 * 10**9, LAT, LON, ALT, True, 12.5, -0.7, math.pi / 2, 0.02))  # heading North
    [r] = ins.poll()
    assert r["speed_mps"] == pytest.approx(12.5) and r["accel_mps2"] == pytest.approx(-0.7)
    assert r["heading_rad"] == pytest.approx(math.pi / 2, abs=1e-6)
    assert r["speed_std_mps"] == pytest.approx(0.02) and r["heading_std_rad"] == pytest.approx(math.radians(0.2))
    assert r["fix_type"] == FixType.RTK_FIXED and r["sats"] == 14
    assert ins.drops.total() == 0


def test_ubx_nav_att_heading_and_an_invalid_solution(ins):
    pvt_esf = ubx_epoch(3 * 10**9, LAT, LON, ALT, True, 5.0, 0.0, 0.0, 0.02)
    itow = int.from_bytes(pvt_esf[6:10], "little")
    att = ubx(0x01, 0x05, "<IB3xiiiIII", itow, 0, 0, 0, 4500000, 0, 0, 50000)  # heading 45 deg (NE), acc 0.5 deg
    ins.send(pvt_esf + att)
    [r] = ins.poll()
    assert r["heading_rad"] == pytest.approx(math.pi / 4) and r["heading_std_rad"] == pytest.approx(math.radians(0.5))
    ins.send(ubx_epoch(4 * 10**9, LAT, LON, ALT, False, 5.0, 0.0, 0.0, 0.02))  # no fix, acceleration invalid
    ins.send(ubx_epoch(5 * 10**9, LAT, LON, ALT, True, 5.0, 0.0, 0.0, 0.02))
    r = ins.poll()[0]
    assert r["fix_type"] == FixType.NO_FIX and math.isnan(r["accel_mps2"])


def test_ubx_nav_pvt_cov_relposned_on_the_gnss_side(gnss):
    pvt = ubx_epoch(3 * 10**9, LAT, LON, ALT, True, 5.0, 0.0, 0.0, 0.02)[:100]
    itow = int.from_bytes(pvt[6:10], "little")
    cov = ubx(0x01, 0x36, "<IBBB9x12f", itow, 0, 1, 1, 0.0004, 0, 0, 0.0009, 0, 0.0025, 0.01, 0, 0, 0.01, 0, 0.04)
    flags = 1 | 1 << 2 | 2 << 3 | 1 << 8  # gnssFixOK, relPosValid, carrSoln fixed, relPosHeadingValid
    rel = ubx(0x01, 0x3C, "<BBHIiiiii4xbbbbIIIII4xI", 1, 0, 0, itow, 0, 100, 0, 100, 18000000, 0, 0, 0, 0,
              10, 10, 10, 10, 30000, flags)  # heading 180 deg (South)
    gnss.send(pvt + cov + rel)
    [r] = gnss.poll()
    assert r["x_m"] == pytest.approx(120.0, abs=0.02) and r["y_m"] == pytest.approx(-35.0, abs=0.02)
    assert (r["std_n_m"], r["std_e_m"]) == (pytest.approx(0.02), pytest.approx(0.03))  # NAV-COV over NAV-PVT hAcc
    assert r["fix_type"] == FixType.RTK_FIXED
    assert gnss.drops.total() == 0


def test_garbage_wrong_checksums_truncation_unknown_and_nan_are_counted_by_kind(gnss):
    good = gga() + gst()
    bad_nmea = bytearray(gga("101500.10"))
    bad_nmea[-4:-2] = b"00" if bad_nmea[-4:-2] != b"00" else b"11"
    bad_ubx = bytearray(ubx_epoch(3 * 10**9, LAT, LON, ALT, True, 5.0, 0.0, 0.0, 0.02)[:100])
    bad_ubx[-1] ^= 0xFF
    gnss.send(b"\x00\xffnoise\r\n" + bytes(bad_nmea) + bytes(bad_ubx) + gga("101500.20")[:30]
              + nmea("GPXYZ,1,2") + ubx(0x0A, 0x04, "<30s", b"ROM CORE") + gst("101500.30", n="nan")
              + gga("101500.40", lat_text="nan") + good)
    records = gnss.poll()
    # the noise, the cut sentence's rest and the corrupt UBX frame's body (resync after its marker)
    assert gnss.drops["garbage"] == 9 + 29 + 99
    assert gnss.drops["checksum"] == 2
    assert gnss.drops["truncated"] == 1
    assert gnss.drops["unknown"] == 2  # an unknown NMEA sentence, a UBX message the driver does not use
    assert gnss.drops["nan"] == 1
    assert gnss.drops["malformed"] == 1  # latitude "nan" is no DDMM.MMM
    assert [round(r["fix_time_s"], 1) for r in records][-1] == 36900.0  # the good epoch still came through
    assert records[-1]["x_m"] == pytest.approx(120.0, abs=1e-3)


def test_a_sentence_split_across_reads_is_one_epoch(gnss):
    data = gga() + gst()
    gnss.send(data[:37])
    assert gnss.poll() == []
    gnss.send(data[37:])
    [r] = gnss.poll()
    assert r["std_e_m"] == pytest.approx(0.018) and gnss.drops.total() == 0
