"""tools/fidelity.py: cell selection and the paper | vilrt table with its issue-10 target verdicts
(the runs themselves are lock-step stacks, exercised by tests/test_stack.py)."""

import dataclasses

import numpy as np
import pytest
from tool_modules import load_tool


@pytest.fixture(scope="module")
def tool():
    return load_tool("fidelity")


def test_only_picks_cells(tool):
    assert len(tool.parse_only(None)) == 24
    cells = tool.parse_only("us06:icev:wie,mpc-c,udds:ev")
    assert [c.name for c in cells] == ["us06-icev-wie", "us06-icev-mpc-c", "udds-ev-wie", "udds-ev-idm",
                                       "udds-ev-mpc-u", "udds-ev-mpc-c"]
    with pytest.raises(SystemExit):
        tool.parse_only("us07")


def _paper_score(tool, scenario, vehicle, ctl, energy_factor=1.0, headway_factor=1.0):
    travel, headway, mean_gap, max_gap, energy = tool.PAPER[(scenario, vehicle)][ctl]
    return tool.Score(travel, headway * headway_factor, mean_gap, max_gap, energy * energy_factor, 3, 3)


def _one_draw(scores):
    """A table's draws of single runs (the configured seed): controller -> {None: score}."""
    return {ctl: {None: s} for ctl, s in scores.items()}


def test_table_meets_every_target_on_the_paper_numbers_and_names_each_miss(tool):
    exact = _one_draw({c: _paper_score(tool, "us06", "icev", c) for c in tool.CONTROLLERS})
    assert "targets: all met" in tool.table("us06", "icev", exact)
    off = dict(exact, **_one_draw({"mpc-c": _paper_score(tool, "us06", "icev", "mpc-c", 1.3, 1.4)}))
    text = tool.table("us06", "icev", off)
    assert "mpc-c saving off by +20.4 pp" in text          # -32.0 % -> -11.6 %
    assert "mpc-c headway +40 %" in text
    assert "ranking MPC-C < MPC-U < WIE broken" in text


def test_a_drive_cycle_is_scored_over_the_papers_pass_of_the_modified_cycle(tool, tmp_path):
    """Issue 10 item 7: the paper's US06 tables score one pass of the modified cycle (6.75 km,
    Fig. VILDriveCycles, 560 s), not 3 track laps (9.69 km, ~855 s: the old scoring)."""
    from sim_helpers import shared_dir
    from test_report import records, write
    from vilrt.sim.drive_cycle import PAPER_PV_START_BEFORE_UTURN_M, modified_cycle
    from vilrt.sim.params import DriveCycleParams
    from vilrt.track import Track, TrackParams

    track = Track.from_params(TrackParams())
    p = DriveCycleParams(cycle="us06")
    _, s, v_pv, _ = modified_cycle(p, track, track.uturns[0][0] - PAPER_PV_START_BEFORE_UTURN_M)
    assert p.dt_s == 0.1                                      # 10 Hz, as the bench records
    lag = 15                                                  # the ego drives the PV's speed 1.5 s late
    v_ego = np.concatenate((np.zeros(lag), v_pv[:-lag]))
    d_ego = np.concatenate(([0.0], np.cumsum(0.05 * (v_ego[1:] + v_ego[:-1]))))
    n = len(v_pv)
    gap = (s - s[0]) - d_ego + p.start_gap_m
    rec = write(tmp_path / "us06.mcap", {
        "ego.state": records("ego.state", n, v_mps=v_ego, valid=1),
        "sim.surroundings": records("sim.surroundings", n, gap_m=gap, has_leader=1, fresh=1, pv_v_mps=v_pv),
        "energy": records("energy", n, fuel_l=d_ego * 1e-4)})  # 10 L/100 km
    paper_fig = np.loadtxt(shared_dir() / "data" / "paper" / "EPA_US06_modified__Modified_EPA_US06.csv",
                           delimiter=",", skiprows=1)
    paper_pass_m = float(np.sum(np.diff(paper_fig[:, 0]) * 0.5 * (paper_fig[1:, 1] + paper_fig[:-1, 1])))
    sc, _ = tool.score(tool.Cell("us06", "icev", "wie"), rec)
    assert sc.laps_scored == sc.laps_wanted == 1
    assert sc.travel_s == pytest.approx(tool.PAPER[("us06", "icev")]["wie"][0], rel=0.03)   # 560 s
    assert sc.energy * 1e4 == pytest.approx(paper_pass_m, rel=0.03)                        # 6.75 km
    ev, _ = tool.score(tool.Cell("us06", "ev", "wie"), rec)                                  # footnote: 520 s
    assert ev.travel_s == pytest.approx(tool.PAPER[("us06", "ev")]["wie"][0], rel=0.03)
    # a recording without a PV, or whose PV stops recording before the pass ends, is not scored
    cut = 5000                                                # 500 s < the 572 s pass
    short = write(tmp_path / "short.mcap", {
        "ego.state": records("ego.state", cut, v_mps=v_ego[:cut], valid=1),
        "sim.surroundings": records("sim.surroundings", cut, gap_m=gap[:cut], has_leader=1, fresh=1,
                                    pv_v_mps=v_pv[:cut])})
    no_pv = write(tmp_path / "no_pv.mcap", {"ego.state": records("ego.state", n, v_mps=v_ego, valid=1)})
    assert tool.score(tool.Cell("us06", "icev", "wie"), short) == (None, None)
    assert tool.score(tool.Cell("us06", "icev", "wie"), no_pv) == (None, None)


def test_microsim_fuel_is_split_like_the_papers_lap3_traces_window_rest_and_standstill(tool, tmp_path):
    """The split behind docs/fidelity.md's "where the fuel goes": the ego laps the 3230 m track
    at 10 m/s, standing 30 s once per lap at 3000 m (outside the traces' 500-2800 m window),
    burning 1 g/s moving in the window, 3 g/s moving outside it and 0.25 g/s standing. The OBD
    logger's commanded lambda is 1 but for one rich sample in lap 1 (discarded, as the paper
    discards it) and one in lap 4; fuel cut-off and other PIDs do not count."""
    from test_report import records, write

    lap_m, v, stand_s, dt = 3230.0, 10.0, 30.0, 0.1
    lap_s = lap_m / v + stand_s
    t = np.arange(0.0, 7 * lap_s, dt)
    in_lap = t % lap_s
    position = np.where(in_lap < 300.0, in_lap * v, np.where(in_lap < 300.0 + stand_s, 3000.0,
                                                            (in_lap - stand_s) * v)) % lap_m
    moving = (in_lap < 300.0) | (in_lap >= 300.0 + stand_s)
    distance = np.concatenate(([0.0], np.cumsum(np.where(moving, v, 0.0)[1:] * dt)))
    window = (position >= 500.0) & (position < 2800.0)
    rate_gps = np.where(moving, np.where(window, 1.0, 3.0), 0.25)
    fuel_l = np.concatenate(([0.0], np.cumsum(rate_gps[1:] * dt))) / 745.0   # 0.745 kg/L (etc/energy.toml)
    n = t.size
    pid = np.where(np.arange(n) % 2 == 0, 0x44, 0x06)               # lambda and STFT [%] alternate
    value = np.where(pid == 0x44, 1.0, -4.0)
    value[(pid == 0x44) & (in_lap > 100.0)] = 1.99997               # fuel cut-off in every lap
    value[np.flatnonzero(pid == 0x44)[[200, int(3.5 * lap_s / dt) // 2]]] = (0.71, 0.82)
    rec = write(tmp_path / "ring.mcap", {
        "ego.state": records("ego.state", n, s_m=distance % lap_m, v_mps=np.where(moving, v, 0.0), valid=1),
        "sim.surroundings": records("sim.surroundings", n, gap_m=30.0, has_leader=1, fresh=1, pv_v_mps=v),
        "energy": records("energy", n, fuel_l=fuel_l),
        "obd.samples": records("obd.samples", n, pid=pid, value=value)}, config="[track]\nlap_length_m = 3230.0\n")
    sc, split = tool.score(tool.Cell("microsim", "icev", "wie"), rec)
    assert sc.laps_scored == 5
    assert split.window_g == pytest.approx(2300.0 / v * 1.0, rel=0.01)
    assert split.rest_g == pytest.approx(930.0 / v * 3.0, rel=0.01)
    assert split.standstill_g == pytest.approx(stand_s * 0.25, rel=0.02)
    assert split.lap_g == pytest.approx(sc.energy / 5 * 745.0, rel=0.01)   # the table's fuel, all of it
    assert split.richest_lambda == pytest.approx(0.82, abs=1e-6)
    text = tool.split_table({"wie": split, "mpc-c": None})
    assert "| wie | 195 / 230 | 186 / 287 (8 at standstill) | 381 / 517 | 49 / 55 % | 0.70 / 0.82 |" in text
    assert "| mpc-c | 140 / - |" in text and text.rstrip().endswith("| 0.88 / - |")
    assert tool.score(tool.Cell("us06", "icev", "wie"), rec)[1] is None   # split only for the microsimulated ICEV


def test_compare_holds_each_row_to_the_docs_current_table_and_names_what_differs(tool, tmp_path):
    """`--compare docs/fidelity.md`: the doc's first table per scenario and vehicle is the current
    one (older stops' tables follow it); every printed row against it, the fuel split ignored."""
    exact = _one_draw({c: _paper_score(tool, "us06", "icev", c) for c in tool.CONTROLLERS})
    now = tool.table("us06", "icev", exact)
    older = tool.table("us06", "icev", dict(exact, wie={None: _paper_score(tool, "us06", "icev", "wie", 1.1)}))
    doc = tmp_path / "fidelity.md"
    doc.write_text(f"## Matrix\n\n{now.replace('### ', '#### ')}\n\n### An older stop\n\n{older.replace('### ', '#### ')}\n")
    rows = tool.table_rows(now)
    assert set(rows) == {("us06 icev", c) for c in (*tool.CONTROLLERS, "targets")}
    assert tool.compare(now + "\n| wie | after the targets: the fuel split, not the table |\n", doc) == []
    differences = tool.compare(older, doc)
    assert [d.split(":")[0] for d in differences] == ["us06 icev wie", "us06 icev idm", "us06 icev mpc-u",
                                                      "us06 icev mpc-c", "us06 icev targets"]
    assert tool.compare(now.replace("us06 icev", "udds ev"), doc)[0] == f"udds ev wie: not in {doc}"
    # one cell of the table (--only us06:icev:wie): its row is compared, the partial targets line is not
    off_wie = tool.table("us06", "icev", {"wie": {None: _paper_score(tool, "us06", "icev", "wie", 0.7)}})
    assert "targets: WIE energy -30.0 %" in off_wie
    assert tool.compare(off_wie, doc)[0].startswith("us06 icev wie:") and len(tool.compare(off_wie, doc)) == 1
    assert tool.compare(tool.table("us06", "icev", {"wie": exact["wie"]}), doc) == []


def test_every_cell_runs_with_the_overrides_given(tool, tmp_path):
    """`--set` goes to each cell's `vilrt start` (a stand-in checkout records the command line)."""
    root = tmp_path / "checkout"
    (root / ".venv" / "bin").mkdir(parents=True)
    vilrt = root / ".venv" / "bin" / "vilrt"
    vilrt.write_text(f'#!/bin/sh\necho "$@" > {tmp_path / "argv"}\n')
    vilrt.chmod(0o755)
    cell = tool.Cell("microsim", "ev", "wie")
    assert tool.run_cell(cell, tmp_path / "out", 5.0, root, True, ("sim_server.sumo.seed=7", "a.b=1")) is None
    argv = (tmp_path / "argv").read_text().split()
    assert argv[:3] == ["start", "--fast", "--fused"]
    assert argv[-4:] == ["--set", "sim_server.sumo.seed=7", "--set", "a.b=1"]
    assert argv[argv.index("--scenario") + 1] == "microsim" and argv[argv.index("--duration") + 1] == "5.0"


def test_draws_of_the_ring_are_scored_as_their_mean_with_each_verdict_counted_per_draw(tool):
    """`--seeds`: a cell's draws (seeds of the ring's drivers) are averaged; a target missed on the
    mean says in how many draws it is missed, one met on the mean but missed in a draw says so, and
    each draw's saving is against the WIE of the same draw."""
    wie = tool.PAPER[("microsim", "ev")]["wie"][4]
    idm_paper = tool.PAPER[("microsim", "ev")]["idm"][4]

    def draw(wie_factor, idm_energy, travel_factor=1.0):
        d = {c: _paper_score(tool, "microsim", "ev", c) for c in tool.CONTROLLERS}
        d["wie"] = _paper_score(tool, "microsim", "ev", "wie", wie_factor)
        d["idm"] = dataclasses.replace(d["idm"], travel_s=d["idm"].travel_s * travel_factor, energy=idm_energy)
        return d

    # IDM's saving against WIE per draw: -8.8 % (the paper's), -25 %, -20 %; mean -18.0 %
    draws = {7: draw(1.0, idm_paper), 8: draw(1.0, 0.75 * wie, 1.05), 9: draw(1.0, 0.80 * wie)}
    by_controller = {c: {seed: d[c] for seed, d in draws.items()} for c in tool.CONTROLLERS}
    text = tool.table("microsim", "ev", by_controller)
    assert text.startswith("### microsim ev, mean of 3 draws (seeds 7, 8, 9)")
    mean_idm = (idm_paper + 0.75 * wie + 0.80 * wie) / 3
    saving = 100 * (mean_idm / wie - 1)
    idm_row = next(line for line in text.splitlines() if line.startswith("| idm |"))
    assert f"{idm_paper:.3f} / {mean_idm:.3f}" in idm_row and f"/ {saving:+.1f} (" in idm_row
    targets = next(line for line in text.splitlines() if line.startswith("targets (on the mean): "))
    assert f"idm saving off by {saving + 8.8:+.1f} pp (missed in 2 of 3 draws: seed 8, seed 9)" in targets
    # the travel time: +1.7 % on the mean (met), +5 % in draw 8
    assert "met on the mean, missed in 1 of 3 draws (seed 8: idm travel time +5.0 %)" in targets
    assert "wie" not in targets                                   # WIE met its targets in every draw
    per_draw = next(line for line in text.splitlines() if line.startswith("| idm | ") and line.count("|") == 6)
    assert per_draw.split("|")[3:6] == [" -8.8, 1429, 5.81 ", " -25.0, 1500, 5.81 ", " -20.0, 1429, 5.81 "]
    # a draw's saving is against its own WIE: a WIE 10 % dearer in draw 9 only moves draw 9
    draws[9]["wie"] = _paper_score(tool, "microsim", "ev", "wie", 1.1)
    text = tool.table("microsim", "ev", {c: {seed: d[c] for seed, d in draws.items()} for c in tool.CONTROLLERS})
    row = next(line for line in text.splitlines() if line.startswith("| idm | ") and line.count("|") == 6)
    assert row.split("|")[5] == f" {100 * (0.80 / 1.1 - 1):+.1f}, 1429, 5.81 "


def test_a_draw_missing_for_one_controller_is_left_out_of_every_mean(tool):
    """Draws pair across controllers: a seed whose run failed for one controller is not averaged
    into the others (their means would be over other traffic)."""
    base = {c: _paper_score(tool, "microsim", "icev", c) for c in tool.CONTROLLERS}
    dear = {c: _paper_score(tool, "microsim", "icev", c, 2.0) for c in tool.CONTROLLERS}
    draws = {c: {1: base[c], 2: base[c], 3: dear[c]} for c in tool.CONTROLLERS}
    del draws["mpc-c"][3]
    text = tool.table("microsim", "icev", draws)
    assert "mean of 2 draws (seeds 1, 2)" in text and "targets (on the mean): all met" in text
    assert "seed 3" not in text


def test_seeds_repeat_only_the_ring_cells_each_in_its_own_run_directory(tool, tmp_path):
    cells = tool.with_seeds(tool.parse_only("microsim:ev:wie,us06:ev:wie"), (42, 1))
    assert [c.name for c in cells] == ["microsim-ev-wie-s42", "microsim-ev-wie-s1", "us06-ev-wie"]
    assert cells[1].overrides == ("sim_server.sumo.seed=1",) and cells[2].overrides == ()
    assert tool.with_seeds(cells[2:], ()) == cells[2:]
    assert tool.parse_seeds("42,1,2") == (42, 1, 2)
    for bad in ("42,x", "1,1", ""):
        with pytest.raises(Exception, match="integers|repeat"):
            tool.parse_seeds(bad)
    root = tmp_path / "checkout"
    (root / ".venv" / "bin").mkdir(parents=True)
    (root / ".venv" / "bin" / "vilrt").write_text(f'#!/bin/sh\necho "$@" > {tmp_path / "argv"}\n')
    (root / ".venv" / "bin" / "vilrt").chmod(0o755)
    tool.run_cell(cells[1], tmp_path / "out", 5.0, root, True, ("a.b=1",))
    argv = (tmp_path / "argv").read_text().split()
    assert argv[-4:] == ["--set", "a.b=1", "--set", "sim_server.sumo.seed=1"]
    assert argv[argv.index("--run-dir") + 1] == str(tmp_path / "out" / "microsim-ev-wie-s1")
    with pytest.raises(SystemExit):                              # --seeds and a seed of --set
        tool.main(["--seeds", "1,2", "--set", "sim_server.sumo.seed=3", "--rescore", "--out", str(tmp_path)])
    with pytest.raises(SystemExit) as usage:                     # a --compare file that is not there: before any run
        tool.main(["--compare", str(tmp_path / "missing.md"), "--rescore", "--out", str(tmp_path)])
    assert usage.value.code == 2


def test_a_mean_of_draws_compares_only_with_a_mean_of_the_same_draws(tool, tmp_path):
    single = {c: {None: _paper_score(tool, "microsim", "icev", c)} for c in tool.CONTROLLERS}
    three = {c: {s: _paper_score(tool, "microsim", "icev", c) for s in (42, 1, 2)} for c in tool.CONTROLLERS}
    doc = tmp_path / "fidelity.md"
    doc.write_text(tool.table("microsim", "icev", three).replace("### ", "#### ") + "\n"
                   + tool.table("microsim", "icev", single).replace("### ", "#### "))
    assert tool.compare(tool.table("microsim", "icev", three), doc) == []
    assert tool.compare(tool.table("microsim", "icev", single), doc) == []
    other = {c: {s: _paper_score(tool, "microsim", "icev", c) for s in (42, 1, 3)} for c in tool.CONTROLLERS}
    assert tool.compare(tool.table("microsim", "icev", other), doc)[0].endswith(f"wie: not in {doc}")
