"""``vilrt track survey RUN.mcap [RUN2.mcap ...] --out mycar/tracks/NAME/``: a track directory
(``vilrt.survey.track_dir``) from the ``sensors.rtk`` fixes of recorded drives.

Exit 0 with a one-paragraph summary; 2 when a recording is unreadable, has no RTK fixes, or they do
not close a lap (the message says why; nothing is written)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from vilrt.argtypes import positive, whole
from vilrt.msgs.enums import FixType
from vilrt.survey.centreline import Fixes, SurveyError, SurveyParams
from vilrt.survey.zones import ZoneParams

_NAN = math.nan


def rtk_fixes(path: Path) -> Fixes:
    """The ``sensors.rtk`` records of a recording as :class:`Fixes` (SurveyError when it has none)."""
    from vilrt.calibrate.drive_data import DriveDataError, recorded_messages  # loaded when a survey runs

    rows = []
    try:
        for _, _, r in recorded_messages(path, {"sensors.rtk"}):
            rows.append([_NAN if r.get(k) is None else r[k]
                         for k in ("x_m", "y_m", "fix_type", "std_e_m", "std_n_m", "speed_mps")])
    except DriveDataError as exc:
        raise SurveyError(str(exc)) from None
    if not rows:
        raise SurveyError(f"{path}: no sensors.rtk records (not a vilrt recording, or the GNSS driver never published)")
    a = np.array(rows, dtype=float)
    return Fixes(a[:, 0], a[:, 1], np.nan_to_num(a[:, 2], nan=0.0), np.hypot(a[:, 3], a[:, 4]), a[:, 5])


def cmd_track(args: argparse.Namespace) -> int:
    """`vilrt track survey`: fit, write the track directory and its plot, print the summary."""
    from vilrt.survey.build import survey_track  # loaded when a survey runs, not for every `vilrt` command
    from vilrt.survey.summary_plot import plot_survey
    from vilrt.survey.track_dir import PLOT, write_track_directory

    sp = SurveyParams(smooth_m=args.smooth_m, min_fix=args.min_fix)
    zp = ZoneParams(lat_accel_mps2=args.lat_accel, top_speed_mps=args.top_speed)
    try:
        drives = [rtk_fixes(p) for p in args.recordings]
        result = survey_track(drives, tuple(str(p) for p in args.recordings), sp, zp)
    except SurveyError as exc:
        print(f"vilrt: {exc}", file=sys.stderr)
        return 2
    write_track_directory(args.out, result.waypoints, result.summary.to_toml())
    plot_survey(result, args.out / PLOT)
    s = result.summary
    zones = ", ".join(f"{a:.0f}-{b:.0f} m at {v:.1f} m/s" for a, b, v in s.zones) or "none"
    print(f"track {args.out}: lap {s.lap_length_m:.2f} m from {s.laps} laps ({s.points_used} fixes, residual rms "
          f"{s.residual_rms_m:.3f} m, max {s.residual_max_m:.3f} m); curve zones: {zones}; rejected: fix {s.rejected_fix}, "
          f"std {s.rejected_std}, nan {s.rejected_nan}, slow {s.rejected_slow}, jump {s.rejected_jump}, outlier {s.rejected_outlier}, "
          f"outside complete laps {s.rejected_partial_lap}")
    return 0


def add_parser(sub) -> None:
    """The `vilrt track` command and its `survey` action."""
    sp, zp = SurveyParams(), ZoneParams()
    p = sub.add_parser("track", help="build a track directory from the RTK fixes of recorded drives")
    actions = p.add_subparsers(dest="action", required=True)
    s = actions.add_parser("survey", help="centre line, 1 m waypoints, speed zones, SUMO network, plot")
    s.add_argument("recordings", type=Path, nargs="+", help="MCAP recordings of drives around the track (runs/<run>/recording.mcap)")
    s.add_argument("--out", type=Path, required=True, help="the track directory to write: tracks/NAME/ of a config directory of your own (mycar/tracks/NAME/, "
                        "run with --config mycar/vilrt.toml --track NAME; not etc/, the packaged defaults)")
    s.add_argument("--lat-accel", type=positive("m/s^2"), default=zp.lat_accel_mps2,
                   help="lateral-acceleration limit of the curve zones [m/s^2] (default %(default)s: the paper's 7.0 m/s U-turns)")
    s.add_argument("--top-speed", type=positive("m/s"), default=zp.top_speed_mps, help="limit outside curve zones [m/s]")
    s.add_argument("--smooth-m", type=positive("metres"), default=sp.smooth_m, help="smoothing along the loop [m]")
    s.add_argument("--min-fix", type=whole(int(FixType.NO_FIX), "fix type", int(FixType.RTK_FIXED)), default=sp.min_fix,
                   help="lowest fix type surveyed (5 RTK fixed, 4 RTK float, 3 DGPS; default %(default)s)")
    s.set_defaults(func=cmd_track)
