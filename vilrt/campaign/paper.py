"""The paper's result tables: its published values, how a run is scored against them, and the
paper | vilrt | difference table per (scenario, vehicle) with the issue-10 target verdicts.

Scoring (`paper_laps`, `score`): the microsimulation over laps 2-6 of the track (the paper
discards lap 1); a drive cycle over the one pass of its modified cycle that the paper's tables
score (`cycle_pass_m`), not over track laps. Where a microsimulation run completed fewer laps,
energy and travel time are scaled to the paper's lap count (headway and gaps are averages over the
laps it did complete). Used by `vilrt campaign` (tables.md) and `tools/fidelity.py`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from vilrt.analysis.report import MOVING_MPS, RunData, WindowMetrics, distance, metrics, pv_speed
from vilrt.control.following_params import PAPER_CONTROLLER_NAMES
from vilrt.formatting import value_or_dash
from vilrt.plant.paper_traces import V_MOVING_MPS, WINDOW_M
from vilrt.sim.drive_cycle import cycle_scale, load_cycle
from vilrt.sim.params import DriveCycleParams

SCENARIOS = ("microsim", "us06", "udds")
VEHICLES = ("icev", "ev")
CONTROLLERS = ("wie", "idm", "mpc-u", "mpc-c")  # the paper's names (config: w99, idm, mpc_u, mpc_c)
SCORED_LAPS = {"microsim": (2, 6), "us06": (1, 1), "udds": (1, 1)}  # first, last (1-based); a drive cycle's one pass

# The paper's drive-cycle tables score one pass of the modified cycle, not 3 track laps (its
# US06 pass is 6.75 km, 2.1 laps of the 3.23 km track: 3 laps would take ~855 s, the tables say
# 560 s). Cycle time [s] at which the scored pass ends: US06 at 572 s (Fig. VILDriveCycles ends
# at 600 s on a time axis 28 s ahead of the cycle's), on the EV at 7 + 520 s (footnote: "results
# were shortened to the first 520 s"; the PV moves at 7 s); UDDS the whole cycle (1369 s; its
# figure is cut at 1172 s, the tables' 1353 s travel time is the whole cycle's driving).
PAPER_CYCLE_END_S = {("us06", "icev"): 572.0, ("us06", "ev"): 527.0,
                     ("udds", "icev"): 1369.0, ("udds", "ev"): 1369.0}

# Paper tables VILcomparisonmazda ... uddscomparison_nissan, per controller:
# (travel time [s], avg headway [s], mean gap [m], max gap [m], net fuel [L] / energy [kWh])
PAPER = {
    ("microsim", "icev"): {"wie": (1441, 3.47, 28, 83, 2.556), "idm": (1425, 5.73, 59, 144, 2.174),
                           "mpc-u": (1440, 3.32, 37, 112, 2.241), "mpc-c": (1414, 2.75, 28, 74, 1.978)},
    ("microsim", "ev"): {"wie": (1429, 3.96, 27, 76, 4.090), "idm": (1429, 5.81, 62, 151, 3.730),
                         "mpc-u": (1420, 2.93, 31, 96, 3.766), "mpc-c": (1416, 2.82, 32, 82, 3.247)},
    ("us06", "icev"): {"wie": (560, 2.45, 23, 40, 1.006), "idm": (573, 6.23, 35, 93, 0.840),
                       "mpc-u": (560, 2.64, 26, 77, 0.746), "mpc-c": (566, 2.66, 23, 88, 0.684)},
    ("us06", "ev"): {"wie": (519, 2.14, 24, 42, 1.286), "idm": (519, 5.80, 38, 92, 1.230),
                     "mpc-u": (518, 2.76, 28, 78, 1.064), "mpc-c": (519, 2.58, 25, 82, 0.963)},
    ("udds", "icev"): {"wie": (1353, 3.39, 16, 46, 1.370), "idm": (1356, 5.94, 22, 99, 1.329),
                       "mpc-u": (1355, 2.85, 16, 83, 1.175), "mpc-c": (1356, 3.53, 20, 70, 1.048)},
    ("udds", "ev"): {"wie": (1353, 4.22, 16, 43, 1.855), "idm": (1355, 4.39, 22, 111, 1.639),
                     "mpc-u": (1354, 2.51, 15, 85, 1.389), "mpc-c": (1354, 3.15, 19, 79, 1.221)},
}
# The richest commanded lambda (OBD-II PID 0x44) per controller in the microsimulated ICEV (paper,
# sec. energy results: "0.90, 0.88, 0.88, and 0.70"; IDM, MPC-C, MPC-U, WIE).
PAPER_RICHEST_LAMBDA = {"wie": 0.70, "idm": 0.90, "mpc-u": 0.88, "mpc-c": 0.88}
LAMBDA_PID = 0x44


def cycle_pass_m(run: RunData, cycle: str, end_s: float) -> float | None:
    """Distance [m] the recorded PV drove from the cycle's start to cycle time ``end_s``.

    The PV's clock is placed by its first move (speed >= 0.1 m/s), which on the cycle (scaled by
    the default ``DriveCycleParams``) happens at a known cycle time. None without a PV speed or
    when the PV's record ends before ``end_s`` (a pass cut short is not scored)."""
    pv = pv_speed(run)
    if pv is None or not (pv.y >= MOVING_MPS).any():
        return None
    t_c, v_c = load_cycle(cycle)
    grid = np.arange(0.0, end_s, 0.1)
    first_move_s = grid[np.argmax(cycle_scale(DriveCycleParams(cycle=cycle)) * np.interp(grid, t_c, v_c) >= MOVING_MPS)]
    t0 = float(pv.t_s[np.argmax(pv.y >= MOVING_MPS)])
    t_end = t0 + end_s - first_move_s
    if t_end > pv.t_s[-1]:
        return None
    d = distance(pv)
    return float(d.at(t_end) - d.at(t0))


def paper_laps(run: RunData, scenario: str, vehicle: str) -> list[WindowMetrics] | None:
    """The run's laps as the paper's tables count them: track laps in the microsimulation, the one
    pass of the modified cycle on a drive cycle (None when the run does not cover that pass)."""
    end_s = PAPER_CYCLE_END_S.get((scenario, vehicle))
    if end_s is None:
        return metrics(run).laps
    lap_m = cycle_pass_m(run, scenario, end_s)
    return None if lap_m is None else metrics(run, lap_length_m=lap_m).laps


def paper_controller(controller: str) -> str:
    """The paper's name of a config controller ("w99" -> "wie", "mpc_u" -> "mpc-u")."""
    return PAPER_CONTROLLER_NAMES.get(controller, controller)


@dataclass(frozen=True)
class Score:
    """A run over the paper's scored laps (energy and travel time scaled to their count)."""

    travel_s: float
    headway_s: float | None
    mean_gap_m: float | None
    max_gap_m: float | None
    energy: float | None
    laps_scored: int
    laps_wanted: int


def score(scenario: str, vehicle: str, run_laps: Sequence[WindowMetrics]) -> Score | None:
    """A run's laps (`vilrt.analysis.report` metrics) over the paper's scored laps of `scenario`; None
    without a complete one."""
    first, last = SCORED_LAPS[scenario]
    laps = [lap for lap in run_laps[first - 1:last] if lap.complete]
    wanted = last - first + 1
    if not laps:
        return None
    scale = wanted / len(laps)
    energy_of = (lambda w: w.net_fuel_l) if vehicle == "icev" else (lambda w: w.net_energy_kwh)
    energies = [energy_of(w) for w in laps]
    n_head = sum(w.headway_samples for w in laps)
    headway = (sum(w.avg_headway_s * w.headway_samples for w in laps if w.avg_headway_s is not None) / n_head
               if n_head else None)
    gaps = [w for w in laps if w.mean_gap_m is not None]
    return Score(
        travel_s=scale * sum(w.travel_time_s for w in laps),
        headway_s=headway,
        mean_gap_m=sum(w.mean_gap_m for w in gaps) / len(gaps) if gaps else None,
        max_gap_m=max(w.max_gap_m for w in gaps) if gaps else None,
        energy=scale * sum(energies) if all(e is not None for e in energies) else None,
        laps_scored=len(laps), laps_wanted=wanted)


def mean_score(scores: Sequence[Score]) -> Score:
    """The mean of each metric over repetitions (seeds) of one cell; missing values are skipped."""
    def mean(name: str) -> float | None:
        values = [getattr(s, name) for s in scores if getattr(s, name) is not None]
        return sum(values) / len(values) if values else None

    return Score(mean("travel_s"), mean("headway_s"), mean("mean_gap_m"), mean("max_gap_m"), mean("energy"),
                 min(s.laps_scored for s in scores), scores[0].laps_wanted)


@dataclass(frozen=True)
class FuelSplit:
    """Mean fuel per lap [g], split like the paper's lap-3 traces (Fig. vilenergy): moving inside
    their window of track position (``paper_traces.WINDOW_M``), moving in the rest of the lap, and
    at standstill (v <= ``paper_traces.V_MOVING_MPS``; a position trace shows no standstill);
    and the richest commanded lambda the OBD logger read in those laps (None without samples)."""

    window_g: float
    rest_g: float
    standstill_g: float
    richest_lambda: float | None = None

    @property
    def lap_g(self) -> float:
        return self.window_g + self.rest_g + self.standstill_g


def fuel_split(run: RunData, laps: Sequence[WindowMetrics], lap_length_m: float, density_kgpl: float) -> FuelSplit | None:
    """The OBD fuel of a microsimulation run's complete ``laps``, split as :class:`FuelSplit`: each
    increment of the ``energy`` topic's fuel counts at the ego's estimated position and speed
    (``ego.state``) at its time. None without a complete lap or without the topics."""
    laps = [lap for lap in laps if lap.complete]
    if not laps or not (run.has("energy") and run.has("ego.state")):
        return None
    e, ego = run.topics["energy"], run.topics["ego.state"]
    t, fuel_g = e["t_s"][1:], np.diff(e["fuel_l"]) * density_kgpl * 1e3
    position = np.interp(t, ego["t_s"], ego["s_m"]) % lap_length_m
    moving = np.interp(t, ego["t_s"], ego["v_mps"]) > V_MOVING_MPS
    window = (position >= WINDOW_M[0]) & (position < WINDOW_M[1])
    in_laps = np.zeros(t.size, bool)
    for lap in laps:
        in_laps |= (t > lap.start_s) & (t <= lap.end_s)
    ok = in_laps & np.isfinite(fuel_g)
    n = len(laps)
    return FuelSplit(float(fuel_g[ok & moving & window].sum()) / n, float(fuel_g[ok & moving & ~window].sum()) / n,
                     float(fuel_g[ok & ~moving].sum()) / n, richest_lambda(run, laps))


def richest_lambda(run: RunData, laps: Sequence[WindowMetrics]) -> float | None:
    """The smallest commanded lambda (``obd.samples``, PID 0x44) inside ``laps``, or None if the
    recording has none there (fuel cut-off reports the largest value, so it never counts)."""
    if not run.has("obd.samples"):
        return None
    obd = run.topics["obd.samples"]
    t_s = obd["t_s"]
    in_laps = np.zeros(t_s.size, bool)
    for lap in laps:
        in_laps |= (t_s > lap.start_s) & (t_s <= lap.end_s)
    values = obd["value"][in_laps & (obd["pid"] == LAMBDA_PID) & np.isfinite(obd["value"])]
    return float(values.min()) if values.size else None


def pct(a: float | None, b: float | None) -> float | None:
    """100 (a / b - 1), or None when either is missing or b is 0."""
    return None if a is None or b is None or b == 0 else 100.0 * (a / b - 1.0)



def _cell(paper: float | None, vilrt: float | None, spec: str) -> str:
    """"paper / vilrt (vilrt - paper)" of one table cell."""
    diff = None if paper is None or vilrt is None else vilrt - paper
    diff_spec = spec if spec.startswith("+") else "+" + spec
    return f"{value_or_dash(paper, spec)} / {value_or_dash(vilrt, spec)} ({value_or_dash(diff, diff_spec)})"


Draws = Mapping[str, Mapping[object, Score]]
"""Repetitions of each controller's cell: controller -> {draw label (the run's seed) -> its score}."""


def target_misses(scenario: str, vehicle: str, scores: Mapping[str, Score | None]) -> dict[str, str]:
    """The issue-10 targets `scores` (one score per controller) miss: key -> message. Ranking
    MPC-C < MPC-U < WIE, savings against WIE within 5 pp, WIE energy within 15 %, headway of WIE /
    MPC-U / MPC-C within 25 %, travel time within 3 %, microsimulation mean gap within 30 %."""
    paper = PAPER[(scenario, vehicle)]
    wie = scores.get("wie")
    misses: dict[str, str] = {}
    for ctl in CONTROLLERS:
        if ctl not in scores:
            continue
        p, s = paper[ctl], scores[ctl]
        if s is None:
            misses[f"{ctl} scored"] = f"{ctl}: no scored lap"
            continue
        save_p = None if ctl == "wie" else pct(p[4], paper["wie"][4])
        save_v = pct(s.energy, wie.energy) if wie and ctl != "wie" else None
        diff = None if save_v is None or save_p is None else save_v - save_p
        if diff is not None and abs(diff) > 5.0:
            misses[f"{ctl} saving"] = f"{ctl} saving off by {diff:+.1f} pp"
        if ctl in ("wie", "mpc-u", "mpc-c") and s.headway_s is not None and abs(pct(s.headway_s, p[1])) > 25.0:
            misses[f"{ctl} headway"] = f"{ctl} headway {pct(s.headway_s, p[1]):+.0f} %"
        if abs(pct(s.travel_s, p[0])) > 3.0:
            misses[f"{ctl} travel"] = f"{ctl} travel time {pct(s.travel_s, p[0]):+.1f} %"
        if scenario == "microsim" and s.mean_gap_m is not None and abs(pct(s.mean_gap_m, p[2])) > 30.0:
            misses[f"{ctl} gap"] = f"{ctl} mean gap {pct(s.mean_gap_m, p[2]):+.0f} %"
    if wie and wie.energy is not None and abs(pct(wie.energy, paper["wie"][4])) > 15.0:
        misses["wie energy"] = f"WIE energy {pct(wie.energy, paper['wie'][4]):+.1f} %"
    e = {c: scores[c].energy for c in ("wie", "mpc-u", "mpc-c") if scores.get(c) and scores[c].energy is not None}
    if len(e) == 3 and not e["mpc-c"] < e["mpc-u"] < e["wie"]:
        misses["ranking"] = "ranking MPC-C < MPC-U < WIE broken"
    return misses


def paired_draws(draws: Draws) -> list[object]:
    """The draw labels every controller of `draws` with any has, in the first one's order: a draw
    is one seed of the ring for all four, so its savings compare like with like."""
    labels = [list(d) for d in draws.values() if d]
    return [label for label in labels[0] if all(label in other for other in labels[1:])] if labels else []


def table(scenario: str, vehicle: str, draws: Draws) -> str:
    """The paper's table of one (scenario, vehicle) in its layout, every cell paper / vilrt
    (difference), then the issue-10 target verdicts (`target_misses`).

    Each controller's row is the mean (`mean_score`) of its draws (repetitions with other seeds of
    the ring's drivers; one draw: that run). With more than one paired draw the heading names them,
    each verdict says in how many draws the target is missed, a target met on the mean but missed
    in some draw is listed as such, and a table of the draws' savings, travel times and headways
    follows: the paper drove each cell once, so a fair comparison is with the spread."""
    paper = PAPER[(scenario, vehicle)]
    labels = paired_draws(draws)
    scores = {ctl: mean_score([d[label] for label in labels]) if d else None for ctl, d in draws.items()}
    energy = "net fuel [L]" if vehicle == "icev" else "net energy [kWh]"
    heading = f"### {scenario} {vehicle}" + (f", mean of {len(labels)} draws (seeds {', '.join(map(str, labels))})"
                                            if len(labels) > 1 else "")
    rows = [heading, "", "each cell: paper / vilrt (difference)", "",
            f"| controller | travel time [s] | avg headway [s] | mean gap [m] | max gap [m] | {energy} | % vs WIE | laps |",
            "|---|---|---|---|---|---|---|---|"]
    wie = scores.get("wie")
    first, last = SCORED_LAPS[scenario]
    for ctl in CONTROLLERS:
        if ctl not in scores:
            continue
        p, s = paper[ctl], scores[ctl]
        save_p = None if ctl == "wie" else pct(p[4], paper["wie"][4])
        save_v = pct(s.energy, wie.energy) if s and wie and ctl != "wie" else None
        rows.append(
            f"| {ctl} | {_cell(p[0], s and s.travel_s, '.0f')} | {_cell(p[1], s and s.headway_s, '.2f')} | "
            f"{_cell(p[2], s and s.mean_gap_m, '.0f')} | {_cell(p[3], s and s.max_gap_m, '.0f')} | "
            f"{_cell(p[4], s and s.energy, '.3f')} | {_cell(save_p, save_v, '+.1f')} | "
            f"{s.laps_scored if s else 0}/{last - first + 1} |")
    misses = target_misses(scenario, vehicle, scores)
    if len(labels) <= 1:
        rows += ["", "targets: " + ("all met" if not misses else "; ".join(misses.values())), ""]
        return "\n".join(rows)
    per_draw = [target_misses(scenario, vehicle, {ctl: d.get(label) for ctl, d in draws.items()}) for label in labels]

    verdicts = []
    for key in dict.fromkeys([*misses, *(k for m in per_draw for k in m)]):
        missed = [(label, m[key]) for label, m in zip(labels, per_draw) if key in m]
        count = "in every draw" if len(missed) == len(labels) else f"in {len(missed)} of {len(labels)} draws"
        if key in misses:
            seeds = "" if len(missed) == len(labels) else ": " + (", ".join(f"seed {s}" for s, _ in missed) or "none")
            verdicts.append(f"{misses[key]} (missed {count}{seeds})")
        else:
            verdicts.append(f"met on the mean, missed {count} (" + ", ".join(f"seed {s}: {m}" for s, m in missed) + ")")
    rows += ["", "targets (on the mean): " + ("all met" if not verdicts else "; ".join(verdicts)), "",
             draws_table(scenario, vehicle, draws, labels)]
    return "\n".join(rows)


def draws_table(scenario: str, vehicle: str, draws: Draws, labels: Sequence[object]) -> str:
    """Each paired draw's saving against its own WIE, travel time and average headway, per controller."""
    paper = PAPER[(scenario, vehicle)]
    cols = " | ".join(f"seed {label}" for label in labels)
    rows = ["per draw: % vs WIE, travel time [s], avg headway [s] (paper first)", "",
            f"| controller | paper | {cols} |", "|---|---|" + "---|" * len(labels)]
    for ctl in CONTROLLERS:
        d = draws.get(ctl)
        if not d:
            continue
        save_p = None if ctl == "wie" else pct(paper[ctl][4], paper["wie"][4])
        cells = []
        for label in labels:
            s, w = d[label], draws.get("wie", {}).get(label)
            save = pct(s.energy, w.energy) if w and ctl != "wie" else None
            cells.append(f"{value_or_dash(save, '+.1f')}, {s.travel_s:.0f}, {value_or_dash(s.headway_s, '.2f')}")
        rows.append(f"| {ctl} | {value_or_dash(save_p, '+.1f')}, {paper[ctl][0]:.0f}, {paper[ctl][1]:.2f} | "
                    + " | ".join(cells) + " |")
    return "\n".join(rows + [""])
