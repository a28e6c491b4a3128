#!/usr/bin/env python3
"""Compare two recordings: did a change alter what the stack did?

    tools/compare_recordings.py A.mcap B.mcap            # trajectory, plan and metrics
    tools/compare_recordings.py A.mcap B.mcap --exact    # and every topic's records

Trajectory: `ego.state` (t_ns, s, v, a, x, y, heading, valid) and `plant.truth` (s, x, y, v, a);
plan: `planner.plan` (a_d, v_d, the planned s / v / a, flags, mode, controller); metrics: the
paper's metrics of `vilrt report` (travel time, headway, gap, fuel or energy, per lap). Fields
are compared by name, so a recording made before a field moved to another topic still compares
on the fields both have. `--exact` also compares every record of every topic both recordings
hold, except `health.*` and `sup.*` (real-time measurements and pids, different in any two runs);
on the bench stack it also reports, as expected differences, the planner's wall-clock `solve_us`,
the simlink's random session id (`sim.messages`) and the embedded server's free port (`sim.server`).
Exit 0 when everything compared is identical, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vilrt.analysis.recording import read_messages  # noqa: E402
from vilrt.analysis.report import load_run, metrics  # noqa: E402

TRAJECTORY = {"ego.state": ("t_ns", "s_m", "v_mps", "a_mps2", "x_m", "y_m", "heading_rad", "valid"),
              "plant.truth": ("t_ns", "s_m", "x_m", "y_m", "v_mps", "a_mps2")}
PLAN = {"planner.plan": ("t_ns", "a_d_mps2", "v_d_mps", "plan_s_m", "plan_v_mps", "plan_a_mps2", "flags", "mode",
                         "controller")}
NOT_EXACT = ("health.", "sup.")  # real-time statistics and pids


def topics_of(path: Path) -> dict[str, list[dict]]:
    """Every record of a recording, by topic, in file order."""
    out: dict[str, list[dict]] = {}
    for topic, _, rec in read_messages(path):
        out.setdefault(topic, []).append(rec)
    return out


def compare_fields(a: list[dict], b: list[dict], fields: tuple[str, ...] | None) -> str:
    """'identical', or where the first difference is (record index, field)."""
    if len(a) != len(b):
        return f"{len(a)} vs {len(b)} records"
    for i, (ra, rb) in enumerate(zip(a, b)):
        for name in fields if fields is not None else sorted(set(ra) | set(rb)):
            if name in ra and name in rb and ra[name] != rb[name]:
                return f"record {i} (t_ns {ra.get('t_ns')}): {name} {ra[name]!r} vs {rb[name]!r}"
            if fields is None and (name in ra) != (name in rb):
                return f"field {name} only in {'A' if name in ra else 'B'}"
    return "identical"


def metric_rows(path: Path) -> dict[str, object]:
    """The run's and each lap's metrics and the e-stop count, flat by name."""
    m = metrics(load_run(path)).to_dict()
    flat = {f"run.{key}": value for key, value in (m.get("run") or {}).items()}
    for i, lap in enumerate(m.get("laps") or ()):
        for key, value in lap.items():
            flat[f"lap{i + 1}.{key}"] = value
    flat["estop_latches"] = m.get("estop_latches")
    return flat


def compare(a_path: Path, b_path: Path, exact: bool) -> list[tuple[str, str, str]]:
    """(section, what, verdict) rows."""
    a, b = topics_of(a_path), topics_of(b_path)
    rows = []
    for section, table in (("trajectory", TRAJECTORY), ("plan", PLAN)):
        for topic, fields in table.items():
            if topic in a or topic in b:
                rows.append((section, topic, compare_fields(a.get(topic, []), b.get(topic, []), fields)))
    ma, mb = metric_rows(a_path), metric_rows(b_path)
    differ = [k for k in sorted(set(ma) | set(mb)) if ma.get(k) != mb.get(k)]
    rows.append(("metrics", f"{len(ma)} values", "identical" if not differ else
                 "; ".join(f"{k} {ma.get(k)!r} vs {mb.get(k)!r}" for k in differ[:5])))
    if exact:
        for topic in sorted(set(a) | set(b)):
            if not topic.startswith(NOT_EXACT):
                verdict = compare_fields(a[topic], b[topic], None) if topic in a and topic in b else \
                    f"only in {'A' if topic in a else 'B'}"
                rows.append(("exact", topic, verdict))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--exact", action="store_true", help="also every record of every topic (not health.*, sup.*)")
    ap.add_argument("--json", action="store_true", help="the rows as JSON")
    args = ap.parse_args(argv)
    rows = compare(args.a, args.b, args.exact)
    if args.json:
        print(json.dumps([dict(zip(("section", "what", "verdict"), r)) for r in rows], indent=1))
    else:
        print(f"A = {args.a}\nB = {args.b}")
        width = max(len(w) for _, w, _ in rows)
        for section, what, verdict in rows:
            print(f"{section:<10} {what:<{width}}  {verdict}")
    same = all(verdict == "identical" for _, _, verdict in rows)
    print("IDENTICAL" if same else "DIFFERENT")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
