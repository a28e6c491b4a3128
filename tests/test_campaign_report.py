"""`vilrt campaign` without running anything: reports from campaign.json (runs whose recordings are
gone or unusable, the runs of an earlier campaign file in the same directory), and a Ray cluster
address that cannot be reached or is given without the Ray backend."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from instance_helpers import child_env
from vilrt.campaign.execute import entry
from vilrt.campaign.keys import run_key
from vilrt.campaign.plan import load_plan

C1 = """
[campaign]
duration_s = 12.0

[base]
scenario = "us06"
vehicle = "icev"

[axes]
controller = ["w99", "idm"]
"""
C3 = C1.replace('["w99", "idm"]', '["mpc-u"]')


def campaign(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vilrt.ops.cli", "campaign", *args], capture_output=True, text=True,
                          env=child_env(), timeout=300)


def finished(tmp_path: Path, text: str, name: str) -> tuple[Path, dict[str, dict]]:
    """The campaign file and its runs recorded as done, each with an empty recording."""
    path = tmp_path / name
    path.write_text(text)
    runs = {}
    for run in load_plan(path).runs:
        rec = tmp_path / f"{run.name}.mcap"
        rec.touch()
        runs[run.name] = entry(run, run_key(run), "done", [], 1.0, rec)
    return path, runs


def rows(out: Path) -> list[str]:
    return [line.split("|")[1].strip() for line in (out / "tables.md").read_text().splitlines()
            if line.startswith("| ") and "| done |" in line]


def test_a_report_leaves_out_runs_whose_recording_is_missing_or_empty_naming_them(tmp_path):
    path, runs = finished(tmp_path, C1, "c1.toml")
    Path(runs["w99"]["result"]).unlink()  # moved away; idm's is 0 bytes
    out = tmp_path / "out"
    out.mkdir()
    (out / "campaign.json").write_text(json.dumps({"campaign": str(path), "runs": runs}))
    result = campaign("--report", str(out), "--jobs", "1")
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert "run w99 left out: no such recording" in result.stderr and "run idm left out:" in result.stderr
    assert rows(out) == ["idm", "w99"]  # the table from the recorded metrics, in run-name order


def test_the_report_has_the_runs_of_the_campaign_file_the_directory_was_last_run_with(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    _, old = finished(tmp_path, C1, "c1.toml")
    c3, new = finished(tmp_path, C3, "c3.toml")
    (out / "campaign.json").write_text(json.dumps({"campaign": "c1.toml", "runs": old | new}))
    (out / "figures").mkdir()
    (out / "figures" / "us06-icev-controllers.png").write_bytes(b"c1's figure")
    result = campaign(str(c3), "--out", str(out), "--jobs", "1")  # every run of c3 finished: nothing run
    assert result.returncode == 0 and "1 already finished, 0 to run" in result.stdout, result.stdout + result.stderr
    assert rows(out) == ["mpc_u"]
    assert "2 run(s) of an earlier campaign file in campaign.json left out" in result.stdout
    assert not (out / "figures" / "us06-icev-controllers.png").exists()  # mpc_u's recording is unusable: no figure
    (out / "tables.md").unlink()
    result = campaign("--report", str(out), "--jobs", "1")
    assert result.returncode == 0, result.stderr
    assert rows(out) == ["mpc_u"] and "2 run(s) of an earlier campaign file" in result.stdout
    assert sorted(json.loads((out / "campaign.json").read_text())["runs"]) == ["idm", "mpc_u", "w99"]  # kept


def test_the_controller_figure_names_the_window_it_shows(tmp_path, monkeypatch):
    """A run without lap 2 shows its last complete lap or its whole drive, and the axis says which."""
    from vilrt.campaign import figures

    path, runs = finished(tmp_path, C1, "c1.toml")
    drawn = []
    real = figures._figure
    monkeypatch.setattr(figures, "_figure", lambda rows: drawn.append(real(rows)) or drawn[-1])
    line = np.linspace(0.0, 100.0, 5)

    def lines(window):
        return lambda fn, items: [(line, line, "fuel rate [g/s]", line, line, window) for _ in items]

    figures.controller_figures(list(runs.values()), tmp_path, lines("the whole drive"))
    assert drawn[-1][1][-1].get_xlabel() == "position in the whole drive [m]"
    figures.controller_figures(list(runs.values()), tmp_path, lines("lap 1"))
    assert drawn[-1][1][-1].get_xlabel() == "position in lap 1 [m]"


def test_an_unreachable_ray_cluster_exits_1_naming_its_address_nothing_run(tmp_path):
    path, _ = finished(tmp_path, C3, "c3.toml")
    out = tmp_path / "out"
    result = campaign(str(path), "--backend", "ray", "--address", "127.0.0.1:1", "--out", str(out))
    assert result.returncode == 1, result.stdout + result.stderr
    assert "cannot reach the Ray cluster at 127.0.0.1:1: Connection refused" in result.stderr
    assert "Traceback" not in result.stderr and not out.exists()


def test_an_address_without_the_ray_backend_is_a_usage_error(tmp_path):
    path, _ = finished(tmp_path, C3, "c3.toml")
    result = campaign(str(path), "--address", "127.0.0.1:6379", "--out", str(tmp_path / "out"))
    assert result.returncode == 2 and "--address is the Ray cluster's: give it with --backend ray" in result.stderr
    assert not (tmp_path / "out").exists()


def test_a_moved_out_directory_resumes_with_its_finished_runs(tmp_path):
    """campaign.json keeps paths inside `--out` relative to it: a directory moved or copied to
    another place still holds its finished runs (nothing re-run) and reports from them."""
    out = tmp_path / "out"
    path = tmp_path / "c3.toml"
    path.write_text(C3)
    [run] = load_plan(path).runs
    rec = out / "runs" / run.name / "attempt-1" / "recording.mcap"
    rec.parent.mkdir(parents=True)
    rec.touch()
    from vilrt.campaign.results import Results
    results = Results(out, path, [run.name])
    results.record(entry(run, run_key(run), "done", [{"exit": 0, "log": str(rec.parent / "vilrt.log")}], 1.0, rec))
    stored = json.loads((out / "campaign.json").read_text())["runs"][run.name]
    assert stored["result"] == f"runs/{run.name}/attempt-1/recording.mcap"
    assert stored["attempts"][0]["log"] == f"runs/{run.name}/attempt-1/vilrt.log"
    moved = tmp_path / "elsewhere"
    out.rename(moved)
    result = campaign(str(path), "--out", str(moved), "--jobs", "1")
    assert result.returncode == 0 and "1 already finished, 0 to run" in result.stdout, result.stdout + result.stderr
    assert Results(moved, path, [run.name]).finished(run.name, run_key(run))
