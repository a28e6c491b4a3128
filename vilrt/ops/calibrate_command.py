"""``vilrt calibrate pedals|fuel|battery RUN.mcap [...] --out FILE``: calibrate from recorded drives
(`drive_data`), report the fit, write the TOML the stack loads and a PNG next to it (``FILE.png``).

- ``pedals [--vehicle icev|ev]``: the three pedal maps and the coast line of the vehicle the
  recordings name (``experiment.vehicle`` in their metadata; a mix, or a different ``--vehicle``,
  is refused)
  (`vilrt.control.calibration.fit_maps`, settings from ``lowlevel.toml`` ``[calibration]``); the
  pedal counts as held while within ``--pedal-tolerance``. A map the drives did not reach keeps the
  shipped surface (``pedal_maps/<vehicle>.toml``), and so does the idle speed when the drives
  never crept with the pedals released. Report: fit table, coverage of the
  speed-acceleration plane and each map's RMSE next to the shipped map's on the same samples; a
  map on fewer than ``calibrate_fits.FEW_CELLS`` covered cells gets a note suggesting a longer drive.
- ``fuel``: E_A_bar per MAF bin and e_F (`energy.calibrate_fuel`) against ``--known-volume-l`` or,
  on the bench, the fuel the car burnt (``plant.truth``), over the whole of each recording.
- ``battery``: R_s (`energy.calibrate_battery`).
The energy models keep every other parameter of the existing ``FILE`` (so fuel and battery
calibrate into one ``energy.toml``), or of the run's ``energy.toml`` when there is none.

Exit 0 written; 2 when a recording is unreadable or lacks the data, an existing ``FILE`` is not
a valid energy.toml, the fit is impossible (`energy.MAX_E_F`), or ``FILE`` (or its PNG) cannot
be written, tried before the fit (the message says what). The
fits live in `vilrt.ops.calibrate_fits`, loaded only when a calibration runs, so that every other
`vilrt` command starts without them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vilrt.argtypes import positive
from vilrt.output_paths import output_problem

DRIVE_PEDAL_TOLERANCE = 0.02  # pedal travel a closed-loop drive's pedal may wander and still count as held


def cmd_calibrate(args: argparse.Namespace) -> int:
    from vilrt.calibrate.drive_data import DriveDataError  # the fitting code loads only here (calibrate_fits)
    from vilrt.ops import calibrate_fits

    fit = {"pedals": calibrate_fits.pedals, "fuel": calibrate_fits.fuel, "battery": calibrate_fits.battery}[args.model]
    problem = output_problem(args.out) or output_problem(args.out.with_suffix(".png"))
    if problem:
        print(f"vilrt: calibrate {args.model}: {problem}", file=sys.stderr)
        return 2
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        text, lines = fit(args)
    except (DriveDataError, ValueError) as exc:
        print(f"vilrt: calibrate {args.model}: {exc}", file=sys.stderr)
        return 2
    args.out.write_text(text)
    print("\n".join(lines))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")
    return 0


def add_parser(sub) -> None:
    """The `vilrt calibrate` command."""
    p = sub.add_parser("calibrate", help="pedal maps / fuel model / battery model from recorded drives")
    models = p.add_subparsers(dest="model", required=True)
    for name, what in (("pedals", "the pedal maps"), ("fuel", "E_A_bar bins and e_F"), ("battery", "R_s")):
        m = models.add_parser(name, help=f"{what} from recordings")
        m.add_argument("recordings", type=Path, nargs="+", help="MCAP recordings (runs/<run>/recording.mcap)")
        m.add_argument("--out", type=Path, required=True,
                       help="TOML to write, into a config directory of your own (DIR/"
                            + ("pedal_maps/<vehicle>.toml" if name == "pedals" else "energy.toml")
                            + "; a run of DIR/vilrt.toml loads it; docs/calibration.md), not the packaged etc/")
        m.set_defaults(func=cmd_calibrate)
        if name == "pedals":
            m.add_argument("--vehicle", choices=("icev", "ev"), default=None,
                           help="the recorded vehicle; its shipped maps (pedal_maps/<vehicle>.toml) keep what the "
                                "drives did not reach (default: the one the recordings name; a different one is an error)")
            m.add_argument("--pedal-tolerance", type=positive("pedal travel"), default=DRIVE_PEDAL_TOLERANCE,
                           help="pedal travel within which the pedal counts as held (default %(default)s)")
        elif name == "fuel":
            m.add_argument("--known-volume-l", type=positive("litres"), default=None,
                           help="fuel used over the drives [L] (default on the bench: from plant.truth)")
            m.add_argument("--bin-width-gps", type=positive("g/s"), default=10.0,
                           help="width of the MAF bins of E_A_bar [g/s] (default %(default)s)")
