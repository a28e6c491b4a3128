"""The `vilrt_shm` python-can interface: frames cross real OS processes in order."""

import multiprocessing as mp
import struct

import can
import pytest

N_FRAMES = 2000


def sender(namespace, sender_id, start, done):
    bus = can.Bus(interface="vilrt_shm", channel="bench", namespace=namespace)
    start.wait()
    for i in range(N_FRAMES):
        extended = i % 2 == 1
        arbitration_id = (0x18DAF100 | sender_id) if extended else (0x700 | sender_id)
        bus.send(can.Message(arbitration_id=arbitration_id, is_extended_id=extended,
                             data=struct.pack("<BxxxI", sender_id, i)))
    done.wait()
    bus.shutdown()


def filtered_receiver(namespace, start, done, out):
    bus = can.Bus(interface="vilrt_shm", channel="bench", namespace=namespace,
                  can_filters=[{"can_id": 0x18DAF101, "can_mask": 0x1FFFFFFF, "extended": True}])
    start.wait()
    got = []
    while len(got) < N_FRAMES // 2:
        msg = bus.recv(timeout=10)
        if msg is None:
            break
        got.append((msg.arbitration_id, msg.is_extended_id, struct.unpack("<BxxxI", msg.data)))
    out.put(got)
    done.wait()
    bus.shutdown()


def test_frames_cross_processes_in_order_with_both_id_widths_and_filters(ns):
    ctx = mp.get_context("spawn")
    start, done, out = ctx.Barrier(4), ctx.Barrier(4), ctx.Queue()
    receiver = can.Bus(interface="vilrt_shm", channel="bench", namespace=ns.name)
    procs = [ctx.Process(target=sender, args=(ns.name, k, start, done)) for k in (1, 2)]
    procs.append(ctx.Process(target=filtered_receiver, args=(ns.name, start, done, out)))
    for p in procs:
        p.start()
    start.wait()
    seen = {1: [], 2: []}
    while sum(map(len, seen.values())) < 2 * N_FRAMES:
        msg = receiver.recv(timeout=10)
        assert msg is not None, f"timed out with {sum(map(len, seen.values()))} frames"
        sender_id, i = struct.unpack("<BxxxI", msg.data)
        assert msg.is_extended_id == (i % 2 == 1)
        expected_id = (0x18DAF100 | sender_id) if msg.is_extended_id else (0x700 | sender_id)
        assert msg.arbitration_id == expected_id
        seen[sender_id].append(i)
    filtered = out.get(timeout=30)
    done.wait()
    for p in procs:
        p.join(timeout=30)
        assert p.exitcode == 0
    assert seen[1] == list(range(N_FRAMES)) and seen[2] == list(range(N_FRAMES))  # in order, none lost
    assert receiver.frames_lost == 0
    assert [f[2] for f in filtered] == [(1, i) for i in range(1, N_FRAMES, 2)]  # only 0x18DAF101, in order
    assert all(f[0] == 0x18DAF101 and f[1] for f in filtered)
    receiver.shutdown()


def test_own_messages_fd_and_remote_frames_round_trip(ns):
    a = can.Bus(interface="vilrt_shm", channel="c", namespace=ns.name, receive_own_messages=True, fd=True)
    b = can.Bus(interface="vilrt_shm", channel="c", namespace=ns.name, fd=True)
    other_channel = can.Bus(interface="vilrt_shm", channel="d", namespace=ns.name)
    try:
        fd = can.Message(arbitration_id=0x123, is_extended_id=False, is_fd=True, bitrate_switch=True, data=bytes(range(48)))
        remote = can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, is_remote_frame=True, dlc=4)
        a.send(fd)
        a.send(remote)
        for bus in (a, b):
            got_fd, got_remote = bus.recv(1), bus.recv(1)
            assert got_fd.equals(fd, timestamp_delta=None, check_channel=False, check_direction=False)
            assert got_remote.is_remote_frame and got_remote.dlc == 4 and got_remote.arbitration_id == 0x1ABCDE
        assert other_channel.recv(0.05) is None  # channels are separate buses
        assert b.recv(0) is None
    finally:
        for bus in (a, b, other_channel):
            bus.shutdown()
    assert not [p for p in ns.leftovers() if ".can." in p]  # nodes remove their rings


def test_a_receiver_sees_only_frames_sent_after_it_opened(ns):
    a = can.Bus(interface="vilrt_shm", channel="c", namespace=ns.name)
    try:
        a.send(can.Message(arbitration_id=1, data=b"old", is_extended_id=False))
        late = can.Bus(interface="vilrt_shm", channel="c", namespace=ns.name)
        a.send(can.Message(arbitration_id=2, data=b"new", is_extended_id=False))
        msg = late.recv(1)
        assert msg.arbitration_id == 2 and late.recv(0) is None
        late.shutdown()
    finally:
        a.shutdown()


def test_bad_channel_and_oversized_frame_are_clear_errors(ns):
    with pytest.raises(can.CanInitializationError, match="channel"):
        can.Bus(interface="vilrt_shm", channel="a/b", namespace=ns.name)
    bus = can.Bus(interface="vilrt_shm", channel="c", namespace=ns.name, fd=True)
    try:
        with pytest.raises(can.CanOperationError, match="not a CAN FD length"):
            bus.send(can.Message(arbitration_id=1, data=bytes(65), is_fd=True, check=False))
    finally:
        bus.shutdown()
