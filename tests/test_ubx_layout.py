"""Precompiled UBX payload layouts against pyubx2, the oracle: random payloads, whole frames."""

from __future__ import annotations

import logging
import random

import pytest
from pyubx2 import GET, VALCKSUM, UBXReader
from pyubx2.ubxhelpers import calc_checksum

from vilrt.drivers.gnss.stream_framing import DropCounter
from vilrt.drivers.gnss.ubx import PRECOMPILED, UbxCodec
from vilrt.drivers.gnss.ubx_layout import UbxLayout, fletcher_ok

LOG = logging.getLogger("test_ubx_layout")


def frame_of(layout: UbxLayout, payload: bytes) -> bytes:
    body = bytes((layout.msg_class, layout.msg_id)) + len(payload).to_bytes(2, "little") + payload
    return b"\xb5\x62" + body + calc_checksum(body)


def public(msg) -> dict:
    """pyubx2's attributes of a message, by name."""
    return {k: v for k, v in vars(msg).items() if not k.startswith("_") and k != "identity"}


def attributes(msg) -> dict:
    """A layout message's attributes, by name."""
    return {k: getattr(msg, k) for k in msg.attributes}


@pytest.mark.parametrize("identity", PRECOMPILED)
def test_parse_gives_pyubx2s_attributes_values_and_types(identity):
    layout = UbxLayout(identity)
    rng = random.Random(identity)
    for _ in range(300):
        payload = rng.randbytes(layout.length)
        ref = UBXReader.parse(frame_of(layout, payload), validate=VALCKSUM, msgmode=GET)
        mine = layout.parse(payload)
        assert mine.identity == ref.identity
        assert attributes(mine) == public(ref)
        assert {k: type(v) for k, v in attributes(mine).items()} == {k: type(v) for k, v in public(ref).items()}


@pytest.mark.parametrize("identity", PRECOMPILED)
def test_codec_observations_equal_the_pyubx2_path(identity):
    """The codec on its layouts and the codec with none (everything through pyubx2) agree,
    observation for observation and drop for drop, on random payloads: fixes, no fixes, NaN-free."""
    layout = UbxLayout(identity)
    fast, slow = UbxCodec(), UbxCodec()
    slow._layouts = {}
    fast_drops, slow_drops = DropCounter(LOG, "fast"), DropCounter(LOG, "slow")
    rng = random.Random(identity)
    for _ in range(300):
        frame = frame_of(layout, rng.randbytes(layout.length))
        assert fast.decode(frame, fast_drops) == slow.decode(frame, slow_drops)
    assert fast_drops.counts == slow_drops.counts


def test_a_bad_checksum_is_counted_as_before():
    layout = UbxLayout("NAV-PVT")
    frame = bytearray(frame_of(layout, bytes(layout.length)))
    frame[-1] ^= 0xFF
    assert not fletcher_ok(frame)
    drops = DropCounter(LOG, "t")
    assert UbxCodec().decode(bytes(frame), drops) is None
    assert drops.counts == {"checksum": 1}


def test_definitions_that_are_not_flat_are_refused_at_start_up():
    with pytest.raises(ValueError, match="NAV-SAT"):
        UbxLayout("NAV-SAT")  # a repeating group per satellite
