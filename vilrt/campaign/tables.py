"""`tables.md` of a campaign, from its runs' recorded metrics (campaign.json):

- stack runs: one table per run (the whole drive: travel time, average headway, mean and max
  gap, net fuel or energy, laps), then the paper's tables (`vilrt.campaign.paper`) for every
  (scenario, vehicle) the campaign ran, repetitions averaged per controller;
- ring runs: the penetration table (`vilrt.campaign.penetration`).
"""

from __future__ import annotations

from vilrt.analysis.report import WindowMetrics
from vilrt.campaign import paper
from vilrt.campaign.plan import experiment_of
from vilrt.formatting import value_or_dash


def laps_of(entry: dict) -> list[WindowMetrics]:
    """The run's laps as the paper scores them, as recorded in campaign.json (`paper_laps`)."""
    return [WindowMetrics(**lap) for lap in (entry["metrics"] or {}).get("paper_laps") or []]



def run_table(entries: list[dict]) -> str:
    rows = ["| run | status | travel time [s] | avg headway [s] | mean gap [m] | max gap [m] | net fuel [L] | "
            "net energy [kWh] | laps (complete) |", "|---|---|---|---|---|---|---|---|---|"]
    for e in sorted(entries, key=lambda e: e["name"]):
        w = (e["metrics"] or {}).get("run") or {}
        laps = (e["metrics"] or {}).get("laps", [])
        rows.append(f"| {e['name']} | {e['status']} | {value_or_dash(w.get('travel_time_s'), '.1f')} | "
                    f"{value_or_dash(w.get('avg_headway_s'), '.2f')} | {value_or_dash(w.get('mean_gap_m'), '.1f')} | "
                    f"{value_or_dash(w.get('max_gap_m'), '.1f')} | {value_or_dash(w.get('net_fuel_l'), '.3f')} | "
                    f"{value_or_dash(w.get('net_energy_kwh'), '.3f')} | {len(laps)} ({sum(1 for lap in laps if lap['complete'])}) |")
    return "\n".join(rows)


def paper_tables(entries: list[dict]) -> list[str]:
    """The paper's tables of the (scenario, vehicle) pairs among the finished stack runs, each
    controller's repetitions (its runs' seeds) as the table's draws."""
    groups: dict[tuple[str, str], dict[str, dict]] = {}
    for e in sorted(entries, key=lambda e: e["seed"]):  # the draws in seed order, not in the order runs ended
        if e["status"] != "done":
            continue
        scenario, vehicle, controller = experiment_of(e["settings"], e["config"])
        s = paper.score(scenario, vehicle, laps_of(e))
        cell = groups.setdefault((scenario, vehicle), {}).setdefault(paper.paper_controller(controller), {})
        if s is not None:
            cell[e["seed"]] = s
    return [paper.table(scenario, vehicle, groups[(scenario, vehicle)])
            for scenario, vehicle in sorted(groups, key=lambda g: (paper.SCENARIOS.index(g[0]), paper.VEHICLES.index(g[1])))]


def write_tables(entries: list[dict], path) -> str:
    """Write tables.md for these campaign.json runs; returns its text."""
    from vilrt.campaign.penetration import penetration_table

    stack = [e for e in entries if e["kind"] == "stack"]
    ring = [e for e in entries if e["kind"] == "ring"]
    parts = ["# Campaign results", ""]
    if stack:
        parts += ["## Runs (whole drive)", "", run_table(stack), "", "## The paper's tables", ""] + paper_tables(stack)
    if ring:
        parts += ["## CAV penetration in the ring", "", penetration_table(ring), ""]
    text = "\n".join(parts) + "\n"
    path.write_text(text)
    return text
