"""tables.md's paper tables from campaign.json entries: a cell's repetitions (its runs' seeds)
are the table's draws, averaged, with the draws named (`vilrt.campaign.paper.table`)."""

from vilrt.analysis.report import WindowMetrics
from vilrt.campaign.paper import PAPER
from vilrt.campaign.tables import paper_tables


def lap(energy_kwh: float, travel_s: float = 290.0) -> dict:
    return WindowMetrics(0.0, travel_s, travel_s, 3230.0, 3230.0 / travel_s, 3.0, 100, 0, 28.0, 80.0, None,
                         energy_kwh, energy_kwh, 0.0, None, energy_kwh / 3.23).to_dict()


def entry(controller: str, seed: int, energy_per_lap: float, status: str = "done") -> dict:
    laps = [lap(energy_per_lap) for _ in range(6)]  # laps 2-6 are scored
    return {"name": f"{controller}-s{seed}", "status": status, "kind": "stack", "seed": seed, "config": None,
            "settings": {"experiment.scenario": "microsim", "experiment.vehicle": "ev",
                         "experiment.controller": controller},
            "metrics": {"paper_laps": laps}}


def test_a_campaigns_seeds_are_the_draws_of_its_paper_table():
    wie_paper = PAPER[("microsim", "ev")]["wie"][4] / 5
    entries = [entry("w99", 2, 1.2 * wie_paper), entry("w99", 1, wie_paper),   # in the order the runs ended
               entry("idm", 1, 0.9 * wie_paper), entry("idm", 2, 0.9 * wie_paper),
               entry("idm", 3, 5.0 * wie_paper),                       # no WIE of seed 3: not paired
               entry("mpc_u", 1, wie_paper, status="failed"),          # a failed run scores nothing
               entry("mpc_c", 1, wie_paper) | {"metrics": {"paper_laps": []}}]   # nor one without laps
    (text,) = paper_tables(entries)
    assert text.startswith("### microsim ev, mean of 2 draws (seeds 1, 2)")
    rows = {line.split("|")[1].strip(): line for line in text.splitlines() if line.count("|") == 9}
    assert f"/ {5 * 1.1 * wie_paper:.3f} (" in rows["wie"]                 # the mean of seeds 1 and 2
    assert f"/ {5 * 0.9 * wie_paper:.3f} (" in rows["idm"]                 # seed 3 left out
    assert "mpc-u" not in rows
    assert "| mpc-c | 1416 / - (-) |" in rows["mpc-c"] and "mpc-c: no scored lap (missed in every draw)" in text
    per_draw = next(line for line in text.splitlines() if line.startswith("| idm | ") and line.count("|") == 5)
    assert [cell.split(",")[0].strip() for cell in per_draw.split("|")[3:5]] == ["-10.0", "-25.0"]


def test_draws_without_a_scored_wie_have_no_savings_but_every_other_metric():
    wie_paper = PAPER[("microsim", "ev")]["wie"][4] / 5
    entries = [entry("idm", s, 0.9 * wie_paper) for s in (1, 2)] + [entry("mpc_u", s, wie_paper) for s in (1, 2)]
    entries += [entry("w99", s, wie_paper) | {"metrics": {"paper_laps": []}} for s in (1, 2)]
    (text,) = paper_tables(entries)
    rows = [line for line in text.splitlines() if line.count("|") == 5][2:]
    assert [r.split("|")[1].strip() for r in rows] == ["idm", "mpc-u"]     # the paper's order, no WIE draws
    assert all(cell.split(",")[0].strip() == "-" for r in rows for cell in r.split("|")[3:5])
    assert "wie: no scored lap (missed in every draw)" in text


def test_a_campaign_without_seeds_prints_the_single_runs():
    wie_paper = PAPER[("microsim", "ev")]["wie"][4] / 5
    (text,) = paper_tables([entry("w99", 0, wie_paper), entry("idm", 0, 0.9 * wie_paper)])
    assert text.startswith("### microsim ev\n")
    assert "targets: " in text and "per draw" not in text
