"""Reproduce the paper's result tables on the bench: controllers x scenarios x vehicles.

    tools/fidelity.py                          # the whole matrix (24 fused runs, ~20 min on 2 cores with --jobs 2)
    tools/fidelity.py --only us06:icev:wie,mpc-c --jobs 2
    tools/fidelity.py --only us06 --out runs/fidelity --rescore   # re-score finished runs
    tools/fidelity.py --jobs 2 --compare docs/fidelity.md         # and hold every row to the doc's tables
    tools/fidelity.py --only us06:icev:wie --root /path/to/other/checkout --separate  # e.g. before / after
    tools/fidelity.py --only microsim --set sim_server.sumo.seed=7 --out runs/seed7  # other ring drivers
    tools/fidelity.py --only microsim --seeds 42,1,2 --jobs 2     # the ring as the mean of three draws

Each cell is a lock-step run ``vilrt start --fast --fused --no-dashboard --scenario S --controller C
--vehicle V --duration D`` (``--separate``: without ``--fused``, for a checkout older than fused
lock-step; the topics are the same either way) in its own ``--namespace`` (``fid-<out dir name>-<cell>``, so two
``--out`` trees can run at once) and ``--run-dir`` (``--jobs N`` at a time),
scored with ``vilrt.analysis.report`` and ``vilrt.campaign.paper`` (the paper's scored laps and tables) as
soon as its run ends, beside the runs still going.
Prints, per (scenario, vehicle), the paper | vilrt | difference table and the issue-10 targets
(on stdout; a line per finished cell with the time to go on stderr, and a failed run's log).
``--seeds A,B,...`` runs each microsimulated cell once per seed of the ring's drivers
(``sim_server.sumo.seed``, run directory ``<cell>-s<seed>``) and scores its mean, the verdicts with
the number of draws that miss each target and a table of the draws: one ring run moves the EV
savings by up to 8 pp (docs/fidelity.md, stop 33), more than the 5 pp target. The drive cycles
have no random traffic and run once.
``vilrt campaign etc/campaigns/paper.toml`` runs the same matrix with resume, retries and Ray.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import threading
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vilrt.analysis.report import load_run  # noqa: E402
from vilrt.analysis.report.load import lap_length_from_config  # noqa: E402
from vilrt.campaign import paper  # noqa: E402
from vilrt.campaign.paper import (CONTROLLERS, PAPER, PAPER_RICHEST_LAMBDA, SCENARIOS, SCORED_LAPS,  # noqa: E402,F401
                                  VEHICLES, FuelSplit, Score, table)
from vilrt.energy.energy_config import EnergyConfig  # noqa: E402
from vilrt.formatting import doc_summary, value_or_dash  # noqa: E402
from vilrt.plant.paper_traces import WINDOW_M, measured_window_fuel_g  # noqa: E402

PAPER_CAMPAIGN = ROOT / "etc" / "campaigns" / "paper.toml"
RING_SEED_KEY = "sim_server.sumo.seed"  # draws the ring's drivers (desired speed, W99's X), as VISSIM's seed
SEEDED_SCENARIOS = ("microsim",)        # the scenarios with random traffic; a drive cycle has none


def duration_cap_s() -> float:
    """The paper campaign's cap on a run (etc/campaigns/paper.toml `duration_s`): each run ends by
    itself at its scenario's end (a drive cycle after its pass, the ring after its laps); the cap
    only stops one that never gets there. (Until stop 33 the ring was capped at 1800 s, so a slow
    cell completed 4 of its 5 scored laps and was scaled.)"""
    with open(PAPER_CAMPAIGN, "rb") as f:
        return float(tomllib.load(f)["campaign"]["duration_s"])


@dataclass(frozen=True)
class Cell:
    scenario: str
    vehicle: str
    controller: str
    seed: int | None = None  # the ring's seed (`RING_SEED_KEY`); None: the configured one

    @property
    def name(self) -> str:
        return f"{self.scenario}-{self.vehicle}-{self.controller}" + ("" if self.seed is None else f"-s{self.seed}")

    @property
    def overrides(self) -> tuple[str, ...]:
        return () if self.seed is None else (f"{RING_SEED_KEY}={self.seed}",)


def with_seeds(cells: list[Cell], seeds: tuple[int, ...]) -> list[Cell]:
    """Each seeded-scenario cell once per seed (``--seeds``); the other cells once."""
    if not seeds:
        return cells
    return [Cell(c.scenario, c.vehicle, c.controller, seed) if c.scenario in SEEDED_SCENARIOS else c
            for c in cells for seed in (seeds if c.scenario in SEEDED_SCENARIOS else (None,))]


def parse_seeds(spec: str) -> tuple[int, ...]:
    """``--seeds``: distinct integers, comma-separated."""
    try:
        seeds = tuple(int(item) for item in spec.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {spec!r}") from None
    if len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"seeds repeat: {spec!r}")
    return seeds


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


def run_cell(cell: Cell, out: Path, duration_s: float | None, root: Path, fused: bool = True,
             overrides: tuple[str, ...] = ()) -> Path | None:
    """One lock-step run of the vilrt checkout ``root`` (``overrides``: ``--set`` KEY=VALUE each, then
    the cell's seed); returns its recording (None if none)."""
    run_dir = out / cell.name
    run_dir.mkdir(parents=True, exist_ok=True)
    cmd = [str(root / ".venv" / "bin" / "vilrt"), "start", "--fast", *(["--fused"] if fused else []), "--no-dashboard",
           "--scenario", cell.scenario, "--controller", cell.controller, "--vehicle", cell.vehicle,
           "--duration", str(duration_s or duration_cap_s()),
           "--namespace", f"fid-{out.name}-{cell.name}", "--run-dir", str(run_dir),
           *(arg for override in (*overrides, *cell.overrides) for arg in ("--set", override))]
    with open(run_dir / "fidelity.log", "w") as log:
        rc = subprocess.run(cmd, cwd=root, stdout=log, stderr=subprocess.STDOUT).returncode
    rec = latest_recording(run_dir)
    if rc != 0 or rec is None:
        print(f"{cell.name}: exit {rc}, {rec or 'no recording'} (log: {run_dir / 'fidelity.log'})", flush=True)
    return rec


def latest_recording(run_dir: Path) -> Path | None:
    found = sorted(run_dir.glob("*/recording.mcap"))
    return found[-1] if found else None


def score(cell: Cell, recording: Path) -> tuple[Score | None, FuelSplit | None]:
    """A cell's recording over the paper's scored laps (None when it has none), and, for the
    microsimulated ICEV, its fuel per lap split like the paper's lap-3 traces."""
    run = load_run(recording)
    laps = paper.paper_laps(run, cell.scenario, cell.vehicle)
    if laps is None:
        return None, None
    first, last = SCORED_LAPS[cell.scenario]
    lap_m = lap_length_from_config(run.config)  # the track the run drove, as its laps were cut
    split = (paper.fuel_split(run, laps[first - 1:last], lap_m, EnergyConfig().fuel.fuel_density_kgpl)
             if (cell.scenario, cell.vehicle) == ("microsim", "icev") and lap_m else None)
    return paper.score(cell.scenario, cell.vehicle, laps), split


def split_table(splits: dict[str, FuelSplit | None], seed: int | None = None) -> str:
    """Where each controller's fuel goes per lap: the paper's lap-3 traces cover only a window of
    the lap (moving fuel there), the rest of its table's per-lap fuel is outside them (``seed``:
    the draw the splits are of, named in the heading)."""
    density = EnergyConfig().fuel.fuel_density_kgpl
    first, last = SCORED_LAPS["microsim"]
    laps = last - first + 1
    w0, w1 = WINDOW_M
    rows = [f"fuel per lap [g], paper / vilrt: moving in the traced window {w0:.0f}-{w1:.0f} m (paper: its lap 3, "
            "Fig. vilenergy); the rest of the lap (paper: its table's per-lap fuel less the window; vilrt: moving + "
            "standstill); the whole lap; the richest commanded lambda (paper: sec. energy results)"
            + ("" if seed is None else f"; the draw with seed {seed}"), "",
            "| controller | window | rest | lap | rest share of lap | richest lambda |", "|---|---|---|---|---|---|"]
    for ctl, sp in splits.items():
        lap_p = PAPER[("microsim", "icev")][ctl][4] * density * 1e3 / laps
        window_p = measured_window_fuel_g(ctl.upper().replace("-", "_"))
        lambda_p = PAPER_RICHEST_LAMBDA[ctl]
        if sp is None:
            rows.append(f"| {ctl} | {window_p:.0f} / - | {lap_p - window_p:.0f} / - | {lap_p:.0f} / - | - | "
                        f"{lambda_p:.2f} / - |")
            continue
        rest = sp.rest_g + sp.standstill_g
        rows.append(f"| {ctl} | {window_p:.0f} / {sp.window_g:.0f} | {lap_p - window_p:.0f} / {rest:.0f} "
                    f"({sp.standstill_g:.0f} at standstill) | {lap_p:.0f} / {sp.lap_g:.0f} | "
                    f"{100 * (1 - window_p / lap_p):.0f} / {100 * rest / sp.lap_g:.0f} % | "
                    f"{lambda_p:.2f} / {value_or_dash(sp.richest_lambda, '.2f')} |")
    return "\n".join(rows + [""])


def table_rows(text: str) -> dict[tuple[str, str], str]:
    """The rows of every paper | vilrt table in `text` (this tool's output, or docs/fidelity.md),
    keyed by (heading, controller or "targets"), the heading "scenario vehicle" with its draws if
    more than one (a mean of seeds compares only with a mean of the same seeds); of a table that
    appears more than once (the doc keeps older stops' tables below the current ones), the first."""
    rows: dict[tuple[str, str], str] = {}
    group = None
    for line in text.splitlines():
        heading = re.match(r"#{2,4} ((?:microsim|us06|udds) (?:icev|ev)\b.*)$", line)
        if heading:
            group = heading[1].strip()
        elif group and line.startswith("| ") and line.split("|")[1].strip() in CONTROLLERS:
            rows.setdefault((group, line.split("|")[1].strip()), line.strip())
        elif group and line.startswith("targets"):
            rows.setdefault((group, "targets"), line.strip())
            group = None  # what follows a table's targets (the fuel split) is not the table
    return rows


def comparable_rows(printed: str) -> dict[tuple[str, str], str]:
    """The rows of `printed` that a doc's tables can hold: the targets line only of a table with
    every controller (a subset's verdicts, e.g. the WIE energy alone, differ from the whole's)."""
    rows = table_rows(printed)
    controllers = {group: {ctl for g, ctl in rows if g == group} for group, _ in rows}
    return {key: row for key, row in rows.items()
            if key[1] != "targets" or controllers[key[0]] >= {*CONTROLLERS, "targets"}}


def compare(printed: str, doc: Path) -> list[str]:
    """How the tables just printed differ from the current tables of `doc`: one line per
    comparable row (`comparable_rows`) that differs or that the doc lacks (empty: all the same)."""
    current = table_rows(doc.read_text())
    out = []
    for key, row in comparable_rows(printed).items():
        if key not in current:
            out.append(f"{key[0]} {key[1]}: not in {doc}")
        elif current[key] != row:
            out.append(f"{key[0]} {key[1]}:\n  doc: {current[key]}\n  now: {row}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--only", help="cells: scenario[:vehicle[:controller]],... (default: all 24)")
    ap.add_argument("--jobs", type=int, default=1, help="runs in parallel (each scored as soon as it ends)")
    ap.add_argument("--out", default="runs/fidelity", help="one run directory per cell under here")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds at most (default: the paper campaign's cap; a run ends at its scenario's end)")
    ap.add_argument("--root", default=str(ROOT), help="vilrt checkout to run (its .venv and etc/)")
    ap.add_argument("--separate", action="store_true", help="run each cell's processes separately (not --fused)")
    ap.add_argument("--rescore", action="store_true", help="score the recordings already under --out, run nothing")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for every cell (vilrt start --set), e.g. sim_server.sumo.seed=7; repeatable")
    ap.add_argument("--seeds", type=parse_seeds, default=(), metavar="A,B,...",
                    help=f"run each microsimulated cell once per seed ({RING_SEED_KEY}) and score the mean of the "
                         "draws, with the spread (default: one run, the configured seed)")
    ap.add_argument("--compare", type=Path, metavar="DOC",
                    help="then compare every row with DOC's current tables (docs/fidelity.md); exit 1 if one differs")
    args = ap.parse_args(argv)
    if args.compare is not None and not args.compare.is_file():
        ap.error(f"--compare: no such file: {args.compare}")
    cells = with_seeds(parse_only(args.only), args.seeds)
    if any(override.split("=")[0].strip() == RING_SEED_KEY for override in args.set) and args.seeds:
        ap.error(f"--seeds and --set {RING_SEED_KEY}=... are alternatives")
    out = Path(args.out).resolve()

    t0, done, lock = time.monotonic(), 0, threading.Lock()

    def scored(cell: Cell) -> tuple[Score | None, FuelSplit | None]:
        """Run the cell (unless re-scoring) and score it: a cell is scored as soon as its run ends,
        beside the runs still going, not all of them after the last. Prints a progress line."""
        nonlocal done
        started = time.monotonic()
        rec = (latest_recording(out / cell.name) if args.rescore
               else run_cell(cell, out, args.duration, Path(args.root), not args.separate, tuple(args.set)))
        result = score(cell, rec) if rec is not None else (None, None)
        with lock:
            done += 1
            elapsed = time.monotonic() - t0
            eta = elapsed / done * (len(cells) - done)
            state = "scored" if result[0] else "no recording" if rec is None else "NOT scored (no complete scored lap)"
            print(f"[{done}/{len(cells)}] {cell.name}: {state} "
                  f"({time.monotonic() - started:.0f} s; {elapsed / 60:.1f} min so far, ~{eta / 60:.0f} min to go)",
                  file=sys.stderr, flush=True)
        return result

    with ThreadPoolExecutor(max(1, args.jobs)) as pool:
        scores = dict(zip(cells, pool.map(scored, cells)))
    draws: dict[tuple[str, str], dict[str, dict]] = {}
    split_seed = args.seeds[0] if args.seeds else None  # the fuel split is of one draw: the first seed's
    splits: dict[str, FuelSplit | None] = {}
    for cell, (cell_score, split) in scores.items():
        draw = draws.setdefault((cell.scenario, cell.vehicle), {}).setdefault(cell.controller, {})
        if cell_score is not None:
            draw[cell.seed] = cell_score
        if (cell.scenario, cell.vehicle) == ("microsim", "icev") and cell.seed == split_seed:
            splits[cell.controller] = split
    printed = []
    for (scenario, vehicle), group in draws.items():
        printed.append(table(scenario, vehicle, group))
        if (scenario, vehicle) == ("microsim", "icev"):
            printed.append(split_table(splits, split_seed))
    text = "\n".join(printed)
    print(text)
    if args.compare is None:
        return 0
    rows, differences = len(comparable_rows(text)), compare(text, args.compare)
    skipped = len(table_rows(text)) - rows
    print(f"compared with {args.compare}: {rows - len(differences)} of {rows} rows the same"
          + (f" ({skipped} targets line(s) of partial tables not compared)" if skipped else ""), flush=True)
    for line in differences:
        print(line)
    return 1 if differences else 0


if __name__ == "__main__":
    raise SystemExit(main())
