"""`vilrt_shm` against the properties python-can's own suite and its `virtual` / `socketcan`
interfaces define: absolute timestamps, direction, channel, FD and error frames, filters,
periodic send, shutdown, frame validity, and senders in other processes that exit at once."""

import os
import signal
import subprocess
import sys
import textwrap
import time
import types

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vilrt.drivers import can_channel
from vilrt.drivers.canbus import drain

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def open_bus(ns, channel="c", **kwargs):
    return can.Bus(interface="vilrt_shm", channel=channel, namespace=ns.name, **kwargs)


def receive(bus, n, timeout=5.0):
    """Up to `n` frames, each waited for at most `timeout` s."""
    got = []
    while len(got) < n:
        msg = bus.recv(timeout)
        if msg is None:
            break
        got.append(msg)
    return got


def run_sender(ns, channel, n, then="shutdown"):
    """A real OS process that opens a node, sends `n` frames (data = index) and at once shuts the
    bus down and exits (`then="shutdown"`) or SIGKILLs itself (`then="kill"`)."""
    code = textwrap.dedent(f"""
        import os, signal, can
        bus = can.Bus(interface="vilrt_shm", channel={channel!r}, namespace={ns.name!r})
        for i in range({n}):
            bus.send(can.Message(arbitration_id=0x321, is_extended_id=False, data=i.to_bytes(2, "little")))
        if {then!r} == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        bus.shutdown()
    """)
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, timeout=60, capture_output=True, text=True)
    return proc.returncode, proc.stderr


def indices(msgs):
    return [int.from_bytes(m.data, "little") for m in msgs]


def can_leftovers(ns):
    return [p for p in ns.leftovers() if ".can." in p]


def foreign_rings(ns):
    """Rings of nodes of other processes still in /dev/shm."""
    return [p for p in can_leftovers(ns) if not p.endswith(".dir") and f".{os.getpid()}-" not in p]


# --- message properties ----------------------------------------------------------------------
def test_timestamps_are_epoch_seconds_in_order_across_senders(ns):
    rx, a, b = open_bus(ns), open_bus(ns), open_bus(ns)
    try:
        t0 = time.time()
        for i in range(50):
            (a if i % 2 else b).send(can.Message(arbitration_id=i, is_extended_id=False, data=b"x"))
        got = receive(rx, 50)
        t1 = time.time()
    finally:
        for bus in (rx, a, b):
            bus.shutdown()
    assert len(got) == 50
    assert all(t0 - 0.5 <= m.timestamp <= t1 + 0.5 for m in got)  # epoch seconds, not since boot
    stamps = [m.timestamp for m in got]
    assert stamps == sorted(stamps)
    assert [m.arbitration_id for m in got] == list(range(50))


def test_own_echo_is_tx_and_peer_frames_are_rx_on_the_bus_channel(ns):
    a = open_bus(ns, receive_own_messages=True)
    b = open_bus(ns)
    try:
        a.send(can.Message(arbitration_id=0x10, is_extended_id=False, data=b"\x01"))
        echo, peer = a.recv(1), b.recv(1)
    finally:
        a.shutdown()
        b.shutdown()
    assert echo.is_rx is False and peer.is_rx is True
    assert echo.channel == peer.channel == "c"
    assert echo.data == peer.data == b"\x01"


def test_fd_is_honoured_and_reported_as_the_protocol(ns):
    fd_tx, fd_rx = open_bus(ns, fd=True), open_bus(ns, fd=True)
    classic = open_bus(ns, bitrate=500_000)
    try:
        assert fd_tx.protocol is can.CanProtocol.CAN_FD and classic.protocol is can.CanProtocol.CAN_20
        assert "bitrate not emulated" in classic.channel_info
        frame = can.Message(arbitration_id=0x1ABCDEF, is_extended_id=True, is_fd=True, bitrate_switch=True,
                            error_state_indicator=True, data=bytes(range(64)))
        fd_tx.send(frame)
        fd_tx.send(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"classic"))
        got = receive(fd_rx, 2)
        assert got[0].equals(frame, timestamp_delta=None, check_channel=False)
        seen_by_classic = receive(classic, 2, timeout=0.2)
        assert [m.data for m in seen_by_classic] == [b"classic"]  # a classic node does not see FD frames
        assert classic.frames_fd_ignored == 1
        with pytest.raises(can.CanOperationError, match="fd=True"):
            classic.send(frame)
    finally:
        for bus in (fd_tx, fd_rx, classic):
            bus.shutdown()


def test_error_and_remote_frames_round_trip(ns):
    a, b = open_bus(ns), open_bus(ns)
    try:
        error = can.Message(arbitration_id=0x4, is_extended_id=False, is_error_frame=True, data=bytes([0, 4, 0, 0, 0, 0, 0, 0]))
        remote = can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, is_remote_frame=True, dlc=6)
        a.send(error)
        a.send(remote)
        got = receive(b, 2)
    finally:
        a.shutdown()
        b.shutdown()
    assert got[0].equals(error, timestamp_delta=None, check_channel=False)
    assert got[1].equals(remote, timestamp_delta=None, check_channel=False)


def test_filters_select_by_id_mask_and_id_width_and_can_be_changed(ns):
    a = open_bus(ns)
    b = open_bus(ns, can_filters=[{"can_id": 0x120, "can_mask": 0x7F0, "extended": False}])
    frames = [(0x123, False), (0x123, True), (0x133, False), (0x12F, False)]
    try:
        for ident, ext in frames:
            a.send(can.Message(arbitration_id=ident, is_extended_id=ext))
        assert [(m.arbitration_id, m.is_extended_id) for m in receive(b, 2)] == [(0x123, False), (0x12F, False)]
        b.set_filters(None)
        for ident, ext in frames:
            a.send(can.Message(arbitration_id=ident, is_extended_id=ext))
        assert [(m.arbitration_id, m.is_extended_id) for m in receive(b, 4)] == frames
    finally:
        a.shutdown()
        b.shutdown()


def test_periodic_send_beside_direct_sends_keeps_every_frame_intact_and_stops(ns):
    a, b = open_bus(ns), open_bus(ns)
    periodic = can.Message(arbitration_id=0x100, is_extended_id=False, data=b"\xAA" * 8)
    try:
        task = a.send_periodic(periodic, 0.001)
        for i in range(300):
            a.send(can.Message(arbitration_id=0x200, is_extended_id=False, data=i.to_bytes(4, "little") * 2))
            if i % 10 == 0:
                time.sleep(0.0005)  # let the periodic thread in
        task.stop()
        got = receive(b, 10_000, timeout=0.3)
        assert receive(b, 1, timeout=0.1) == []  # nothing after stop()
        assert b.frames_lost == 0
    finally:
        a.shutdown()
        b.shutdown()
    direct = [m for m in got if m.arbitration_id == 0x200]
    beats = [m for m in got if m.arbitration_id == 0x100]
    assert len(direct) + len(beats) == len(got)  # no frame mixed from two sends
    assert [m.data for m in direct] == [i.to_bytes(4, "little") * 2 for i in range(300)]
    assert beats and all(m.data == periodic.data for m in beats)


def test_shutdown_twice_is_harmless_and_use_after_shutdown_raises_can_operation_error(ns):
    bus = open_bus(ns)
    bus.shutdown()
    bus.shutdown()
    with pytest.raises(can.CanOperationError, match="shut down"):
        bus.send(can.Message(arbitration_id=1, is_extended_id=False))
    with pytest.raises(can.CanOperationError, match="shut down"):
        bus.recv(0)
    assert not can_leftovers(ns)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(data=bytes(12)), "at most 8"),
        (dict(data=bytes(13), is_fd=True), "not a CAN FD length"),
        (dict(arbitration_id=0x800), "outside 0..0x7FF"),
        (dict(arbitration_id=0x20000000, is_extended_id=True), "outside 0..0x1FFFFFFF"),
        (dict(arbitration_id=-1), "outside"),
        (dict(data=bytes(4), bitrate_switch=True), "only on CAN FD"),
        (dict(is_remote_frame=True, is_fd=True), "remote frame"),
        (dict(is_remote_frame=True, dlc=9), "DLC of 0..8"),
        (dict(data=bytes(4), dlc=6), "does not match"),
        (dict(arbitration_id=None), "malformed"),
    ],
)
def test_invalid_frames_are_refused_with_a_clear_error_and_the_bus_goes_on(ns, kwargs, match):
    a, b = open_bus(ns, fd=True), open_bus(ns, fd=True)
    try:
        fields = dict(arbitration_id=0x123, is_extended_id=False, check=False) | kwargs
        with pytest.raises(can.CanOperationError, match=match):
            a.send(can.Message(**fields))
        a.send(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"ok"))
        assert [m.data for m in receive(b, 2, timeout=0.2)] == [b"ok"]
    finally:
        a.shutdown()
        b.shutdown()


def test_a_malformed_record_in_a_ring_is_counted_and_skipped(ns):
    writer, rx = open_bus(ns), open_bus(ns)
    try:
        rec = writer._tx.record  # what a damaged or foreign writer of the ring could publish
        rec["t_ns"], rec["arbitration_id"], rec["flags"], rec["dlc"] = time.monotonic_ns(), 0x10, 0, 200
        writer._tx.publish()
        writer.send(can.Message(arbitration_id=0x11, is_extended_id=False, data=b"ok"))
        assert [(m.arbitration_id, m.data) for m in receive(rx, 2, timeout=0.2)] == [(0x11, b"ok")]
        assert rx.frames_malformed == 1
    finally:
        writer.shutdown()
        rx.shutdown()


# --- nodes in other processes ----------------------------------------------------------------
def test_a_sender_that_exits_at_once_reaches_every_receiver(ns):
    plain, filtered = open_bus(ns), open_bus(ns, can_filters=[{"can_id": 0x321, "can_mask": 0x7FF}])
    try:
        rc, err = run_sender(ns, "c", 100)
        assert rc == 0, err
        for bus in (plain, filtered):  # read only after the sender process is gone
            assert indices(receive(bus, 100)) == list(range(100))
            assert bus.frames_lost == 0
    finally:
        plain.shutdown()
        filtered.shutdown()
    assert not can_leftovers(ns)  # the last node removes the channel, the dead sender's ring included


def test_frames_of_a_ring_removed_before_a_receiver_read_it_are_counted_lost(ns, monkeypatch):
    monkeypatch.setattr(can_channel, "GRACE_NS", 0)
    late, prompt = open_bus(ns), open_bus(ns)
    try:
        rc, err = run_sender(ns, "c", 100)
        assert rc == 0, err
        assert indices(receive(prompt, 100)) == list(range(100))  # it mapped the ring, then removed it
        assert foreign_rings(ns) == []
        assert receive(late, 1, timeout=0.1) == []
        assert late.frames_lost == 100
    finally:
        late.shutdown()
        prompt.shutdown()


def test_a_killed_sender_is_delivered_then_closed_and_its_ring_removed(ns, monkeypatch):
    monkeypatch.setattr(can_channel, "GRACE_NS", 0)
    rx = open_bus(ns)
    try:
        rc, _ = run_sender(ns, "c", 100, then="kill")
        assert rc == -signal.SIGKILL
        assert indices(receive(rx, 100)) == list(range(100)) and rx.frames_lost == 0
        for _ in range(100):  # housekeeping every 0.1 s: closes the dead node, then removes its ring
            if foreign_rings(ns):
                rx.recv(0.05)
        assert foreign_rings(ns) == []
    finally:
        rx.shutdown()
    assert not can_leftovers(ns)


def test_many_short_lived_nodes_in_parallel_processes_lose_nothing_uncounted(ns):
    rx = open_bus(ns)
    code = textwrap.dedent(f"""
        import can, sys
        k = int(sys.argv[1])
        for i in range(15):
            bus = can.Bus(interface="vilrt_shm", channel="c", namespace={ns.name!r})
            bus.send(can.Message(arbitration_id=k, is_extended_id=False, data=i.to_bytes(2, "little")))
            bus.shutdown()
    """)
    try:
        procs = [subprocess.Popen([sys.executable, "-c", code, str(k)], cwd=ROOT) for k in (1, 2, 3)]
        got = []
        while any(p.poll() is None for p in procs):
            got += receive(rx, 1000, timeout=0.05)
        got += receive(rx, 1000, timeout=0.2)
        assert [p.wait(60) for p in procs] == [0, 0, 0]
        for k in (1, 2, 3):  # on failure: every frame of that sender, its data and when it was sent
            mine = [m for m in got if m.arbitration_id == k]
            assert indices(mine) == list(range(15)), (k, [(bytes(m.data), m.timestamp) for m in mine],
                                                      rx.frames_lost, rx.peers_rejected)
        assert rx.frames_lost == 0
    finally:
        rx.shutdown()
    assert not can_leftovers(ns)


@pytest.mark.parametrize("content", [b"not a directory" * 100, bytes(can_channel.SIZE)])
def test_a_damaged_channel_directory_is_a_clear_error(ns, content):
    path = f"/dev/shm/{ns.prefix}can.c.dir"
    with open(path, "wb") as f:
        f.write(content)
    with pytest.raises(can.CanInitializationError, match="channel 'c'.*not a vilrt_shm channel directory"):
        open_bus(ns)
    assert can_leftovers(ns) == [path]  # the node's ring was removed again


FILTERS = st.lists(st.fixed_dictionaries(
    {"can_id": st.integers(0, 0x1FFFFFFF), "can_mask": st.sampled_from([0x7FF, 0x7F0, 0x700, 0x1FFFFFFF, 0x1FFFFF00, 0])},
    optional={"extended": st.booleans()}), max_size=3)
FRAMES = st.lists(st.one_of(st.tuples(st.integers(0, 0x7FF), st.just(False)),
                            st.tuples(st.integers(0, 0x1FFFFFFF), st.just(True))), min_size=1, max_size=20)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(filters=FILTERS, frames=FRAMES)
def test_the_acceptance_filter_delivers_exactly_what_python_cans_filter_rule_accepts(ns, filters, frames):
    """The bus drops unaccepted frames before building a Message; what it delivers must be what
    python-can's own rule (`BusABC._matches_filters`, the oracle) accepts of all frames sent.
    (Two fresh nodes per example: a receiver sees only frames sent after it opened.)"""
    rule = types.SimpleNamespace(_filters=filters or None)
    expected = [(i, e) for i, e in frames
                if can.BusABC._matches_filters(rule, can.Message(arbitration_id=i, is_extended_id=e))]
    a, b = open_bus(ns), open_bus(ns, can_filters=filters)
    try:
        for ident, ext in frames:
            a.send(can.Message(arbitration_id=ident, is_extended_id=ext))
        assert [(m.arbitration_id, m.is_extended_id) for m in drain(b)] == expected
    finally:
        a.shutdown()
        b.shutdown()


def _drain_one_frame_at_a_time(bus) -> list[can.Message]:
    """python-can's interface contract, one `_recv_internal` per frame: the generic path of
    `vilrt.drivers.canbus.drain`, the oracle of the bus's own `drain_queued`."""
    out = []
    while True:
        msg, filtered = bus._recv_internal(timeout=0.0)
        if msg is None:
            return out
        if filtered or bus._matches_filters(msg):
            out.append(msg)


def test_drain_returns_what_one_frame_at_a_time_returns_and_reads_each_ring_once(ns, monkeypatch):
    filters = [{"can_id": 0x100, "can_mask": 0x700}]
    senders = [open_bus(ns) for _ in range(3)]
    fast, generic = open_bus(ns, can_filters=filters), open_bus(ns, can_filters=filters)
    reads = []
    original_read = type(fast)._read
    monkeypatch.setattr(type(fast), "_read", lambda self, reader, is_rx: reads.append(self) or original_read(self, reader, is_rx))
    try:
        def send(count):
            for i in range(count):
                for k, bus in enumerate(senders):  # a frame the filter rejects after each accepted one
                    bus.send(can.Message(arbitration_id=0x100 + k, is_extended_id=False, data=i.to_bytes(2, "little")))
                    bus.send(can.Message(arbitration_id=0x200 + k, is_extended_id=False))

        def key(frames):
            return [(m.arbitration_id, bytes(m.data)) for m in frames]  # each node has its own epoch offset

        send(100)  # more than one batch (64 frames) of every ring
        expected = key(_drain_one_frame_at_a_time(generic))
        assert len(expected) == 300
        got = drain(fast, max_frames=250)
        assert key(got) == expected[:250]
        assert key(drain(fast)) == expected[250:]  # the rest, then nothing
        assert drain(fast) == []
        send(5)
        reads.clear()
        assert key(drain(fast)) == key(_drain_one_frame_at_a_time(generic))
        rings = len(senders) + 1  # the other receiver is a node too
        assert sum(r is fast for r in reads) == rings, "each ring read once"
        assert sum(r is generic for r in reads) == 2 * rings, "the oracle reads each ring once more to find it empty"
    finally:
        for bus in (*senders, fast, generic):
            bus.shutdown()
