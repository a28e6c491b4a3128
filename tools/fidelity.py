"""Reproduce the paper's result tables on the bench: controllers x scenarios x vehicles.

    tools/fidelity.py                          # the whole matrix (24 runs, ~35 min on 2 cores)
    tools/fidelity.py --only us06:icev:wie,mpc-c --jobs 2
    tools/fidelity.py --only us06 --out runs/fidelity --rescore   # re-score finished runs
    tools/fidelity.py --only us06:icev:wie --root /path/to/other/checkout   # e.g. before / after

Each cell is a lock-step run ``vilrt start --fast --no-dashboard --scenario S --controller C
--vehicle V --duration D`` in its own ``--namespace`` (``fid-<out dir name>-<cell>``, so two
``--out`` trees can run at once) and ``--run-dir`` (``--jobs N`` at a time),
scored with ``vilrt.analysis.report``: the microsimulation over laps 2-6 (the paper discards lap 1), the
drive cycles over laps 1-3. Where a run completed fewer laps, energy and travel time are scaled
to the paper's lap count (headway and gaps are averages over the laps it did complete).
Prints, per (scenario, vehicle), the paper | vilrt | difference table and the issue-10 targets:
ranking MPC-C < MPC-U < WIE, savings against WIE within 5 pp, WIE energy within 15 %, headway of
WIE / MPC-U / MPC-C within 25 %, travel time within 3 %, microsimulation mean gap within 30 %.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vilrt.analysis.report import load_run, metrics  # noqa: E402

SCENARIOS = ("microsim", "us06", "udds")
VEHICLES = ("icev", "ev")
CONTROLLERS = ("wie", "idm", "mpc-u", "mpc-c")
DURATION_S = {"microsim": 1800.0, "us06": 950.0, "udds": 1500.0}   # simulated seconds
SCORED_LAPS = {"microsim": (2, 6), "us06": (1, 3), "udds": (1, 3)}  # first, last (1-based)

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


@dataclass(frozen=True)
class Cell:
    scenario: str
    vehicle: str
    controller: str

    @property
    def name(self) -> str:
        return f"{self.scenario}-{self.vehicle}-{self.controller}"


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


def parse_only(spec: str | None) -> list[Cell]:
    """``--only``: comma-separated ``scenario[:vehicle[:controller]]`` items; a bare controller
    after a full item adds that controller to the same scenario and vehicle."""
    if not spec:
        return [Cell(s, v, c) for s in SCENARIOS for v in VEHICLES for c in CONTROLLERS]
    cells: list[Cell] = []
    last: tuple[str, str] | None = None
    for item in spec.split(","):
        parts = item.strip().lower().split(":")
        if len(parts) == 1 and parts[0] in CONTROLLERS and last is not None:
            parts = [*last, parts[0]]
        scen, veh, ctl = (parts + [None, None])[:3]
        if scen not in SCENARIOS or veh not in (None, *VEHICLES) or ctl not in (None, *CONTROLLERS):
            raise SystemExit(f"--only: bad item {item!r} (scenario[:vehicle[:controller]], e.g. us06:icev:wie)")
        for v in (veh,) if veh else VEHICLES:
            last = (scen, v)
            cells += [Cell(scen, v, c) for c in ((ctl,) if ctl else CONTROLLERS)]
    return list(dict.fromkeys(cells))


def run_cell(cell: Cell, out: Path, duration_s: float | None, root: Path) -> Path | None:
    """One lock-step run of the vilrt checkout ``root``; returns its recording (None if none)."""
    run_dir = out / cell.name
    run_dir.mkdir(parents=True, exist_ok=True)
    cmd = [str(root / ".venv" / "bin" / "vilrt"), "start", "--fast", "--no-dashboard",
           "--scenario", cell.scenario, "--controller", cell.controller, "--vehicle", cell.vehicle,
           "--duration", str(duration_s or DURATION_S[cell.scenario]),
           "--namespace", f"fid-{out.name}-{cell.name}", "--run-dir", str(run_dir)]
    with open(run_dir / "fidelity.log", "w") as log:
        rc = subprocess.run(cmd, cwd=root, stdout=log, stderr=subprocess.STDOUT).returncode
    rec = latest_recording(run_dir)
    print(f"{cell.name}: exit {rc}, {rec or 'no recording'}", flush=True)
    return rec


def latest_recording(run_dir: Path) -> Path | None:
    found = sorted(run_dir.glob("*/recording.mcap"))
    return found[-1] if found else None


def score(cell: Cell, recording: Path) -> Score | None:
    m = metrics(load_run(recording))
    first, last = SCORED_LAPS[cell.scenario]
    laps = [lap for lap in m.laps[first - 1:last] if lap.complete]
    wanted = last - first + 1
    if not laps:
        return None
    scale = wanted / len(laps)
    energy_of = (lambda w: w.net_fuel_l) if cell.vehicle == "icev" else (lambda w: w.net_energy_kwh)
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


def _pct(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else 100.0 * (a / b - 1.0)


def _f(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def table(scenario: str, vehicle: str, scores: dict[str, Score | None]) -> str:
    """Paper | vilrt | difference rows of one (scenario, vehicle) and its target verdicts."""
    paper = PAPER[(scenario, vehicle)]
    unit = "L" if vehicle == "icev" else "kWh"
    rows = [f"### {scenario} {vehicle}", "",
            f"| controller | energy [{unit}] paper / vilrt | save vs WIE % paper / vilrt / diff pp | "
            "headway [s] paper / vilrt | travel [s] paper / vilrt | mean gap [m] paper / vilrt | max gap [m] paper / vilrt | laps |",
            "|---|---|---|---|---|---|---|---|"]
    wie = scores.get("wie")
    verdicts: list[str] = []
    for ctl in CONTROLLERS:
        if ctl not in scores:
            continue
        p, s = paper[ctl], scores[ctl]
        save_p = _pct(p[4], paper["wie"][4])
        save_v = _pct(s.energy, wie.energy) if s and wie else None
        diff = None if save_v is None or ctl == "wie" else save_v - save_p
        rows.append(
            f"| {ctl} | {p[4]:.3f} / {_f(s and s.energy, '.3f')} | "
            f"{save_p:+.1f} / {_f(save_v, '+.1f')} / {_f(diff, '+.1f')} | {p[1]:.2f} / {_f(s and s.headway_s, '.2f')} | "
            f"{p[0]} / {_f(s and s.travel_s, '.0f')} | {p[2]} / {_f(s and s.mean_gap_m, '.0f')} | "
            f"{p[3]} / {_f(s and s.max_gap_m, '.0f')} | {s.laps_scored if s else 0}/{SCORED_LAPS[scenario][1] - SCORED_LAPS[scenario][0] + 1} |")
        if s is None:
            verdicts.append(f"{ctl}: no scored lap")
            continue
        if diff is not None and abs(diff) > 5.0:
            verdicts.append(f"{ctl} saving off by {diff:+.1f} pp")
        if ctl in ("wie", "mpc-u", "mpc-c") and s.headway_s is not None and abs(_pct(s.headway_s, p[1])) > 25.0:
            verdicts.append(f"{ctl} headway {_pct(s.headway_s, p[1]):+.0f} %")
        if abs(_pct(s.travel_s, p[0])) > 3.0:
            verdicts.append(f"{ctl} travel time {_pct(s.travel_s, p[0]):+.1f} %")
        if scenario == "microsim" and s.mean_gap_m is not None and abs(_pct(s.mean_gap_m, p[2])) > 30.0:
            verdicts.append(f"{ctl} mean gap {_pct(s.mean_gap_m, p[2]):+.0f} %")
    if wie and wie.energy is not None and abs(_pct(wie.energy, paper["wie"][4])) > 15.0:
        verdicts.append(f"WIE energy {_pct(wie.energy, paper['wie'][4]):+.1f} %")
    e = {c: scores[c].energy for c in ("wie", "mpc-u", "mpc-c") if scores.get(c) and scores[c].energy is not None}
    if len(e) == 3 and not e["mpc-c"] < e["mpc-u"] < e["wie"]:
        verdicts.append("ranking MPC-C < MPC-U < WIE broken")
    rows += ["", "targets: " + ("all met" if not verdicts else "; ".join(verdicts)), ""]
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="cells: scenario[:vehicle[:controller]],... (default: all 24)")
    ap.add_argument("--jobs", type=int, default=1, help="runs in parallel")
    ap.add_argument("--out", default="runs/fidelity", help="one run directory per cell under here")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default per scenario)")
    ap.add_argument("--root", default=str(ROOT), help="vilrt checkout to run (its .venv and etc/)")
    ap.add_argument("--rescore", action="store_true", help="score the recordings already under --out, run nothing")
    args = ap.parse_args(argv)
    cells = parse_only(args.only)
    out = Path(args.out).resolve()
    if args.rescore:
        recs = {c: latest_recording(out / c.name) for c in cells}
    else:
        with ThreadPoolExecutor(max(1, args.jobs)) as pool:
            recs = dict(zip(cells, pool.map(lambda c: run_cell(c, out, args.duration, Path(args.root)), cells)))
    groups: dict[tuple[str, str], dict[str, Score | None]] = {}
    for cell, rec in recs.items():
        groups.setdefault((cell.scenario, cell.vehicle), {})[cell.controller] = (
            score(cell, rec) if rec is not None else None)
    for (scenario, vehicle), scores in groups.items():
        print(table(scenario, vehicle, scores))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
