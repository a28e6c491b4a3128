#!/usr/bin/env python3
"""Compare two recordings: did a change alter what the stack did?

    tools/compare_recordings.py A.mcap B.mcap            # trajectory, plan and metrics
    tools/compare_recordings.py A.mcap B.mcap --exact    # and every topic's records

Trajectory: `ego.state` (t_ns, s, v, a, x, y, heading, valid) and `plant.truth` (s, x, y, v, a);
plan: `planner.plan` (a_d, v_d, the planned s / v / a, flags, mode, controller); metrics: the
paper's metrics of `vilrt report` (travel time, headway, gap, fuel or energy, per lap). Fields
are compared by name, so a recording made before a field moved to another topic still compares
on the fields both have. `--exact` also compares every record of every topic both recordings
hold, except `health.*` and `sup.*` (real-time measurements and pids, different in any two runs),
and without the fields of EXPECTED, which differ between any two runs of the same settings on the
bench stack: the planner's wall-clock `solve_us`, the random session ids of the exchange
(`sim.messages`) and the embedded server's free port (`sim.server`); a row `expected` names each
one that differed and was left out. Exit 0 when everything compared is identical, 1 otherwise, 2
when a recording cannot be read.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vilrt.analysis.recording import read_messages  # noqa: E402
from vilrt.analysis.report import RecordingError, load_run, metrics  # noqa: E402
from vilrt.formatting import doc_summary  # noqa: E402

TRAJECTORY = {"ego.state": ("t_ns", "s_m", "v_mps", "a_mps2", "x_m", "y_m", "heading_rad", "valid"),
              "plant.truth": ("t_ns", "s_m", "x_m", "y_m", "v_mps", "a_mps2")}
PLAN = {"planner.plan": ("t_ns", "a_d_mps2", "v_d_mps", "plan_s_m", "plan_v_mps", "plan_a_mps2", "flags", "mode",
                         "controller")}
NOT_EXACT = ("health.", "sup.")  # real-time statistics and pids
IDENTICAL = "identical"
_SESSION_ID = re.compile(r'"sessionId": "\d*"')  # in a message's protobuf JSON, cut short (truncated) or not


def _without(field: str) -> Callable[[dict], dict]:
    return lambda rec: {k: v for k, v in rec.items() if k != field}


# topic -> (what differs between any two runs of the same settings, the record without it)
EXPECTED: dict[str, tuple[str, Callable[[dict], dict]]] = {
    "planner.plan": ("solve_us, the solver's wall time", _without("solve_us")),
    "sim.messages": ("sessionId, each sender's random session id",
                     lambda rec: rec | {"json": _SESSION_ID.sub('"sessionId": ""', rec.get("json", ""))}),
    "sim.server": ("port, the embedded server's free port", _without("port")),
}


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
    return IDENTICAL


def metric_rows(path: Path) -> dict[str, object]:
    """The run's and each lap's metrics and the e-stop count, flat by name, and whether the
    recording is complete (a cut-short or damaged file compares only up to where it ends)."""
    m = metrics(load_run(path)).to_dict()
    flat = {f"run.{key}": value for key, value in (m.get("run") or {}).items()}
    for i, lap in enumerate(m.get("laps") or ()):
        for key, value in lap.items():
            flat[f"lap{i + 1}.{key}"] = value
    flat["estop_latches"] = m.get("estop_latches")
    flat["complete"] = m.get("complete")
    return flat


def compare(a_path: Path, b_path: Path, exact: bool) -> list[tuple[str, str, str]]:
    """(section, what, verdict) rows; RecordingError or ValueError when a recording cannot be read."""
    ma, mb = metric_rows(a_path), metric_rows(b_path)
    a, b = topics_of(a_path), topics_of(b_path)
    rows = [("recording", name, "INCOMPLETE (cut short or damaged): compared up to where it ends")
            for name, m in (("A", ma), ("B", mb)) if not m["complete"]]
    for section, table in (("trajectory", TRAJECTORY), ("plan", PLAN)):
        for topic, fields in table.items():
            if topic in a or topic in b:
                rows.append((section, topic, compare_fields(a.get(topic, []), b.get(topic, []), fields)))
    differ = [k for k in sorted(set(ma) | set(mb)) if ma.get(k) != mb.get(k)]
    rows.append(("metrics", f"{len(ma)} values", IDENTICAL if not differ else
                 "; ".join(f"{k} {ma.get(k)!r} vs {mb.get(k)!r}" for k in differ[:5])))
    if exact:
        for topic in sorted(set(a) | set(b)):
            if topic.startswith(NOT_EXACT):
                continue
            if topic not in a or topic not in b:
                rows.append(("exact", topic, f"only in {'A' if topic in a else 'B'}"))
                continue
            verdict = compare_fields(a[topic], b[topic], None)
            if verdict != IDENTICAL and topic in EXPECTED:
                what, without = EXPECTED[topic]
                verdict = compare_fields([without(r) for r in a[topic]], [without(r) for r in b[topic]], None)
                rows.append(("expected", topic, f"{what}: differs, left out"))
            rows.append(("exact", topic, verdict))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("a", type=Path, help="the first recording (A.mcap)")
    ap.add_argument("b", type=Path, help="the recording to compare it with (B.mcap)")
    ap.add_argument("--exact", action="store_true",
                    help="also every record of every topic (not health.*, sup.*; without the expected differences)")
    ap.add_argument("--json", action="store_true", help="the rows as JSON")
    args = ap.parse_args(argv)
    try:
        rows = compare(args.a, args.b, args.exact)
    except (RecordingError, ValueError) as exc:
        print(f"compare_recordings: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps([dict(zip(("section", "what", "verdict"), r)) for r in rows], indent=1))
    else:
        print(f"A = {args.a}\nB = {args.b}")
        width = max(len(w) for _, w, _ in rows)
        for section, what, verdict in rows:
            print(f"{section:<10} {what:<{width}}  {verdict}")
    same = all(verdict == IDENTICAL for section, _, verdict in rows if section not in ("expected", "recording"))
    partial = any(section == "recording" for section, _, _ in rows)
    print(("IDENTICAL" if same else "DIFFERENT") + (" (an incomplete recording: up to where it ends)" if partial else ""))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
