"""Calibrate the OBD energy models from a CSV log (paper section "OBD-II energy measurement methods");
the fits are `vilrt.calibrate.energy` (`vilrt calibrate fuel|battery` reads recordings directly).

    python tools/calibrate_energy.py fuel --log dyno.csv --known-volume-l 11.36 \
        [--bin-width-gps 10] [--out etc/energy.toml]
    python tools/calibrate_energy.py battery --log leaf.csv [--out etc/energy.toml]

fuel:    CSV columns t_s, maf_gps, lambda_cmd, stft_pct, ltft_pct (OBD PIDs 0x10, 0x44, 0x06, 0x07).
battery: CSV columns t_s, voltage_v, current_a, soc_pct (Leaf 0x1DB / 0x55B; current > 0 discharge).
With ``--out`` the calibrated parameters are written as an energy config (both tables; the other
model keeps the values of ``--base``, default etc/energy.toml defaults).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vilrt.argtypes import positive  # noqa: E402
from vilrt.calibrate.energy import calibrate_battery, calibrate_fuel  # noqa: E402
from vilrt.energy.energy_config import EnergyConfig  # noqa: E402
from vilrt.energy.fuel import FuelRow  # noqa: E402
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


def calibrate_fuel_log(args: argparse.Namespace, config: EnergyConfig) -> EnergyConfig:
    rows = [FuelRow(*r) for r in read_columns(args.log, FuelRow._fields)]
    try:
        config, lines = calibrate_fuel(rows, args.known_volume_l, config, args.bin_width_gps)
    except ValueError as exc:  # an impossible fit (energy.MAX_E_F): nothing written
        raise SystemExit(f"{args.log}: {exc}") from None
    print("\n".join(lines))
    return config


def calibrate_battery_log(args: argparse.Namespace, config: EnergyConfig) -> EnergyConfig:
    t, v, i, soc = zip(*read_columns(args.log, ("t_s", "voltage_v", "current_a", "soc_pct")))
    config, lines = calibrate_battery(t, v, i, soc, config)
    print("\n".join(lines))
    return config


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="model", required=True)
    fuel = sub.add_parser("fuel", help="E_A_bar bins and e_F from a known-volume test")
    fuel.add_argument("--log", type=Path, required=True, help="CSV log: t_s, maf_gps, lambda_cmd, stft_pct, ltft_pct")
    fuel.add_argument("--known-volume-l", type=positive("litres"), required=True, help="fuel used over the log [L]")
    fuel.add_argument("--bin-width-gps", type=positive("g/s"), default=10.0,
                      help="width of the MAF bins [g/s] (default %(default)s)")
    battery = sub.add_parser("battery", help="R_s fit and battery energy")
    battery.add_argument("--log", type=Path, required=True, help="CSV log: t_s, voltage_v, current_a, soc_pct")
    for p in (fuel, battery):
        p.add_argument("--out", type=Path, help="write the calibrated energy config here")
    args = parser.parse_args(argv)
    config = (calibrate_fuel_log if args.model == "fuel" else calibrate_battery_log)(args, EnergyConfig())
    if args.out:
        args.out.write_text(
            to_toml(
                config,
                [
                    f"Calibrated by tools/calibrate_energy.py {args.model} from {args.log.name}",
                    "vilrt.energy.energy_config.EnergyConfig",
                ],
            ),
            encoding="utf-8",
        )
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
