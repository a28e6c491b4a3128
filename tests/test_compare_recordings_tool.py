"""tools/compare_recordings.py on small recordings made here: `--exact` leaves out exactly the
expected differences of two runs of the same settings (and names them), and still fails on any
other field; a recording it cannot read is one line and exit 2."""

import json

import numpy as np
import pytest

from tool_modules import load_tool
from vilrt.analysis.recording import RecordingWriter
from vilrt.msgs import topics as T

compare_recordings = load_tool("compare_recordings")
SPECS = (T.EGO, T.PLAN, T.SIM_MESSAGES, T.SIM_SERVER)
N = 20


def _message(session_id: int, x_m: float) -> bytes:
    return json.dumps({"header": {"protocolVersion": 1, "sessionId": str(session_id), "sequence": "1"},
                       "vehicleId": 1, "probe": {"xM": x_m}}).encode()


def recording(path, solve_us=100.0, session_id=11, port=40000, v_mps=10.0, x_m=20.0):
    """N records of each of SPECS at 10 Hz; the arguments are the values the runs may differ in."""
    data = {spec.name: np.zeros(N, spec.dtype) for spec in SPECS}
    for recs in data.values():
        recs["t_ns"] = np.arange(N) * 100_000_000
    data["ego.state"]["v_mps"], data["ego.state"]["valid"] = v_mps, 1
    data["planner.plan"]["solve_us"] = solve_us
    data["sim.messages"]["json"] = _message(session_id, x_m)
    data["sim.server"]["port"] = port
    writer = RecordingWriter(path, list(SPECS), None, {})
    for topic, recs in data.items():
        writer.write(topic, recs)
    writer.close({})
    return path


def test_exact_leaves_out_only_the_expected_differences_and_names_them(tmp_path, capsys):
    a = recording(tmp_path / "a.mcap")
    b = recording(tmp_path / "b.mcap", solve_us=250.0, session_id=987654321, port=51234)
    assert compare_recordings.main([str(a), str(b), "--exact"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[-1] == "IDENTICAL"
    for topic, (what, _) in compare_recordings.EXPECTED.items():
        assert f"{topic}" in out and f"{what}: differs, left out" in out
    rows = compare_recordings.compare(a, b, exact=True)
    assert {what for section, what, _ in rows if section == "expected"} == set(compare_recordings.EXPECTED)


def test_a_recording_against_itself_names_no_expected_difference(tmp_path):
    a = recording(tmp_path / "a.mcap")
    rows = compare_recordings.compare(a, a, exact=True)
    assert [r for r in rows if r[0] == "expected"] == []
    assert all(verdict == "identical" for _, _, verdict in rows)


@pytest.mark.parametrize("field, value, topic", [
    ("v_mps", 10.5, "ego.state"), ("x_m", 20.25, "sim.messages"),
], ids=["ego-speed", "message-content"])
def test_exact_still_fails_on_a_real_difference_beside_the_expected_ones(field, value, topic, tmp_path, capsys):
    a = recording(tmp_path / "a.mcap")
    b = recording(tmp_path / "b.mcap", solve_us=250.0, session_id=987654321, port=51234, **{field: value})
    assert compare_recordings.main([str(a), str(b), "--exact"]) == 1
    out = capsys.readouterr().out
    assert out.splitlines()[-1] == "DIFFERENT"
    [verdict] = [v for section, what, v in compare_recordings.compare(a, b, exact=True)
                 if section == "exact" and what == topic]
    assert verdict.startswith("record 0")


@pytest.mark.parametrize("name, content, says", [
    ("missing.mcap", None, "no such recording"), ("junk.mcap", b"not a recording", "is not an MCAP recording"),
], ids=["missing", "not-mcap"])
def test_a_recording_that_cannot_be_read_is_one_line_and_exit_2(name, content, says, tmp_path, capsys):
    a = recording(tmp_path / "a.mcap")
    b = tmp_path / name
    if content is not None:
        b.write_bytes(content)
    assert compare_recordings.main([str(a), str(b)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("compare_recordings: ") and says in err and str(b) in err and err.count("\n") == 1


def test_an_incomplete_recording_is_named_and_the_verdict_says_it_is_partial(tmp_path, capsys):
    """Two copies of a recording cut short compared IDENTICAL with no word of it (review)."""
    full = recording(tmp_path / "full.mcap")
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 3 // 4])
    assert compare_recordings.main([str(cut), str(cut)]) == 0
    out = capsys.readouterr().out
    assert "recording  A" in out and "INCOMPLETE" in out
    assert out.rstrip().endswith("IDENTICAL (an incomplete recording: up to where it ends)")
    assert compare_recordings.main([str(full), str(full)]) == 0
    assert capsys.readouterr().out.rstrip().endswith("\nIDENTICAL")
