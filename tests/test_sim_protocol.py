"""Protocol layer: generated code is current, framing round trips, every drop kind is counted."""

from __future__ import annotations

import ast
import math
import re
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vilrt.sim import vil_pb2
from vilrt.sim.framing import (MAX_DATAGRAM_BYTES, PROTOCOL_VERSION, TAG_BYTES, DropKind, FrameDecoder,
                               HeaderStamper, MessageType, encode)
from vilrt.sim.sequence import SequenceWindow

SIM_DIR = Path(__file__).resolve().parents[1] / "vilrt" / "sim"


def _serialized_descriptor(pb2_source: str) -> bytes:
    """The schema embedded in generated code (independent of the generator's version banner)."""
    match = re.search(r"AddSerializedFile\((b'.*?')\)\n", pb2_source, flags=re.S)
    assert match, "no serialized descriptor in generated code"
    return ast.literal_eval(match.group(1))


def test_generated_code_is_current(tmp_path):
    """vil_pb2.py is committed; regenerating it from vil.proto must embed the same schema."""
    subprocess.run([sys.executable, "-m", "grpc_tools.protoc", f"-I{SIM_DIR}", f"--python_out={tmp_path}",
                    str(SIM_DIR / "vil.proto")], check=True)
    fresh = _serialized_descriptor((tmp_path / "vil_pb2.py").read_text())
    committed = _serialized_descriptor((SIM_DIR / "vil_pb2.py").read_text())
    assert fresh == committed, "vil.proto changed: regenerate vilrt/sim/vil_pb2.py (see vil.proto header)"
    assert committed == vil_pb2.DESCRIPTOR.serialized_pb


def _messages():
    sub = vil_pb2.Subscription(subscribe=True, ok=True)
    sub.identification.vehicle_id = 7
    sub.probe.x_m = 1.5
    v2sim = vil_pb2.V2Sim(vehicle_id=7, ok=True, round_trip_delay_s=0.004)
    v2sim.probe.velocity_mps = 12.5
    v2sim.probe.heading_rad = -0.3
    sim2v = vil_pb2.Sim2V(recipient_vehicle_id=7, has_leader=True, echo_client_send_ns=11, echo_server_receive_ns=22)
    sim2v.vehicles.add(vehicle_id=3, dx_m=25.0, velocity_mps=10.0, acceleration_mps2=-0.4)
    v2v = vil_pb2.V2V(vehicle_id=3, recipient_vehicle_id=7, step_s=1.0, terminal_velocity_mps=9.0)
    v2v.longitudinal_m.extend([1.0, 2.5, 4.0])
    return [sub, v2sim, sim2v, v2v]


@pytest.mark.parametrize("index", range(4))
def test_every_message_type_round_trips_with_its_preamble(index):
    msg = _messages()[index]
    stamper = HeaderStamper(session_id=99)
    data = encode(stamper.stamp(msg, send_time_ns=123456789))
    assert data[0] == [0x16, 0x43, 0xEC, 0x6B][index]
    assert struct.unpack(">H", data[1:3])[0] == len(data) - 3
    decoder = FrameDecoder()
    out = decoder.decode(data)
    assert out == msg and decoder.accept_sequence(out)
    assert out.header.protocol_version == PROTOCOL_VERSION
    assert out.header.session_id == 99 and out.header.sequence == 1 and out.header.send_time_ns == 123456789
    assert decoder.total_dropped == 0


def _framed(mtype: int, payload: bytes) -> bytes:
    return bytes([mtype]) + struct.pack(">H", len(payload)) + payload


def test_each_malformation_is_counted_by_its_kind():
    stamper = HeaderStamper(session_id=5)
    good = encode(stamper.stamp(vil_pb2.V2Sim(vehicle_id=1), 1))
    nan_msg = vil_pb2.V2Sim(vehicle_id=1)
    nan_msg.probe.x_m = math.nan
    old = vil_pb2.V2Sim(vehicle_id=1)
    stamper.stamp(old, 2)
    old.header.protocol_version = PROTOCOL_VERSION + 1
    no_header = vil_pb2.V2Sim(vehicle_id=1)
    cases = {
        DropKind.WRONG_PREAMBLE: b"\x00" + good[1:],
        DropKind.TRUNCATED: good[:-2],
        DropKind.OVERSIZED: good + b"\x00",
        DropKind.UNDECODABLE: _framed(MessageType.V2SIM, b"\xff\xff\xff\xff"),
        DropKind.WRONG_VERSION: _framed(MessageType.V2SIM, old.SerializeToString()),
        DropKind.INVALID_VALUE: encode(stamper.stamp(nan_msg, 3)),
    }
    decoder = FrameDecoder()
    for kind, data in cases.items():
        before = list(decoder.drops)
        assert decoder.decode(data) is None, kind
        assert [b - a for a, b in zip(before, decoder.drops)] == [int(k == kind) for k in DropKind], kind
    assert decoder.decode(_framed(MessageType.V2SIM, no_header.SerializeToString())) is None
    assert decoder.drops[DropKind.UNDECODABLE] == 2
    assert decoder.decode(b"") is None and decoder.decode(b"\x43\x00") is None
    assert decoder.drops[DropKind.TRUNCATED] == 3
    assert decoder.decode(b"\x43" * (MAX_DATAGRAM_BYTES + 1)) is None
    assert decoder.drops[DropKind.OVERSIZED] == 2


def test_duplicates_and_reordering_are_dropped_and_a_new_session_restarts_the_sequence():
    decoder = FrameDecoder()
    first, second = HeaderStamper(1), HeaderStamper(2)
    m1 = encode(first.stamp(vil_pb2.V2Sim(vehicle_id=1), 10))
    m2 = encode(first.stamp(vil_pb2.V2Sim(vehicle_id=1), 20))
    accepted = [decoder.accept_sequence(decoder.decode(d)) for d in (m2, m1, m2)]
    assert accepted == [True, False, False]
    assert decoder.drops[DropKind.OUT_OF_ORDER] == 2
    # other message types of the same sender keep their own sequence
    assert decoder.accept_sequence(decoder.decode(encode(first.stamp(vil_pb2.V2V(vehicle_id=1), 30))))
    # a restarted sender (new session) starts again at sequence 1
    assert decoder.accept_sequence(decoder.decode(encode(second.stamp(vil_pb2.V2Sim(vehicle_id=1), 40))))


def test_encode_refuses_a_message_larger_than_a_datagram():
    v2v = vil_pb2.V2V()
    v2v.longitudinal_m.extend([1.0] * 400)
    with pytest.raises(ValueError):
        encode(HeaderStamper(1).stamp(v2v, 1))


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=1500))
def test_decoder_never_raises_and_counts_each_datagram_once(data):
    decoder = FrameDecoder()
    msg = decoder.decode(data)
    if msg is None:
        assert decoder.total_dropped == 1
    else:
        assert decoder.total_dropped == 0 and decoder.accept_sequence(msg) and decoder.accepted == 1


# --- sequence windows (vilrt.sim.sequence) ---------------------------------------------------------
def _offer_all(window: SequenceWindow, sequences) -> list[str]:
    return [window.offer(s).value for s in sequences]


def test_a_jump_beyond_the_window_is_ignored_and_the_stream_goes_on():
    w = SequenceWindow(window=20, resync_run=3)
    assert _offer_all(w, [5, 6, 6 + 10**6, 7, 27, 48]) == ["accepted", "accepted", "jump", "accepted", "accepted", "jump"]
    assert w.anchor == 27
    # jumps that are not consistent with each other never re-anchor, however many
    assert set(_offer_all(w, [10**9 - 10**6 * i for i in range(50)])) == {"jump"} and w.anchor == 27


def test_a_consistent_run_beyond_the_window_re_anchors_the_stream():
    w = SequenceWindow(window=20, resync_run=3)
    # the sender really jumped (a loss longer than the window): three messages re-anchor
    assert _offer_all(w, [1, 500, 501, 503, 504]) == ["accepted", "jump", "jump", "resynced", "accepted"]
    # an in-window message ends a run
    assert _offer_all(w, [900, 901, 505, 902, 903]) == ["jump", "jump", "accepted", "jump", "jump"]


def test_a_forged_in_window_jump_is_undone_by_the_real_senders_run_unless_authenticated():
    w = SequenceWindow(window=20, resync_run=3)
    assert _offer_all(w, [10, 30, 11, 12, 13, 14]) == ["accepted", "accepted", "old", "old", "resynced", "accepted"]
    keyed = SequenceWindow(window=20, resync_run=3, backward_resync=False)
    # with a key nothing can be forged: a run behind the anchor is a replay and stays dropped
    assert _offer_all(keyed, [10, 11, 12, 13, 1, 2, 3, 4, 5, 12, 14]) == ["accepted"] * 4 + ["old"] * 6 + ["accepted"]


def test_the_decoder_counts_jumps_and_resyncs():
    decoder = FrameDecoder()
    stamper = HeaderStamper(4)
    messages = [stamper.stamp(vil_pb2.V2Sim(vehicle_id=1), 1) for _ in range(3)]
    forged = vil_pb2.V2Sim(vehicle_id=1)
    forged.CopyFrom(messages[0])
    forged.header.sequence = 10**6
    assert [decoder.accept_sequence(m) for m in (messages[0], forged, messages[1], messages[2])] == [True, False, True, True]
    assert decoder.drops[DropKind.SEQUENCE_JUMP] == 1 and decoder.resyncs == 0


# --- authentication ---------------------------------------------------------------------------------
KEY = b"k" * 32


def test_a_tagged_datagram_round_trips_and_any_change_is_a_bad_tag():
    msg = _messages()[1]
    data = encode(HeaderStamper(3).stamp(msg, 1), KEY)
    assert len(data) == len(encode(msg)) + TAG_BYTES
    assert FrameDecoder(key=KEY).decode(data) == msg
    tampered = [bytes([data[0]]) + data[1:10] + bytes([data[10] ^ 1]) + data[11:],  # payload byte
                data[:-1] + bytes([data[-1] ^ 0x80]),  # tag byte
                encode(msg, b"another key of thirty-two bytes!")]
    decoder = FrameDecoder(key=KEY)
    assert all(decoder.decode(d) is None for d in tampered)
    assert decoder.drops[DropKind.BAD_TAG] == 3 and decoder.total_dropped == 3


def test_ends_that_disagree_on_authentication_count_bad_tags():
    msg = encode(HeaderStamper(3).stamp(_messages()[0], 1))
    keyed, keyless = FrameDecoder(key=KEY), FrameDecoder()
    assert keyed.decode(msg) is None and keyed.drops[DropKind.BAD_TAG] == 1  # no tag
    assert keyless.decode(encode(_messages()[0], KEY)) is None and keyless.drops[DropKind.BAD_TAG] == 1
    assert keyed.decode(msg + b"\x00" * 5) is None and keyed.drops[DropKind.TRUNCATED] == 1  # a cut tag


@settings(max_examples=1000, deadline=None)
@given(st.binary(max_size=1500))
def test_a_keyed_decoder_never_raises_and_counts_each_datagram_once(data):
    decoder = FrameDecoder(key=KEY)
    assert decoder.decode(data) is None and decoder.total_dropped == 1
