"""``vilrt sim-server`` as a real OS process, with a real-time client."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sim_helpers import ego_at
from track_shapes import rounded_rectangle
from vilrt.sim.client import SimLinkClient
from vilrt.sim.params import DriveCycleParams, SimLinkParams
from vilrt.track import Track, TrackParams

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(tmp_path, track: Track, s_m: float, *flags: str):
    """Run ``python -m vilrt.sim.server_main`` with `flags`, hold a client at `s_m` of `track` until
    its leader's data flows; returns (the client's surroundings, stdout, stderr, returncode, record)."""
    port = _free_port()
    record = tmp_path / "traffic.npz"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "vilrt.sim.server_main", "--world", "drive_cycle", "--cycle", "udds",
                             "--port", str(port), "--record", str(record), *flags],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    client = SimLinkClient(SimLinkParams(server_port=port))
    try:
        assert proc.stdout.readline().startswith("vilrt sim-server: drive_cycle world")
        received = 0
        for _ in range(100):  # at most ~10 s of 10 Hz periods; stops as soon as data flows
            st = client.step(time.time_ns(), ego_at(track, s_m, 0.0))
            time.sleep(0.1)
            if st.fresh and st.has_leader:
                received += 1
                if received >= 5:
                    break
        st = client.surroundings(time.time_ns())
    finally:
        client.close(time.time_ns(), ego_at(track, s_m, 0.0))
        proc.terminate()
        out, err = proc.communicate(timeout=20)
    return st, out, err, proc.returncode, np.load(record)


def test_server_process_serves_a_client_and_saves_the_record(tmp_path):
    st, out, err, rc, rec = _serve(tmp_path, Track.from_params(TrackParams()), 300.0)
    assert st.has_leader and abs(st.gap_m - 2.0) < 0.05  # the PV starts d_min ahead, at rest
    assert st.plan_displacement_m.shape == (18,)
    assert rc == 0, err
    assert "steps" in out
    assert set(rec.files) == {"t_s", "vehicle_id", "s_m", "v_mps", "a_mps2"}
    assert len(rec["t_s"]) > 0 and np.all(rec["vehicle_id"] == 1001)
    assert rec["s_m"][0] == pytest.approx(300.0 + 2.0 + DriveCycleParams().vehicle_length_m, abs=0.5)


def test_server_process_serves_a_surveyed_track(tmp_path):
    """`--track DIR`: the server maps the client's position onto that track (on the stadium the
    rounded rectangle's s = 200 m point lies elsewhere, so the PV would start elsewhere)."""
    track = rounded_rectangle(tmp_path / "rrect")
    stadium = Track.from_params(TrackParams())
    x, y, _ = track.position(200.0)
    assert abs(stadium.project(x, y)[0] - 200.0) > 100.0  # the test can tell the tracks apart
    st, out, err, rc, rec = _serve(tmp_path, track, 200.0, "--track", str(tmp_path / "rrect"))
    assert rc == 0, err
    assert st.has_leader and abs(st.gap_m - 2.0) < 0.05
    assert rec["s_m"][0] == pytest.approx(200.0 + 2.0 + DriveCycleParams().vehicle_length_m, abs=0.5)


def test_server_process_refuses_a_missing_track(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "vilrt.sim.server_main", "--track", str(tmp_path / "nowhere")],
                          env=dict(os.environ, PYTHONPATH=str(REPO)), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "cannot load the track" in proc.stderr and "nowhere" in proc.stderr and "Traceback" not in proc.stderr


def _sim_server(*flags: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vilrt.ops.cli", "sim-server", *flags],
                          env=dict(os.environ, PYTHONPATH=str(REPO)), capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("flags, says", [
    (("--port", "99999"), "argument --port: expected a whole number 0..65535"),
    (("--host", "nosuch.invalid"), "cannot resolve the host 'nosuch.invalid'"),
    (("--world", "sumo", "--num-cavs", "-3"), "argument --num-cavs: expected a whole number >= 0"),
    (("--world", "sumo", "--num-cavs", "75"), "num_cavs must be 0..num_vehicles (74), not 75"),
    (("--world", "sumo", "--num-cavs", "2", "--cav-controller", "mpc-x"), "argument --cav-controller: invalid choice"),
    (("--duration", "-1"), "argument --duration: expected seconds > 0"),
    (("--duration", "0"), "argument --duration: expected seconds > 0"),
    (("--duration", "nan"), "argument --duration: expected seconds > 0"),
    (("--record", "/proc/nope/x.npz"), "cannot write /proc/nope/x.npz"),
    (("--config", "/nonexistent/sim.toml"), "/nonexistent/sim.toml"),
], ids=["port-range", "host", "num-cavs-negative", "num-cavs-too-many", "cav-controller", "duration-negative",
        "duration-zero", "duration-nan", "record-path", "config-missing"])
def test_bad_sim_server_flags_exit_2_with_one_line_before_serving(flags, says):
    """Each is refused before the server starts (no `... world on ...` line, nothing run)."""
    result = _sim_server("--port", "0", *flags)
    assert result.returncode == 2, result.stderr
    assert says in result.stderr and "Traceback" not in result.stderr, result.stderr
    assert "world on" not in result.stdout


def test_sim_server_on_a_taken_port_exits_1_naming_the_address():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        result = _sim_server("--port", str(port), "--duration-s", "5")  # the old name of --duration
    assert result.returncode == 1, result.stderr
    assert f"cannot listen on 127.0.0.1:{port}: Address already in use" in result.stderr
    assert "Traceback" not in result.stderr and "world on" not in result.stdout


def test_sim_server_takes_the_controller_spellings_of_vilrt_start():
    result = _sim_server("--port", "0", "--world", "sumo", "--num-cavs", "2", "--cav-controller", "mpc-u",
                         "--duration-s", "0.3")
    assert result.returncode == 0, result.stderr
    assert "sumo world on" in result.stdout


def test_sim_server_help_lists_config():
    result = _sim_server("--help")
    assert result.returncode == 0 and "--config CONFIG" in result.stdout and "sim_server.toml" in result.stdout
