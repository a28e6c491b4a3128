"""Receiver transports on real ptys and loopback sockets: unplug/replug with backoff, a stalled
TCP stream, a closed connection, UDP datagrams; every event counted and logged, never raised."""

import logging
import os
import socket
import time

import pytest

from gnss_helpers import S, Rig, nmea
from vilrt.drivers.gnss.stream_framing import DropCounter
from vilrt.drivers.gnss.transport import SerialTransport, TcpClientTransport, UdpTransport
from vilrt.plant.receivers import TcpServerLink

TIMING = {"backoff_initial_s": 0.5, "backoff_max_s": 2.0, "stall_s": 1.0}
LINE = nmea("GNHDT,90.00,T")


def drops():
    return DropCounter(logging.getLogger("test.transport"), "test")


def read_until(transport, now_ns, n, timeout_s=5.0):
    """Read (non-blocking) until `n` bytes arrived; real sockets/ptys deliver asynchronously."""
    data, deadline = b"", time.monotonic() + timeout_s
    while len(data) < n and time.monotonic() < deadline:
        data += transport.read(now_ns)
        time.sleep(0.001)
    return data


def test_a_replugged_serial_receiver_is_reopened_after_the_backoff(tmp_path, caplog):
    rig = Rig(tmp_path, **TIMING)
    t = rig.driver.transport
    try:
        rig.link.replug()  # unplugged: the old pty is gone; plugged in again as a new device
        assert t.read(2 * S) == b""
        assert not t.is_open and rig.drops["lost"] == 1
        assert "reopening in 0.5 s" in caplog.text
        assert t.read(2 * S + 400_000_000) == b"" and t.opens == 1  # inside the backoff: not yet
        assert t.read(2 * S + 600_000_000) == b"" and t.is_open and t.opens == 2
        rig.link.write(LINE)
        assert read_until(t, 2 * S + 700_000_000, len(LINE)) == LINE
    finally:
        rig.close()


def test_a_missing_device_is_waited_for_then_backs_off_exponentially_up_to_the_maximum(tmp_path, caplog):
    d = drops()
    t = SerialTransport(tmp_path / "ttyACM9", 115200, d, **TIMING)
    now = S
    opens_tried = []
    with caplog.at_level(logging.INFO, logger="test.transport"):
        for _ in range(50):  # 5 s in 0.1 s steps
            before = d.counts["open_failed"]
            t.read(now)
            if d.counts["open_failed"] > before:
                opens_tried.append(round((now - S) * 1e-9, 1))
            now += 100_000_000
    # waited for stall_s = 1 s (tried at 0, 0.5), then counted with backoff 0.5, 1, 2 (max), ...
    assert opens_tried == [1.0, 1.5, 2.5, 4.5]
    first_warning = next(r for r in caplog.records if r.levelno >= logging.WARNING)
    assert "dropped open_failed (1 so far)" in first_warning.getMessage()
    assert [r.getMessage() for r in caplog.records if r.levelno == logging.INFO] == [
        f"serial {tmp_path / 'ttyACM9'}: not there yet, waiting up to 1.0 s"]


def test_a_device_that_appears_while_the_driver_waits_is_opened_without_a_drop(tmp_path, caplog):
    """The bench's start: the drivers start while the plant makes the ptys they read."""
    d = drops()
    link = tmp_path / "gnss.pty"
    t = SerialTransport(link, 115200, d, **TIMING)
    with caplog.at_level(logging.WARNING):
        assert t.read(S) == b"" and not t.is_open
        master, slave = os.openpty()
        try:
            link.symlink_to(os.ttyname(slave))
            assert t.read(S + 400_000_000) == b"" and not t.is_open  # the next try is one initial backoff on
            t.read(S + 500_000_000)
            assert t.is_open and t.opens == 1
            os.write(master, LINE)
            assert read_until(t, S + 600_000_000, len(LINE)) == LINE
        finally:
            t.close()
            os.close(master)
            os.close(slave)
    assert d.total() == 0 and not caplog.records


@pytest.fixture
def server():
    srv = socket.create_server(("127.0.0.1", 0))
    yield srv
    srv.close()


def connect(server):
    """A TCP client transport connected to `server`: (drops, transport, server-side socket)."""
    d = drops()
    t = TcpClientTransport("127.0.0.1", server.getsockname()[1], d, **TIMING)
    t.read(S)
    conn, _ = server.accept()
    return d, t, conn


def test_a_stalled_tcp_stream_is_closed_and_reconnected(server):
    d, t, conn = connect(server)
    conn.sendall(LINE)
    assert read_until(t, S + 100_000_000, len(LINE)) == LINE
    assert t.read(S + 1_050_000_000) == b"" and t.is_open  # silent 0.95 s: still within stall_s
    assert t.read(S + 1_200_000_000) == b"" and not t.is_open  # silent 1.1 s: stalled
    assert d.counts["stall"] == 1
    t.read(S + 1_800_000_000)  # after the 0.5 s backoff: connects again
    conn2, _ = server.accept()
    conn2.sendall(LINE)
    assert read_until(t, S + 1_900_000_000, len(LINE)) == LINE and t.opens == 2
    for c in (conn, conn2):
        c.close()
    t.close()


def test_a_tcp_connection_closed_by_the_receiver_is_counted_and_retried(server):
    d, t, conn = connect(server)
    conn.close()
    deadline = time.monotonic() + 5
    while t.is_open and time.monotonic() < deadline:
        t.read(S)
    assert d.counts["lost"] == 1 and not t.is_open
    server.close()  # nobody listens any more: the reconnect fails, counted
    deadline = time.monotonic() + 5
    now = S + S
    while d.counts["lost"] + d.counts["open_failed"] < 2 and time.monotonic() < deadline:
        t.read(now)
    assert d.counts["lost"] + d.counts["open_failed"] == 2
    t.close()


def test_udp_datagrams_are_read_in_order():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    d = drops()
    t = UdpTransport("127.0.0.1", port, d, **TIMING)
    t.read(S)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for i in range(3):
        tx.sendto(nmea(f"GNHDT,{i}.00,T"), ("127.0.0.1", port))
    tx.close()
    want = b"".join(nmea(f"GNHDT,{i}.00,T") for i in range(3))
    assert read_until(t, S, len(want)) == want
    t.close()


def test_the_bench_tcp_receiver_serves_a_driver_and_drops_bytes_while_nobody_listens():
    link = TcpServerLink(0)
    try:
        link.write(LINE)
        assert link.dropped == len(LINE) and link.written == 0
        t = TcpClientTransport("127.0.0.1", link.port, drops(), **TIMING)
        t.read(S)
        deadline = time.monotonic() + 5
        while link.written == 0 and time.monotonic() < deadline:
            t.read(S)
            link.write(LINE)
        assert read_until(t, S, len(LINE)) == LINE
        t.close()
    finally:
        link.close()
