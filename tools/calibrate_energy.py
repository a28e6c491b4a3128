"""Calibrate the OBD energy models from a log (paper section "OBD-II energy measurement methods").

    python tools/calibrate_energy.py fuel --log dyno.csv --known-volume-l 11.36 \
        [--bin-width-gps 10] [--out etc/energy.toml]
    python tools/calibrate_energy.py battery --log leaf.csv [--out etc/energy.toml]

fuel:    CSV columns t_s, maf_gps, lambda_cmd, stft_pct, ltft_pct (OBD PIDs 0x10, 0x44, 0x06, 0x07).
         Bins the closed-loop trims by MAF (E_A_bar, eq. mafcorrdef), then solves e_F so that the
         estimated volume (eq. fuelest) equals the known volume of the test (paper: test 3).
battery: CSV columns t_s, voltage_v, current_a, soc_pct (Leaf 0x1DB / 0x55B; current > 0 discharge).
         Fits R_s with the paper's linear model V_T = a + b SOC - R_s I and reports eq. (ebattery).
With ``--out`` the calibrated parameters are written as an energy config (both tables; the other
model keeps the values of ``--base``, default etc/energy.toml defaults).
"""

from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vilrt.energy.battery import battery_energy, fit_series_resistance  # noqa: E402
from vilrt.energy.config import EnergyConfig  # noqa: E402
from vilrt.energy.fuel import FuelRow, calibrate_e_f, estimate_fuel_volume_l, fit_trim_bins  # noqa: E402
from vilrt.toml_dump import to_toml  # noqa: E402


def read_columns(path: Path, names: tuple[str, ...]) -> list[tuple[float, ...]]:
    """Rows of the named float columns; rows with unparsable values are skipped (and counted)."""
    rows, bad = [], 0
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = [n for n in names if n not in (reader.fieldnames or [])]
        if missing:
            raise SystemExit(f"{path}: missing columns {missing}")
        for rec in reader:
            try:
                rows.append(tuple(float(rec[n]) for n in names))
            except (TypeError, ValueError):
                bad += 1
    if bad:
        print(f"{path}: skipped {bad} unparsable rows")
    return rows


def calibrate_fuel(args: argparse.Namespace, config: EnergyConfig) -> EnergyConfig:
    rows = [FuelRow(*r) for r in read_columns(args.log, FuelRow._fields)]
    centres, trims = fit_trim_bins(rows, bin_width_gps=args.bin_width_gps)
    params = replace(config.fuel, trim_factor_maf_gps=centres, trim_factor=trims, e_f=0.0)
    e_f = calibrate_e_f(rows, args.known_volume_l, params)
    params = replace(params, e_f=e_f)
    print(f"{'MAF bin [g/s]':>14} {'E_A_bar':>9}")
    for c, t in zip(centres, trims):
        print(f"{c:14.1f} {t - e_f:9.4f}")
    print(
        f"e_F = {e_f:.5f}; estimated volume {estimate_fuel_volume_l(rows, params):.3f} L "
        f"(known {args.known_volume_l:.3f} L) from {len(rows)} samples"
    )
    return replace(config, fuel=params)


def calibrate_battery(args: argparse.Namespace, config: EnergyConfig) -> EnergyConfig:
    rows = read_columns(args.log, ("t_s", "voltage_v", "current_a", "soc_pct"))
    t, v, i, soc = (list(col) for col in zip(*rows))
    r_s, a, b = fit_series_resistance(soc, v, i)
    params = replace(config.battery, series_resistance_ohm=r_s)
    e = battery_energy(t, v, i, params)
    print(f"R_s = {r_s:.4f} Ohm (V_OC = {a:.1f} V + {b:.3f} V/% SOC) from {len(rows)} samples")
    print(f"E_battery net {e.net_kwh:.4f} kWh = discharge {e.discharge_kwh:.4f} + regen {e.regen_kwh:.4f} kWh")
    return replace(config, battery=params)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="model", required=True)
    fuel = sub.add_parser("fuel", help="E_A_bar bins and e_F from a known-volume test")
    fuel.add_argument("--log", type=Path, required=True)
    fuel.add_argument("--known-volume-l", type=float, required=True)
    fuel.add_argument("--bin-width-gps", type=float, default=10.0)
    battery = sub.add_parser("battery", help="R_s fit and battery energy")
    battery.add_argument("--log", type=Path, required=True)
    for p in (fuel, battery):
        p.add_argument("--out", type=Path, help="write the calibrated energy config here")
    args = parser.parse_args(argv)
    config = (calibrate_fuel if args.model == "fuel" else calibrate_battery)(args, EnergyConfig())
    if args.out:
        args.out.write_text(
            to_toml(
                config,
                [
                    f"Calibrated by tools/calibrate_energy.py {args.model} from {args.log.name}",
                    "vilrt.energy.config.EnergyConfig",
                ],
            ),
            encoding="utf-8",
        )
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
