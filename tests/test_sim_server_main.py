"""``vilrt sim-server`` as a real OS process, with a real-time client."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from sim_helpers import ego_at
from vilrt.sim.client import SimLinkClient
from vilrt.sim.params import SimLinkParams
from vilrt.track import Track, TrackParams

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_server_process_serves_a_client_and_saves_the_record(tmp_path):
    port = _free_port()
    record = tmp_path / "traffic.npz"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "vilrt.sim.server_main", "--world", "drive_cycle", "--cycle", "udds",
                             "--port", str(port), "--record", str(record)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    track = Track.from_params(TrackParams())
    client = SimLinkClient(SimLinkParams(server_port=port))
    try:
        assert proc.stdout.readline().startswith("vilrt sim-server: drive_cycle world")
        received = 0
        for _ in range(100):  # at most ~10 s of 10 Hz periods; stops as soon as data flows
            st = client.step(time.time_ns(), ego_at(track, 300.0, 0.0))
            time.sleep(0.1)
            if st.fresh and st.has_leader:
                received += 1
                if received >= 5:
                    break
        st = client.surroundings(time.time_ns())
        assert st.has_leader and abs(st.gap_m - 2.0) < 0.05  # the PV starts d_min ahead, at rest
        assert st.plan_displacement_m.shape == (18,)
    finally:
        client.close(time.time_ns(), ego_at(track, 300.0, 0.0))
        proc.terminate()
        out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "steps" in out
    rec = np.load(record)
    assert set(rec.files) == {"t_s", "vehicle_id", "s_m", "v_mps", "a_mps2"}
    assert len(rec["t_s"]) > 0 and np.all(rec["vehicle_id"] == 1001)
