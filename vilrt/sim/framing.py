"""Datagram framing and validation for the simulation link (paper Appendix "Protocol buffer
structure", Fig. CAVgpbcommunication).

A datagram is ``preamble (1 B) | payload length (uint16 big-endian) | protobuf payload [| tag]``.
The preamble byte names the message type exactly as the paper's figure (0x16 Subscription, 0x43
V2Sim, 0xEC Sim2V, 0x6B V2V).  The paper has no length field; vilrt adds it so that a truncated
datagram is told apart from an undecodable one.

Authentication (optional, vilrt): with a shared key (``auth_key`` of both ends' config) every
datagram ends in a 32-byte HMAC-SHA256 tag over preamble, length and payload.  A receiver with a
key drops a datagram whose tag is missing or wrong as BAD_TAG; a receiver without a key drops a
tagged datagram (exactly 32 bytes beyond the payload) as BAD_TAG too, so two ends that disagree on
authentication say so.  Off by default (loopback bench); recommended on a track network, where
anyone on the network can send datagrams with any source address.

:class:`FrameDecoder` validates everything a receiver gets and never raises on bad input: each
rejected datagram increments exactly one counter of :class:`DropKind` and ``decode`` returns
``None``.  ``decode`` checks framing, size, tag, protobuf parse, protocol version and finite
numbers; the endpoint then checks origin (wrong peer, unknown client, session conflict, counted
through :meth:`FrameDecoder.count`) and finally calls :meth:`FrameDecoder.accept_sequence`, which
applies the sequence window of ``vilrt.sim.sequence`` per ``(session_id, message type)``.  A new
``session_id`` (the sender restarted) starts a fresh stream; the endpoints decide when a new
session is admitted.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import math
import struct
from typing import Union

from google.protobuf.message import DecodeError, Message

from vilrt.sim import vil_pb2
from vilrt.sim.sequence import RESYNC_RUN, SEQUENCE_WINDOW, SequenceVerdict, SequenceWindow

PROTOCOL_VERSION = 1
MAX_DATAGRAM_BYTES = 1400  # one Ethernet MTU; the paper's buffers are "a few hundred bytes"

_LEN = struct.Struct(">H")
FRAME_HEADER_BYTES = 1 + _LEN.size
TAG_BYTES = hashlib.sha256().digest_size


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
    UNKNOWN_CLIENT = 7  # vehicle id not hosted or not subscribed (server) / not addressed to us (client)
    WRONG_PEER = 8  # datagram from an address other than the configured/subscribed peer
    UNEXPECTED_TYPE = 9  # a valid message that this endpoint never receives (e.g. Sim2V at server)
    SEQUENCE_JUMP = 10  # sequence number beyond the window (vilrt.sim.sequence)
    SESSION_CONFLICT = 11  # another session for a live subscription (server) / live server session (client)
    BAD_TAG = 12  # authentication tag missing, wrong, or present where no key is configured


def _tag(key: bytes, frame: bytes) -> bytes:
    return hmac.new(key, frame, hashlib.sha256).digest()


def encode(message: AnyMessage, key: bytes = b"") -> bytes:
    """Serialize ``message``, prepend its preamble and payload length, and append the tag when
    a ``key`` is given."""
    payload = message.SerializeToString()
    tag_bytes = TAG_BYTES if key else 0
    if len(payload) + FRAME_HEADER_BYTES + tag_bytes > MAX_DATAGRAM_BYTES:
        raise ValueError(f"{type(message).__name__} of {len(payload)} B exceeds the datagram limit")
    frame = bytes((_TYPE_OF[type(message)],)) + _LEN.pack(len(payload)) + payload
    return frame + _tag(key, frame) if key else frame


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
    ``accept_sequence(message)`` then applies the sequence window.  ``key`` (empty: no
    authentication) must be the sender's.  ``resyncs`` counts re-anchored streams.
    """

    def __init__(self, max_datagram_bytes: int = MAX_DATAGRAM_BYTES, key: bytes = b"",
                 window: int = SEQUENCE_WINDOW, resync_run: int = RESYNC_RUN) -> None:
        self.max_datagram_bytes = max_datagram_bytes
        self.key = key
        self.window = window
        self.resync_run = resync_run
        self.drops = [0] * len(DropKind)
        self.accepted = 0
        self.resyncs = 0
        self._streams: dict[tuple[int, int], SequenceWindow] = {}

    def count(self, kind: DropKind) -> None:
        """Count a drop decided by the caller (unknown client, wrong peer, session conflict, unexpected type)."""
        self.drops[kind] += 1

    def drop_counts(self) -> dict[str, int]:
        """Drops by kind name, e.g. ``{"WRONG_PREAMBLE": 3, ...}``."""
        return {kind.name: self.drops[kind] for kind in DropKind}

    @property
    def total_dropped(self) -> int:
        return sum(self.drops)

    def forget_session(self, session_id: int) -> None:
        """Release the sequence state of a sender that went away (unsubscribed)."""
        for key in [k for k in self._streams if k[0] == session_id]:
            del self._streams[key]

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
        end = FRAME_HEADER_BYTES + declared
        trailing, expected = size - end, TAG_BYTES if self.key else 0
        if trailing != expected:
            if trailing in (0, TAG_BYTES):  # the ends disagree on authentication
                return self._drop(DropKind.BAD_TAG)
            return self._drop(DropKind.TRUNCATED if trailing < expected else DropKind.OVERSIZED)
        if self.key and not hmac.compare_digest(datagram[end:], _tag(self.key, datagram[:end])):
            return self._drop(DropKind.BAD_TAG)
        message = _CLASS_OF[mtype]()
        try:
            message.ParseFromString(datagram[FRAME_HEADER_BYTES:end])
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
        """Sequence window check, called by the endpoint after its origin checks (so that a
        datagram rejected for its origin cannot move a legitimate sender's stream)."""
        header = message.header
        key = (header.session_id, int(_TYPE_OF[type(message)]))
        stream = self._streams.get(key)
        if stream is None:
            stream = self._streams[key] = SequenceWindow(self.window, self.resync_run, backward_resync=not self.key)
        verdict = stream.offer(header.sequence)
        if verdict in (SequenceVerdict.OLD, SequenceVerdict.JUMP):
            self.drops[DropKind.OUT_OF_ORDER if verdict is SequenceVerdict.OLD else DropKind.SEQUENCE_JUMP] += 1
            return False
        self.resyncs += verdict is SequenceVerdict.RESYNCED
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
