"""A small Foxglove WebSocket client for tests: the `websockets` package speaking "foxglove.sdk.v1"
(the subprotocol foxglove-sdk 0.30 accepts), decoding every message against its advertised schema."""

import asyncio
import base64
import json
import socket
import struct
from dataclasses import dataclass, field

import jsonschema
from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from websockets.asyncio.client import ClientConnection, connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # server binary opcode: subscription id u32, log time u64, payload


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def strict_json(data: bytes):
    """json.loads that refuses NaN / Infinity (not JSON; a browser's JSON.parse rejects them)."""
    def refuse(token):
        raise ValueError(f"not JSON: {token}")
    return json.loads(data, parse_constant=refuse)


class Decoder:
    """Decodes (and validates) one advertised channel's payloads: JSON against its JSON Schema,
    protobuf with the advertised FileDescriptorSet."""

    def __init__(self, channel: dict):
        self.channel = channel
        if channel["encoding"] == "json":
            self.validator = jsonschema.Draft202012Validator(json.loads(channel["schema"]))
            self.message_class = None
        else:
            assert channel["encoding"] == "protobuf" and channel["schemaEncoding"] == "protobuf", channel
            files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
            pool = descriptor_pool.DescriptorPool()
            for f in files.file:
                pool.Add(f)
            self.message_class = message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))

    def decode(self, payload: bytes) -> dict:
        if self.message_class is None:
            msg = strict_json(payload)
            self.validator.validate(msg)
            return msg
        return json_format.MessageToDict(self.message_class.FromString(payload))


@dataclass
class Session:
    """What one client saw: the advertised channels by id and every payload by topic."""

    channels: dict[int, dict] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)


async def open_client(port: int, alive, timeout_s: float = 60.0, **kwargs) -> ClientConnection:
    """Connect as soon as the server listens (`alive()` false: the stack exited, give up)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while True:
        try:
            return await connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], **kwargs)
        except OSError:
            if not alive() or loop.time() > deadline:
                raise
            await asyncio.sleep(0.1)


async def subscribe_all(ws: ClientConnection, session: Session) -> None:
    """Wait for the advertisement, then subscribe to every channel (subscription id = channel id)."""
    while not session.channels:
        msg = json.loads(await ws.recv())
        if msg["op"] == "advertise":
            session.channels = {c["id"]: c for c in msg["channels"]}
    await ws.send(json.dumps({"op": "subscribe",
                              "subscriptions": [{"id": cid, "channelId": cid} for cid in session.channels]}))


async def read_until_closed(ws: ClientConnection, session: Session) -> None:
    """Collect every message (topic -> [(log time, payload)]) until the server goes away."""
    try:
        async for frame in ws:
            if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                topic = session.channels[sub_id]["topic"]
                session.messages.setdefault(topic, []).append((log_time, frame[13:]))
    except Exception:  # noqa: BLE001 - the server stopping ends the session, however it closes
        pass


def stalled_socket(port: int) -> socket.socket:
    """A connected TCP socket with a tiny receive buffer, for a client that stops reading."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", port))
    return sock
