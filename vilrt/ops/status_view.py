"""The process table and the e-stop line: one renderer for `vilrt status` and the dashboard.

Both take what `vilrt.ops.attach.Instance` reads (`ProcessRow`s, the newest `estop` record), so
the two views always show the same columns, states and e-stop wording. Cells never wrap: narrow
terminals get fewer, shorter columns and lines are cropped with an ellipsis.
"""

from __future__ import annotations

import numpy as np
from rich import box
from rich.console import Group
from rich.table import Table
from rich.text import Text

from vilrt.formatting import DASH, value_or_dash
from vilrt.ops.attach import Instance, ProcessRow

STATE_STYLE = {"running": "green", "starting": "yellow", "backoff": "red", "failed": "bold red"}
WIDE_COLUMNS = ("process", "state", "pid", "rate/nominal Hz", "wake p99 µs", "overruns", "restarts", "heartbeat")
NARROW_COLUMNS = ("process", "state", "Hz", "p99 µs", "ovr", "rst", "hb age")
WIDE_TABLE_MIN_WIDTH = 90


def line(*parts: tuple[str, str] | str) -> Text:
    """One cropped line from plain strings and (text, style) pairs."""
    return Text.assemble(*parts, no_wrap=True, overflow="ellipsis")


def text_field(rec: np.void | None, name: str) -> str:
    if rec is None:
        return DASH
    return rec[name].decode(errors="replace") or DASH


def process_table(rows: list[ProcessRow], width: int, title: str | None = None) -> Table:
    """The process table; narrow terminals get fewer, shorter columns (cells never wrap)."""
    wide = width >= WIDE_TABLE_MIN_WIDTH
    table = Table(title=title, box=box.SIMPLE_HEAD, pad_edge=False, padding=(0, 1), show_edge=False, expand=False)
    for name in WIDE_COLUMNS if wide else NARROW_COLUMNS:
        table.add_column(name, justify="left" if name in ("process", "state") else "right", no_wrap=True,
                         overflow="ellipsis")
    for r in rows:
        state = Text(r.state, style=STATE_STYLE.get(r.state, ""))
        tail = [f"{r.wake_p99_us:.0f}", str(r.overruns), str(r.restarts), value_or_dash(r.heartbeat_age_s, ".2f", "s")]
        if wide:
            table.add_row(r.name, state, str(r.pid), f"{r.rate_hz:.1f}/{r.nominal_hz:g}", *tail)
        else:
            table.add_row(r.name, state, f"{r.rate_hz:.1f}", *tail)
    return table


def process_line(rows: list[ProcessRow]) -> Text:
    """The one-line form of the process table."""
    running = sum(r.state == "running" for r in rows)
    bad = [r.name for r in rows if r.state != "running"]
    return line(f"processes: {running}/{len(rows)} running", (f"  not running: {', '.join(bad)}" if bad else "", "red"))


def latched_when(rec: np.void, clock_mode: str, now_ns: int) -> str:
    """When the e-stop latched: simulation time in lock-step, else how long ago."""
    t_ns = int(rec["latched_t_ns"])
    if clock_mode == "lockstep":
        return f"at sim t={t_ns * 1e-9:.1f} s"
    return f"{(now_ns - t_ns) * 1e-9:.1f} s ago"


def estop_line(rec: np.void | None, clock_mode: str, now_ns: int) -> Text:
    """The e-stop in one line: unknown (never written), latched (reason, source, when) or clear."""
    if rec is None:
        return line(("e-stop: unknown", "yellow"))
    if rec["latched"]:
        return line(("E-STOP LATCHED", "bold reverse red"), f" {text_field(rec, 'reason')} "
                    f"[{text_field(rec, 'source')}] {latched_when(rec, clock_mode, now_ns)}")
    return line(("e-stop clear", "green"), f"  (latched {int(rec['latch_count'])}x since start)")


def status_view(inst: Instance, width: int) -> Group:
    """What `vilrt status` prints: the process table under a title, then the e-stop line."""
    estop = inst.estop()
    return Group(process_table(inst.processes(), width, f"vilrt '{inst.ns.name}' ({inst.manifest.clock_mode})"),
                 estop_line(estop, inst.manifest.clock_mode, inst.now_ns(estop)))
