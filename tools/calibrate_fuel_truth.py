"""Calibrate the ICEV plant's fuel truth on the paper's lap-3 traces (issue 10, items 1-2), and
check the EV plant's battery power against the paper's lap-1 traces (item 4).

    tools/calibrate_fuel_truth.py            # search, print the fit table and the parameters
    tools/calibrate_fuel_truth.py --check    # only the table of etc/vehicles/icev.toml
    tools/calibrate_fuel_truth.py --ev       # EV battery power of etc/vehicles/ev.toml vs the traces

Drives the plant along the paper's measured speed trace of each controller
(``vilrt.plant.paper_traces``) and minimises, over a few efficiency-map and loss parameters,

    J = sum_c ((F_plant - F_meas) / F_meas)^2 + RMSE_W * sum_c (rmse_c / 1 g/s)^2

(F = fuel over the moving part of the lap, rmse = binned fuel-rate RMSE) by a coordinate search
over the grids below. The paper's result tables are never used: they are the validation.
Put the printed values into the EngineMapParams / IcevParams defaults, then run
``tools/write_default_toml.py`` (etc/vehicles/icev.toml) and ``tools/calibrate_pedals.py --vehicle icev``
(friction and pumping also brake the car).
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from vilrt.config import load_etc
from vilrt.formatting import doc_summary
from vilrt.plant.paper_traces import DT_S, EV_CYCLES, EvPowerFit, ev_power_fit, fit_all, savings_pct, WINDOW_M
from vilrt.plant.vehicle import EvConfig, IcevConfig
from vilrt.sim.drive_cycle import PAPER_PV_START_BEFORE_UTURN_M, modified_cycle
from vilrt.sim.params import DriveCycleParams
from vilrt.track import Track, TrackParams

RMSE_W = 0.05
GRID = {   # (sub-table or "", key): candidate values
    ("engine", "fmep_scale"): (0.6, 0.7, 0.8, 0.9, 1.0, 1.1),
    ("engine", "eta_ig_max"): (0.34, 0.36, 0.38, 0.40, 0.42),
    ("engine", "knock_loss_per_bar"): (0.0, 0.012, 0.025, 0.04),
    ("", "pumping_torque_nm"): (10.0, 15.0, 20.0, 25.0),
    ("", "accessory_power_w"): (400.0, 600.0, 800.0, 1000.0),
}
# Not searched: enrichment (enrich_power_fraction, lambda_min). The traces' U-turn exits ask for
# more than full load (the digitised speed rises at up to 6.8 m/s^2), so the fit would trade
# enrichment against that artefact; the paper's richest lambda (0.70 WIE, 0.88 MPC) sets it.


def with_value(cfg: IcevConfig, sub: str, key: str, value: float) -> IcevConfig:
    pt = cfg.powertrain
    if sub:
        pt = dataclasses.replace(pt, **{sub: dataclasses.replace(getattr(pt, sub), **{key: value})})
    else:
        pt = dataclasses.replace(pt, **{key: value})
    return dataclasses.replace(cfg, powertrain=pt)


def cost(cfg: IcevConfig) -> float:
    return sum(((f.fuel_plant_g - f.fuel_measured_g) / f.fuel_measured_g) ** 2 + RMSE_W * f.rmse_gps ** 2
               for f in fit_all(cfg))


def search(cfg: IcevConfig, passes: int) -> IcevConfig:
    best = cost(cfg)
    for _ in range(passes):
        improved = False
        for (sub, key), values in GRID.items():
            for value in values:
                trial = with_value(cfg, sub, key, value)
                c = cost(trial)
                if c < best - 1e-9:
                    best, cfg, improved = c, trial, True
            print(f"  {sub + '.' if sub else ''}{key} -> J = {best:.4f}", flush=True)
        if not improved:
            break
    return cfg


def table(cfg: IcevConfig) -> str:
    fits = fit_all(cfg)
    save = savings_pct(fits)
    rows = ["| controller | fuel paper [g] | fuel plant [g] | error | vs WIE paper | vs WIE plant | rate RMSE [g/s] |",
            "|---|---|---|---|---|---|---|"]
    for f in fits:
        m, p = save[f.controller]
        rows.append(f"| {f.controller} | {f.fuel_measured_g:.1f} | {f.fuel_plant_g:.1f} | "
                    f"{100 * (f.fuel_plant_g / f.fuel_measured_g - 1):+.1f} % | {m:+.1f} % | {p:+.1f} % | {f.rmse_gps:.2f} |")
    return "\n".join(rows)


def pv_speed_trace(cycle: str) -> tuple[np.ndarray, np.ndarray]:
    """(t, v) of the PV's modified ``cycle`` from the paper's start, on a DT_S grid, until it has
    driven past the traces' window (the ego lap 1 the EV traces cover)."""
    track = Track.from_params(TrackParams())
    t, s, v, _ = modified_cycle(DriveCycleParams(cycle=cycle.lower()), track,
                                track.uturns[0][0] - PAPER_PV_START_BEFORE_UTURN_M)
    t_end = float(t[np.searchsorted(s - s[0], WINDOW_M[1] + 100.0)])
    grid = np.arange(0.0, t_end, DT_S)
    return grid, np.interp(grid, t, v)


def ev_fits(cfg: EvConfig) -> list[EvPowerFit]:
    return [ev_power_fit(cfg, c, *pv_speed_trace(c)) for c in EV_CYCLES]


def ev_table(cfg: EvConfig) -> str:
    rows = ["| cycle | out paper / plant [kW] | in paper / plant [kW] | net error | RMSE 50 m [kW] |",
            "|---|---|---|---|---|"]
    for f in ev_fits(cfg):
        net_p, net_s = f.out_paper_kw + f.in_paper_kw, f.out_plant_kw + f.in_plant_kw
        rows.append(f"| {f.cycle} | {f.out_paper_kw:.2f} / {f.out_plant_kw:.2f} | {f.in_paper_kw:.2f} / {f.in_plant_kw:.2f} | "
                    f"{100 * (net_s / net_p - 1):+.1f} % | {f.rmse_kw:.2f} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--check", action="store_true", help="only print the fit of etc/vehicles/icev.toml")
    ap.add_argument("--ev", action="store_true", help="only print the EV battery power of etc/vehicles/ev.toml")
    ap.add_argument("--passes", type=int, default=2,
                    help="passes of the parameter search over its grid (default %(default)s)")
    args = ap.parse_args(argv)
    if args.ev:
        print(ev_table(load_etc(EvConfig, "vehicles/ev.toml")))
        return 0
    cfg = load_etc(IcevConfig, "vehicles/icev.toml")
    if not args.check:
        cfg = search(cfg, args.passes)
        for (sub, key) in GRID:
            owner = getattr(cfg.powertrain, sub) if sub else cfg.powertrain
            print(f"powertrain.{sub + '.' if sub else ''}{key} = {getattr(owner, key)}")
    print(table(cfg))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
