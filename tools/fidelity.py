"""Reproduce the paper's result tables on the bench: controllers x scenarios x vehicles.

    tools/fidelity.py                          # the whole matrix (24 runs, ~35 min on 2 cores)
    tools/fidelity.py --only us06:icev:wie,mpc-c --jobs 2
    tools/fidelity.py --only us06 --out runs/fidelity --rescore   # re-score finished runs
    tools/fidelity.py --only us06:icev:wie --root /path/to/other/checkout   # e.g. before / after

Each cell is a lock-step run ``vilrt start --fast --no-dashboard --scenario S --controller C
--vehicle V --duration D`` in its own ``--namespace`` (``fid-<out dir name>-<cell>``, so two
``--out`` trees can run at once) and ``--run-dir`` (``--jobs N`` at a time),
scored with ``vilrt.analysis.report`` and ``vilrt.campaign.paper`` (the paper's scored laps and tables).
Prints, per (scenario, vehicle), the paper | vilrt | difference table and the issue-10 targets.
``vilrt campaign etc/campaigns/paper.toml`` runs the same matrix with resume, retries and Ray.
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

from vilrt.analysis.report import load_run  # noqa: E402
from vilrt.campaign import paper  # noqa: E402
from vilrt.campaign.paper import CONTROLLERS, PAPER, SCENARIOS, VEHICLES, Score, table  # noqa: E402,F401

DURATION_S = {"microsim": 1800.0, "us06": 650.0, "udds": 1450.0}   # simulated seconds (a drive cycle: its pass)


@dataclass(frozen=True)
class Cell:
    scenario: str
    vehicle: str
    controller: str

    @property
    def name(self) -> str:
        return f"{self.scenario}-{self.vehicle}-{self.controller}"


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
    """A cell's recording over the paper's scored laps (None when it has none)."""
    laps = paper.paper_laps(load_run(recording), cell.scenario, cell.vehicle)
    return None if laps is None else paper.score(cell.scenario, cell.vehicle, laps)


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
