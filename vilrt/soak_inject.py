"""Fault injectors of `vilrt soak`: malformed CAN frames and UDP datagrams, and finding a
process's UDP port in /proc.

Bad CAN frames go out through the soak tool's own `vilrt_shm` node (open for the whole run); bad datagrams through a fresh 127.0.0.1 socket. Every burst is generated
from a seed, so a soak run is reproducible.
"""

from __future__ import annotations

import os
import random
import socket
import struct

import can

from vilrt.drivers.actuator_protocol import (ACTUATOR_STATUS_ID, ENCODER_FEEDBACK_ID, PEDAL_CMD_ID, STEER_CMD_ID,
                                             frame_checksum)
from vilrt.sim.framing import MAX_DATAGRAM_BYTES, MessageType

OBD_REQUEST_ID, OBD_RESPONSE_ID = 0x7E0, 0x7E8
ACTUATOR_IDS = (PEDAL_CMD_ID, STEER_CMD_ID, ACTUATOR_STATUS_ID, ENCODER_FEEDBACK_ID)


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


def send_bad_udp(ports: list[int], seed: int, count: int) -> int:
    """Send the same burst to each 127.0.0.1 port; returns the datagrams sent in all."""
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for port in ports:
            for datagram in bad_datagrams(seed, count):
                try:
                    sock.sendto(datagram, ("127.0.0.1", port))
                    sent += 1
                except OSError:  # e.g. a port that just closed: the fault simply reaches nobody
                    pass
    return sent


def udp_ports_of(pid: int) -> list[int]:
    """Local UDP ports (IPv4) of the sockets process `pid` holds, from /proc (empty if gone)."""
    try:
        inodes = set()
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:["):
                inodes.add(link[8:-1])
        with open("/proc/net/udp") as fh:
            rows = fh.read().splitlines()[1:]
    except OSError:
        return []
    ports = []
    for row in rows:
        cols = row.split()
        if len(cols) > 9 and cols[9] in inodes:
            ports.append(int(cols[1].split(":")[1], 16))
    return sorted(ports)
