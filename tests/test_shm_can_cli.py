"""python-can's own command-line tools over `vilrt_shm`, as real subprocesses: `can.logger` records
frames to ASC / BLF with absolute timestamps, `can.player` replays them (and exits at once) to a
receiver that gets every frame back."""

import os
import select
import signal
import subprocess
import sys
import time

import can
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

FRAMES = [
    can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes([1, 2, 3, 4, 5, 6, 7, 8])),
    can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b""),
    can.Message(arbitration_id=0x18DAF110, is_extended_id=True, data=bytes([0x02, 0x01, 0x0D])),
    can.Message(arbitration_id=0x123, is_extended_id=False, is_remote_frame=True, dlc=4),
    can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, is_fd=True, bitrate_switch=True, data=bytes(range(64))),
    can.Message(arbitration_id=0x321, is_extended_id=False, is_fd=True, data=bytes(range(12))),
] + [can.Message(arbitration_id=0x200 + i, is_extended_id=False, data=i.to_bytes(2, "little")) for i in range(30)]


def tool(ns, module, *args):
    env = dict(os.environ, VILRT_NAMESPACE=ns.name, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", module, "-i", "vilrt_shm", "-c", "cli", "--fd", *args],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def wait_for_output(proc, text, timeout_s=60.0):
    """Read the tool's stdout until it contains `text` (fail on exit or after `timeout_s`)."""
    seen = b""
    deadline = time.monotonic() + timeout_s
    while text.encode() not in seen and time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.5)
        if ready:
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                break
            seen += chunk
    if text.encode() not in seen:
        proc.kill()
        pytest.fail(f"{proc.args[2]} never printed {text!r}: {proc.communicate()[1].decode()}")


def same_frame(a, b):
    return (a.arbitration_id, a.is_extended_id, a.is_remote_frame, a.is_fd, a.bitrate_switch, a.dlc,
            bytes(a.data) if not a.is_remote_frame else b"") == \
           (b.arbitration_id, b.is_extended_id, b.is_remote_frame, b.is_fd, b.bitrate_switch, b.dlc,
            bytes(b.data) if not b.is_remote_frame else b"")


def read_log(path):
    if path.suffix == ".asc":
        return list(can.ASCReader(str(path), relative_timestamp=False))
    return list(can.BLFReader(str(path)))


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_logger_to_file_and_player_back_over_vilrt_shm(ns, tmp_path, suffix):
    path = tmp_path / f"run{suffix}"
    logger = tool(ns, "can.logger", "-f", str(path))
    try:
        wait_for_output(logger, "Can Logger")
        t0 = time.time()
        with can.Bus(interface="vilrt_shm", channel="cli", namespace=ns.name, fd=True) as tx:
            for msg in FRAMES:
                tx.send(msg)
        t1 = time.time()
        time.sleep(1.0)  # the logger reads the frames (it polls every 0.2 ms)
    finally:
        logger.send_signal(signal.SIGINT)
        try:
            _, err = logger.communicate(timeout=60)
        except subprocess.TimeoutExpired:  # never leave it polling the bus after the test
            logger.kill()
            raise
    assert logger.returncode == 0, err.decode()

    logged = read_log(path)
    assert len(logged) == len(FRAMES) and all(same_frame(a, b) for a, b in zip(logged, FRAMES))
    assert all(t0 - 1.0 <= m.timestamp <= t1 + 1.0 for m in logged)  # absolute (epoch) time in the log

    with can.Bus(interface="vilrt_shm", channel="cli", namespace=ns.name, fd=True) as rx:
        player = tool(ns, "can.player", str(path))
        _, err = player.communicate(timeout=60)
        assert player.returncode == 0, err.decode()
        replayed = []
        while len(replayed) < len(FRAMES) and (msg := rx.recv(5)) is not None:  # after the player exited
            replayed.append(msg)
        assert rx.frames_lost == 0
    assert len(replayed) == len(FRAMES) and all(same_frame(a, b) for a, b in zip(replayed, FRAMES))
    assert not [p for p in ns.leftovers() if ".can." in p]
