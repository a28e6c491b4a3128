"""Fault injectors of `vilrt soak`: malformed CAN frames and UDP datagrams, forged datagrams,
and finding a process's UDP sockets in /proc.

Bad CAN frames go out through the soak tool's own `vilrt_shm` node (open for the whole run); bad
datagrams through a fresh 127.0.0.1 socket. Every burst is generated from a seed, so a soak run
is reproducible.

Forged datagrams (issue 16) are well-formed messages meant to take the link over: a V2Sim or
Sim2V of the real session with a sequence number `FORGED_JUMP` ahead, sent "from the peer's
address" -- through the peer's own socket, borrowed with pidfd_getfd(2), as a process that spoofs
its source address would; Subscriptions for the ego's vehicle id in new sessions; Subscriptions
for vehicle ids the server does not host. The real sessions are read from the simlink's
`sim.messages` journal.
"""

from __future__ import annotations

import ctypes
import json
import os
import random
import socket
import struct

import can
import numpy as np

from vilrt.drivers.actuator_protocol import (ACTUATOR_STATUS_ID, ENCODER_FEEDBACK_ID, PEDAL_CMD_ID, STEER_CMD_ID,
                                             frame_checksum)
from vilrt.sim import vil_pb2
from vilrt.sim.framing import MAX_DATAGRAM_BYTES, PROTOCOL_VERSION, MessageType, encode

OBD_REQUEST_ID, OBD_RESPONSE_ID = 0x7E0, 0x7E8
ACTUATOR_IDS = (PEDAL_CMD_ID, STEER_CMD_ID, ACTUATOR_STATUS_ID, ENCODER_FEEDBACK_ID)
FORGED_JUMP = 10**6  # issue 16: how far ahead a forged sequence number is
FOREIGN_VEHICLE_ID = 2**31  # first id of the forged vehicles (no server hosts ids this high)
_SYS_PIDFD_GETFD = 438  # the same number on every Linux architecture (asm-generic table)


def bad_can_frames(seed: int, count: int) -> list[can.Message]:
    """`count` malformed frames: actuator frames with a wrong checksum or a short length,
    ISO-TP frames with impossible PCI bytes on the OBD ids, and random ids with random data."""
    rng = random.Random(seed)
    frames = []
    for i in range(count):
        style = i % 4
        if style == 0:  # an actuator frame whose checksum is off by one
            fid = rng.choice(ACTUATOR_IDS)
            data = bytearray(rng.randbytes(8))
            data[7] = (frame_checksum(fid, data) + 1) & 0xFF
        elif style == 1:  # an actuator frame that is too short to carry counter and checksum
            fid, data = rng.choice(ACTUATOR_IDS), bytearray(rng.randbytes(rng.randint(0, 6)))
        elif style == 2:  # ISO-TP garbage: reserved PCI types 0x4-0xF, lengths beyond the frame
            fid = rng.choice((OBD_REQUEST_ID, OBD_RESPONSE_ID))
            data = bytearray([rng.randint(0x40, 0xFF)]) + bytearray(rng.randbytes(7))
        else:
            fid, data = rng.randint(0, 0x7FF), bytearray(rng.randbytes(rng.randint(0, 8)))
        frames.append(can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=False))
    return frames


def send_bad_can(bus: can.BusABC, seed: int, count: int) -> int:
    """Send a burst on `bus` (a node on the instance's bench bus); returns the frames sent."""
    for frame in bad_can_frames(seed, count):
        bus.send(frame)
    return count


def bad_datagrams(seed: int, count: int) -> list[bytes]:
    """`count` malformed datagrams: random bytes, unknown preambles, lengths that do not match,
    a valid header with an undecodable payload, oversize and empty ones."""
    rng = random.Random(seed)
    preambles = [int(t) for t in MessageType]
    out = []
    for i in range(count):
        style = i % 6
        if style == 0:
            out.append(rng.randbytes(rng.randint(1, 64)))
        elif style == 1:
            out.append(bytes([rng.choice([b for b in range(256) if b not in preambles])]) + rng.randbytes(12))
        elif style == 2:  # length field longer than the payload
            payload = rng.randbytes(rng.randint(0, 20))
            out.append(bytes([rng.choice(preambles)]) + struct.pack(">H", len(payload) + 50) + payload)
        elif style == 3:  # consistent framing, garbage protobuf
            payload = b"\xff" * rng.randint(4, 40)
            out.append(bytes([rng.choice(preambles)]) + struct.pack(">H", len(payload)) + payload)
        elif style == 4:
            out.append(bytes([rng.choice(preambles)]) + b"\x00" * (MAX_DATAGRAM_BYTES + 100))
        else:
            out.append(b"")
    return out


def _send_all(sock: socket.socket, datagrams: list[bytes], port: int) -> int:
    sent = 0
    for datagram in datagrams:
        try:
            sock.sendto(datagram, ("127.0.0.1", port))
            sent += 1
        except OSError:  # e.g. a port that just closed: the fault simply reaches nobody
            pass
    return sent


def send_udp(ports: list[int], datagrams: list[bytes]) -> int:
    """Send `datagrams` to each 127.0.0.1 port from a fresh socket; returns the datagrams sent in all."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        return sum(_send_all(sock, datagrams, port) for port in ports)


def send_bad_udp(ports: list[int], seed: int, count: int) -> int:
    """Send the same malformed burst to each 127.0.0.1 port; returns the datagrams sent in all."""
    return send_udp(ports, bad_datagrams(seed, count))


def send_as(pid: int, fd: int, datagrams: list[bytes], port: int) -> int:
    """Send `datagrams` to 127.0.0.1:`port` through socket `fd` of process `pid` (its source
    address); 0 when the socket cannot be borrowed (process gone, or no ptrace permission)."""
    libc = ctypes.CDLL(None, use_errno=True)
    try:
        pidfd = os.pidfd_open(pid)
    except OSError:
        return 0
    try:
        borrowed = libc.syscall(_SYS_PIDFD_GETFD, pidfd, fd, 0)
    finally:
        os.close(pidfd)
    if borrowed < 0:
        return 0
    with socket.socket(fileno=borrowed) as sock:  # closing the copy leaves the owner's socket open
        return _send_all(sock, datagrams, port)


def _stamped(message, session_id: int, sequence: int):
    header = message.header
    header.protocol_version, header.session_id, header.sequence = PROTOCOL_VERSION, session_id, sequence
    return message


def forged_jumps(message, session_id: int, sequence: int, count: int) -> list[bytes]:
    """`count` copies of `message` in session `session_id`, each with a sequence number at least
    `FORGED_JUMP` beyond `sequence` and below the one before (so they never form a run that a
    sequence window would re-anchor on)."""
    return [encode(_stamped(message, session_id, sequence + FORGED_JUMP * (count - i))) for i in range(count)]


def forged_v2sim(vehicle_id: int, x_m: float, y_m: float) -> vil_pb2.V2Sim:
    """A V2Sim that would teleport the ego to (x, y) at standstill."""
    msg = vil_pb2.V2Sim(vehicle_id=vehicle_id, ok=True)
    msg.probe.x_m, msg.probe.y_m = x_m, y_m
    return msg


def forged_sim2v(vehicle_id: int) -> vil_pb2.Sim2V:
    """A Sim2V that would put a standing vehicle 5 m in front of the ego."""
    msg = vil_pb2.Sim2V(recipient_vehicle_id=vehicle_id, has_leader=True, ok=True)
    msg.vehicles.add(vehicle_id=FOREIGN_VEHICLE_ID, dx_m=5.0)
    return msg


def forged_subscriptions(vehicle_ids: list[int], x_m: float, y_m: float, seed: int) -> list[bytes]:
    """A Subscription at (x, y) for each id, each in a new (seeded random) session."""
    rng = random.Random(seed)
    out = []
    for vid in vehicle_ids:
        msg = vil_pb2.Subscription(subscribe=True, ok=True)
        msg.identification.vehicle_id = vid
        msg.probe.x_m, msg.probe.y_m = x_m, y_m
        out.append(encode(_stamped(msg, rng.getrandbits(63), 1)))
    return out


def journal_entry(records: np.ndarray, sent: bool, type_name: str) -> dict | None:
    """The newest message of `type_name` the simlink sent (or accepted) in `sim.messages`
    records, as protobuf JSON (a dict; None if there is none)."""
    for rec in records[::-1]:
        if bool(rec["sent"]) == sent and rec["type"] == type_name.encode() and not rec["truncated"]:
            try:
                return json.loads(rec["json"])
            except ValueError:
                continue
    return None


def udp_sockets_of(pid: int) -> dict[int, int]:
    """Local UDP port (IPv4) -> file descriptor of the sockets process `pid` holds, from /proc
    (empty if gone)."""
    try:
        inodes = {}
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:["):
                inodes[link[8:-1]] = int(fd)
        with open("/proc/net/udp") as fh:
            rows = fh.read().splitlines()[1:]
    except OSError:
        return {}
    sockets = {}
    for row in rows:
        cols = row.split()
        if len(cols) > 9 and cols[9] in inodes:
            sockets[int(cols[1].split(":")[1], 16)] = inodes[cols[9]]
    return sockets


def udp_ports_of(pid: int) -> list[int]:
    """Local UDP ports (IPv4) of the sockets process `pid` holds (empty if gone)."""
    return sorted(udp_sockets_of(pid))
