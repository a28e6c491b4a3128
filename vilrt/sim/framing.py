"""Datagram framing and validation for the simulation link (paper Appendix "Protocol buffer
structure", Fig. CAVgpbcommunication).

A datagram is ``preamble (1 B) | payload length (uint16 big-endian) | protobuf payload``.  The
preamble byte names the message type exactly as the paper's figure (0x16 Subscription, 0x43 V2Sim,
0xEC Sim2V, 0x6B V2V).  The paper has no length field; vilrt adds it so that a truncated datagram
is told apart from an undecodable one.

:class:`FrameDecoder` validates everything a receiver gets and never raises on bad input: each
rejected datagram increments exactly one counter of :class:`DropKind` and ``decode`` returns
``None``.  ``decode`` checks framing, size, protobuf parse, protocol version and finite numbers; the
endpoint then checks origin (wrong peer, unknown client, counted through
:meth:`FrameDecoder.count`) and finally calls :meth:`FrameDecoder.accept_sequence`.

Sequence rule (vilrt choice): per ``(session_id, message type)`` the sequence must strictly
increase; a datagram whose sequence is <= the last accepted one is a duplicate or arrived out of
order and is dropped (a late 10 Hz state is worse than none).  A new ``session_id`` from the same
sender (its process restarted) starts a fresh sequence.
"""

from __future__ import annotations

import enum
import math
import struct
from typing import Union

from google.protobuf.message import DecodeError, Message

from vilrt.sim import vil_pb2

PROTOCOL_VERSION = 1
MAX_DATAGRAM_BYTES = 1400  # one Ethernet MTU; the paper's buffers are "a few hundred bytes"

_LEN = struct.Struct(">H")
FRAME_HEADER_BYTES = 1 + _LEN.size


class MessageType(enum.IntEnum):
    """Preamble byte of each message type (paper Fig. CAVgpbcommunication)."""

    SUBSCRIPTION = 0x16
    V2SIM = 0x43
    SIM2V = 0xEC
    V2V = 0x6B


_CLASS_OF = {
    MessageType.SUBSCRIPTION: vil_pb2.Subscription,
    MessageType.V2SIM: vil_pb2.V2Sim,
    MessageType.SIM2V: vil_pb2.Sim2V,
    MessageType.V2V: vil_pb2.V2V,
}
_TYPE_OF = {cls: mtype for mtype, cls in _CLASS_OF.items()}

AnyMessage = Union[vil_pb2.Subscription, vil_pb2.V2Sim, vil_pb2.Sim2V, vil_pb2.V2V]


class DropKind(enum.IntEnum):
    """Why a received datagram was dropped.  Exactly one is counted per dropped datagram."""

    WRONG_PREAMBLE = 0
    TRUNCATED = 1
    OVERSIZED = 2
    UNDECODABLE = 3
    WRONG_VERSION = 4
    INVALID_VALUE = 5  # NaN / inf in a numeric field
    OUT_OF_ORDER = 6  # duplicate or older sequence number
    UNKNOWN_CLIENT = 7  # vehicle id not subscribed (server) / not addressed to us (client)
    WRONG_PEER = 8  # datagram from an address other than the configured/subscribed peer
    UNEXPECTED_TYPE = 9  # a valid message that this endpoint never receives (e.g. Sim2V at server)


def encode(message: AnyMessage) -> bytes:
    """Serialize ``message`` and prepend its preamble and payload length."""
    payload = message.SerializeToString()
    if len(payload) + FRAME_HEADER_BYTES > MAX_DATAGRAM_BYTES:
        raise ValueError(f"{type(message).__name__} of {len(payload)} B exceeds the datagram limit")
    return bytes((_TYPE_OF[type(message)],)) + _LEN.pack(len(payload)) + payload


def _all_finite(message: Message) -> bool:
    """True when every float/double field (recursively, repeated included) is finite."""
    for field, value in message.ListFields():
        if field.type == field.TYPE_MESSAGE:
            items = value if field.is_repeated else (value,)
            if not all(_all_finite(item) for item in items):
                return False
        elif field.type in (field.TYPE_DOUBLE, field.TYPE_FLOAT):
            items = value if field.is_repeated else (value,)
            if not all(math.isfinite(item) for item in items):
                return False
    return True


class FrameDecoder:
    """Validating decoder with per-kind drop counters.

    ``decode(datagram)`` returns the parsed message, or ``None`` after counting the reason;
    ``accept_sequence(message)`` then applies the sequence rule.
    """

    def __init__(self, max_datagram_bytes: int = MAX_DATAGRAM_BYTES) -> None:
        self.max_datagram_bytes = max_datagram_bytes
        self.drops = [0] * len(DropKind)
        self.accepted = 0
        self._last_sequence: dict[tuple[int, int], int] = {}

    def count(self, kind: DropKind) -> None:
        """Count a drop decided by the caller (unknown client, wrong peer, unexpected type)."""
        self.drops[kind] += 1

    def drop_counts(self) -> dict[str, int]:
        """Drops by kind name, e.g. ``{"WRONG_PREAMBLE": 3, ...}``."""
        return {kind.name: self.drops[kind] for kind in DropKind}

    @property
    def total_dropped(self) -> int:
        return sum(self.drops)

    def forget_session(self, session_id: int) -> None:
        """Release the sequence state of a sender that went away (unsubscribed)."""
        for key in [k for k in self._last_sequence if k[0] == session_id]:
            del self._last_sequence[key]

    def decode(self, datagram: bytes) -> AnyMessage | None:
        size = len(datagram)
        if size > self.max_datagram_bytes:
            return self._drop(DropKind.OVERSIZED)
        if size == 0:
            return self._drop(DropKind.TRUNCATED)
        try:
            mtype = MessageType(datagram[0])
        except ValueError:
            return self._drop(DropKind.WRONG_PREAMBLE)
        if size < FRAME_HEADER_BYTES:
            return self._drop(DropKind.TRUNCATED)
        (declared,) = _LEN.unpack_from(datagram, 1)
        available = size - FRAME_HEADER_BYTES
        if declared > available:
            return self._drop(DropKind.TRUNCATED)
        if declared < available:
            return self._drop(DropKind.OVERSIZED)  # trailing bytes beyond the declared payload
        message = _CLASS_OF[mtype]()
        try:
            message.ParseFromString(datagram[FRAME_HEADER_BYTES:])
        except (DecodeError, ValueError):
            return self._drop(DropKind.UNDECODABLE)
        if not message.HasField("header"):
            return self._drop(DropKind.UNDECODABLE)
        header = message.header
        if header.protocol_version != PROTOCOL_VERSION:
            return self._drop(DropKind.WRONG_VERSION)
        if not _all_finite(message):
            return self._drop(DropKind.INVALID_VALUE)
        return message

    def accept_sequence(self, message: AnyMessage) -> bool:
        """Sequence check, called by the endpoint after its peer and client checks (so that a
        datagram rejected for its origin cannot advance a legitimate sender's sequence)."""
        header = message.header
        key = (header.session_id, int(_TYPE_OF[type(message)]))
        last = self._last_sequence.get(key)
        if last is not None and header.sequence <= last:
            self.drops[DropKind.OUT_OF_ORDER] += 1
            return False
        self._last_sequence[key] = header.sequence
        self.accepted += 1
        return True

    def _drop(self, kind: DropKind) -> None:
        self.drops[kind] += 1
        return None


class HeaderStamper:
    """Fills the :class:`vil_pb2.Header` of outgoing messages: version, session, sequence, time."""

    def __init__(self, session_id: int) -> None:
        self.session_id = session_id
        self._sequence = {mtype: 0 for mtype in MessageType}

    def stamp(self, message: AnyMessage, send_time_ns: int) -> AnyMessage:
        mtype = _TYPE_OF[type(message)]
        self._sequence[mtype] += 1
        header = message.header
        header.protocol_version = PROTOCOL_VERSION
        header.session_id = self.session_id
        header.sequence = self._sequence[mtype]
        header.send_time_ns = send_time_ns
        return message
