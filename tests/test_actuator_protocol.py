"""actuators.dbc frames: encode/decode, counter, checksum, one-pedal-at-a-time convention."""

import cantools
import pytest

from vilrt.drivers.actuator_protocol import (
    PEDAL_CMD_ID,
    CounterCheck,
    SecuredMessage,
    checksum_ok,
    frame_checksum,
    frame_counter,
)
from vilrt.drivers.crc import crc8_j1850, crc8_leaf
from vilrt.drivers.dbc import load_dbc


# The first 32 entries of the Nissan LBC CRC-8 lookup table as published in the Leaf CAN-bridge
# firmware (dalathegreat/leaf_can_bridge_3_port, `crctable[256]` in its main source): with init 0
# and no xor-out, the CRC of the single byte b is table[b].
LEAF_CRC_TABLE_HEAD = (0, 133, 143, 10, 155, 30, 20, 145, 179, 54, 60, 185, 40, 173, 167, 34,
                       227, 102, 108, 233, 120, 253, 247, 114, 80, 213, 223, 90, 203, 78, 68, 193)


def test_crc8_j1850_catalogue_check_value():
    # CRC RevEng catalogue, CRC-8/SAE-J1850: check = 0x4B over b"123456789".
    assert crc8_j1850(b"123456789") == 0x4B


def test_crc8_leaf_matches_the_published_lookup_table():
    assert tuple(crc8_leaf(bytes([b])) for b in range(32)) == LEAF_CRC_TABLE_HEAD
    # A two-byte message is table[table[b0] ^ b1]: the table drives multi-byte frames too.
    assert crc8_leaf(bytes([1, 0x85])) == 0


def test_every_command_message_has_counter_and_checksum():
    db = load_dbc("actuators")
    for msg in db.messages:
        names = {s.name for s in msg.signals}
        assert {"Counter", "Checksum"} <= names, msg.name


def test_etc_dbc_is_the_shipped_file():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    etc_db = cantools.database.load_file(str(root / "etc" / "dbc" / "actuators.dbc"))
    assert [m.frame_id for m in etc_db.messages] == [m.frame_id for m in load_dbc("actuators").messages]


@pytest.mark.parametrize("pedal", [-1.0, -0.3521, 0.0, 0.0001, 0.75, 1.0])
def test_pedal_roundtrip_and_checksum(pedal):
    codec = SecuredMessage("PEDAL_CMD")
    frame = codec.encode({"PedalPosCmd": pedal, "Enable": 1, "EstopRequest": 0})
    assert frame.arbitration_id == PEDAL_CMD_ID and len(frame.data) == 8
    assert checksum_ok(PEDAL_CMD_ID, frame.data)
    sig = codec.decode(frame.data)
    assert sig["PedalPosCmd"] == pytest.approx(pedal, abs=0.5e-4)
    assert sig["Enable"] == 1


def test_checksum_detects_single_bit_flip_and_wrong_id():
    frame = SecuredMessage("PEDAL_CMD").encode({"PedalPosCmd": 0.5, "Enable": 1, "EstopRequest": 0})
    data = bytearray(frame.data)
    for byte in range(7):
        for bit in range(8):
            flipped = bytearray(data)
            flipped[byte] ^= 1 << bit
            assert not checksum_ok(PEDAL_CMD_ID, flipped)
    assert not checksum_ok(PEDAL_CMD_ID + 1, data)
    assert not checksum_ok(PEDAL_CMD_ID, data[:7])
    assert frame_checksum(PEDAL_CMD_ID, data) == data[7]


def test_rolling_counter_wraps_and_check_resyncs():
    codec = SecuredMessage("STEER_CMD")
    counters = [frame_counter(codec.encode({"SteerPosCmd": 0.0}).data) for _ in range(20)]
    assert counters == [k % 16 for k in range(20)]
    check = CounterCheck()
    assert check.accept(7)  # first frame: any counter
    assert check.accept(8)
    assert not check.accept(10)  # one frame lost
    assert check.accept(11)  # re-synchronised
    assert not check.accept(11)  # repeated frame
    check.reset()
    assert check.accept(3)


def test_one_pedal_at_a_time_by_construction():
    """A single signed position can never describe both pedals pressed."""
    codec = SecuredMessage("PEDAL_CMD")
    for pedal in (-0.6, 0.6):
        sig = codec.decode(codec.encode({"PedalPosCmd": pedal, "Enable": 1, "EstopRequest": 0}).data)
        accel, brake = max(sig["PedalPosCmd"], 0.0), max(-sig["PedalPosCmd"], 0.0)
        assert min(accel, brake) == 0.0 and max(accel, brake) == pytest.approx(0.6)
