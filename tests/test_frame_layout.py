"""Precompiled DBC frame layouts against cantools, the oracle: random signal values both ways."""

from __future__ import annotations

import random

import cantools
import pytest

from vilrt.drivers.dbc import load_dbc
from vilrt.drivers.frame_layout import FrameLayout

MESSAGES = [(dbc, m.name) for dbc in ("actuators", "leaf_evcan") for m in load_dbc(dbc).messages]

MUX_DBC = """VERSION ""
BU_: A
BO_ 100 MUXED: 8 A
 SG_ Mux M : 0|8@1+ (1,0) [0|255] "" A
 SG_ Low m0 : 8|8@1+ (1,0) [0|255] "" A
"""


def random_physical(message, rng: random.Random) -> dict[str, float]:
    """A physical value for every signal from a uniformly drawn raw value over its full width."""
    values = {}
    for s in message.signals:
        raw = rng.randrange(-(1 << (s.length - 1)), 1 << (s.length - 1)) if s.is_signed else rng.randrange(1 << s.length)
        values[s.name] = raw * s.scale + s.offset
    return values


@pytest.fixture(params=MESSAGES, ids=[name for _, name in MESSAGES])
def compiled(request):
    """(cantools message, its FrameLayout, a random source seeded by the message name)."""
    dbc, name = request.param
    message = load_dbc(dbc).get_message_by_name(name)
    return message, FrameLayout(message), random.Random(name)


def test_encode_matches_cantools_byte_for_byte(compiled):
    message, layout, rng = compiled
    for _ in range(500):
        values = random_physical(message, rng)
        assert bytes(layout.encode(values)) == message.encode(values, scaling=True, strict=False), values


def test_decode_matches_cantools_on_random_bytes(compiled):
    message, layout, rng = compiled
    for _ in range(500):
        data = rng.randbytes(message.length)
        assert layout.decode(data) == message.decode(data, decode_choices=False, scaling=True), data.hex()


def test_wrong_length_is_a_clear_error():
    layout = FrameLayout(load_dbc("actuators").get_message_by_name("PEDAL_CMD"))
    with pytest.raises(ValueError, match="PEDAL_CMD: 7 data bytes, the DBC says 8"):
        layout.decode(bytes(7))


def test_multiplexed_message_is_refused_at_start_up():
    db = cantools.database.load_string(MUX_DBC, database_format="dbc")
    with pytest.raises(ValueError, match="multiplexed"):
        FrameLayout(db.get_message_by_name("MUXED"))
