"""The dashboard's panels (each with a full and a one-line form) and the frame layout that fits them
into the terminal (see the package docstring for the degradation rules)."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

from rich import box
from rich.console import Console, ConsoleOptions, Group, RenderableType
from rich.panel import Panel
from rich.segment import Segment
from rich.table import Table
from rich.text import Text

from vilrt.formatting import DASH, value_or_dash
from vilrt.msgs.enums import LowLevelMode, PlanFlag
from vilrt.ops.dashboard.snapshot import Snapshot
from vilrt.ops.status_view import estop_line, latched_when, line as _line, process_line, process_table, text_field

HEADWAY_MIN_SPEED_MPS = 0.1
STANDSTILL_NOISE_MPS = 0.05  # a negative speed above -this is shown as 0.00
PANEL_WIDTH = 34  # least width of one vehicle-side panel; as many side by side as the terminal allows,
PANELS_PER_ROW = 3  # ... up to this many


def flag_names(bits: int) -> str:
    """Decoded `vilrt.msgs.enums.PlanFlag` bits, e.g. 'NO_PV|SOLVER_FAILED' ('ok' for none)."""
    known = functools.reduce(lambda a, b: a | b, PlanFlag)
    names = [f.name for f in PlanFlag if f.value and bits & f.value]
    if unknown := bits & ~known.value:
        names.append(f"0x{unknown:x}")
    return "|".join(names) or "ok"


def _enum_name(enum_type, value: int) -> str:
    """The member name of `value`, or the number when the record holds an unknown value."""
    try:
        return enum_type(value).name
    except ValueError:
        return str(value)


def headway_s(gap_m: float | None, v_mps: float | None) -> float | None:
    """Time headway gap / v; None below HEADWAY_MIN_SPEED_MPS or when either is missing."""
    if gap_m is None or v_mps is None or not (math.isfinite(gap_m) and math.isfinite(v_mps)):
        return None
    return gap_m / v_mps if v_mps >= HEADWAY_MIN_SPEED_MPS else None


def _kv_table(rows: list[tuple[str, str]]) -> Table:
    grid = Table.grid(padding=(0, 1))
    grid.add_column(style="dim", no_wrap=True, min_width=max(len(k) for k, _ in rows))
    grid.add_column(no_wrap=True, overflow="ellipsis")
    for key, value in rows:
        grid.add_row(key, value)
    return grid


# --- panels: each has a full and a one-line form -----------------------------------------------

def estop_full(snap: Snapshot) -> RenderableType:
    rec = snap.estop
    if rec is None or not rec["latched"]:
        return estop_line(rec, snap.clock_mode, snap.now_ns)
    body = Text.assemble(("E-STOP LATCHED", "bold reverse"), "\n", text_field(rec, "reason"), "\n",
                         f"source: {text_field(rec, 'source')}   {latched_when(rec, snap.clock_mode, snap.now_ns)}",
                         justify="center", no_wrap=True, overflow="ellipsis")
    return Panel(body, box=box.HEAVY, style="bold white on red", padding=(0, 1))


def _vehicle_values(snap: Snapshot) -> list[tuple[str, str]]:
    ego, sur = snap.ego, snap.surroundings
    v = float(ego["v_mps"]) if ego is not None else None
    if v is not None and -STANDSTILL_NOISE_MPS < v < 0.0:
        v = 0.0  # estimator noise at standstill, not reversing
    gap = float(sur["gap_m"]) if sur is not None and sur["has_leader"] else None
    mode = DASH if snap.status is None else _enum_name(LowLevelMode, int(snap.status["mode"]))
    if ego is not None and not ego["valid"]:
        mode += " (estimate invalid)"
    return [("speed", value_or_dash(v, ".2f", "m/s")),
            ("accel", value_or_dash(ego["a_mps2"] if ego is not None else None, "+.2f", "m/s²")),
            ("PV gap", value_or_dash(gap, ".1f", "m")),
            ("headway", value_or_dash(headway_s(gap, v), ".2f", "s")),
            ("PV speed", value_or_dash(sur["pv_v_mps"] if gap is not None else None, ".2f", "m/s")),
            ("lowlevel", mode)]


def _controller_values(snap: Snapshot) -> list[tuple[str, str | Text]]:
    plan = snap.plan
    if plan is None:
        return [(k, DASH) for k in ("controller", "mode", "flags", "plan a/v", "solver", "solve")]
    solve_us = float(plan["solve_us"])
    solve = f"{solve_us * 1e-3:.2f} ms, {int(plan['iterations'])} it" if math.isfinite(solve_us) and solve_us > 0 else DASH
    a_d, v_d = value_or_dash(plan["a_d_mps2"], "+.2f"), value_or_dash(plan["v_d_mps"], ".2f")
    target = f"{a_d} m/s² / {v_d} m/s"
    if _estop_stopping(snap):  # the low level brakes to a stop and ignores the plan
        target = Text(f"not applied: e-stop {a_d}/{v_d}", style="dim", no_wrap=True, overflow="ellipsis")
    return [("controller", text_field(plan, "controller")),
            ("mode", text_field(plan, "mode") + ("" if plan["inputs_ok"] else " (inputs stale)")),
            ("flags", flag_names(int(plan["flags"]))),
            ("plan a/v", target),
            ("solver", text_field(plan, "solver_status")),
            ("solve", solve)]


def _estop_stopping(snap: Snapshot) -> bool:
    """The e-stop is latched or the low level is in its e-stop stop."""
    return ((snap.estop is not None and bool(snap.estop["latched"]))
            or (snap.status is not None and int(snap.status["mode"]) == LowLevelMode.ESTOP_STOP))


def _energy_values(snap: Snapshot) -> list[tuple[str, str]]:
    e, sur, srv = snap.energy, snap.surroundings, snap.server
    if e is None:
        energy = [("energy", DASH)]
    elif e["battery_out_kwh"] or e["regen_kwh"] or e["power_kw"]:
        energy = [("energy", f"{value_or_dash(e['battery_kwh'], '.3f', 'kWh')} (regen {value_or_dash(e['regen_kwh'], '.3f')})"),
                  ("power", value_or_dash(e["power_kw"], "+.1f", "kW"))]
    else:
        energy = [("fuel", value_or_dash(e["fuel_l"], ".3f", "L")), ("fuel rate", value_or_dash(e["fuel_rate_lph"], ".2f", "L/h"))]
    if sur is None:
        link = [("link", DASH)]
    else:
        synced = math.isfinite(sur["age_s"])  # a Sim2V arrived: the clock offset and delay are measured
        clock = (f"{value_or_dash(sur['clock_offset_s'] * 1e3, '+.1f')} / {value_or_dash(sur['delay_s'] * 1e3, '.1f')} ms"
                 if synced else DASH)
        link = [("link", f"{'fresh' if sur['fresh'] else 'STALE'}, age {value_or_dash(sur['age_s'], '.2f', 's')}"),
                ("offset/delay", clock), ("drops", str(int(sur["drops"])))]
    sim = [("sim time", value_or_dash(srv["sim_time_s"], ".1f", "s") + (" (finished)" if srv["finished"] else ""))] if srv is not None else []
    return energy + link + sim


FIX_NAMES = {0: "NO FIX", 1: "DR", 2: "single", 3: "DGPS", 4: "RTK float", 5: "RTK fixed"}  # drivers.gnss.epoch.FixType


def _sensor_values(snap: Snapshot) -> list[tuple[str, str]]:
    rtk, ins = snap.rtk, snap.ins
    if rtk is None:
        gnss = [("fix", DASH)]
    else:
        fix = FIX_NAMES.get(int(rtk["fix_type"]), str(int(rtk["fix_type"]))) + (" LOST" if rtk["fix_lost"] else "")
        gnss = [("fix", f"{fix}, {int(rtk['sats'])} sats"),
                ("corrections", value_or_dash(rtk["corr_age_s"], ".1f", "s old")),
                ("std E/N", f"{value_or_dash(rtk['std_e_m'] * 1e2, '.1f')} / {value_or_dash(rtk['std_n_m'] * 1e2, '.1f')} cm"),
                ("RTK age", value_or_dash((snap.now_ns - int(rtk["t_ns"])) * 1e-9, ".2f", "s"))]
    if ins is None:
        return gnss + [("INS", DASH)]
    return gnss + [("INS age", value_or_dash((snap.now_ns - int(ins["t_ns"])) * 1e-9, ".2f", "s")),
                   ("INS std v/hdg", f"{value_or_dash(ins['speed_std_mps'], '.2f')} m/s / {value_or_dash(math.degrees(ins['heading_std_rad']), '.2f')}°")]


def _values_line(title: str, values: list[tuple[str, str | Text]]) -> Text:
    return _line((f"{title}: ", "bold"), "  ".join(f"{k} {v}" for k, v in values))


@dataclass(frozen=True)
class SidePanel:
    title: str
    values: Callable[[Snapshot], list[tuple[str, str | Text]]]
    line_first: tuple[str, ...] = ()  # keys the one-line form leads with (the rest may be cropped)

    def full(self, snap: Snapshot, width: int) -> Panel:
        return Panel(_kv_table(self.values(snap)), title=self.title, title_align="left", box=box.ROUNDED,
                     width=width, padding=(0, 1))

    def line(self, snap: Snapshot) -> Text:
        order = {key: i for i, key in enumerate(self.line_first)}
        return _values_line(self.title, sorted(self.values(snap), key=lambda kv: order.get(kv[0], len(order))))


SIDE_PANELS = (SidePanel("vehicle", _vehicle_values), SidePanel("controller", _controller_values),
               SidePanel("energy & link", _energy_values, ("sim time", "link")),
               SidePanel("sensors", _sensor_values, ("fix", "RTK age")))  # in priority order


def header_line(snap: Snapshot) -> Text:
    up = "" if snap.uptime_s is None else f"  up {int(snap.uptime_s) // 3600:d}:{int(snap.uptime_s) // 60 % 60:02d}:{int(snap.uptime_s) % 60:02d}"
    return _line(("vilrt ", "bold"), f"'{snap.namespace}' ({snap.clock_mode}){up}")


def key_line(snap: Snapshot) -> Text:
    return _line(("e", "bold"), " e-stop  ", ("r", "bold"), " reset  ", ("q", "bold"), f" {snap.quit_label}",
                 (f"   {snap.notice}" if snap.notice else "", "yellow"))


# --- layout -----------------------------------------------------------------------------------

class _Slot:
    """One block of the frame: its candidate forms, best first (dropped when none fits).

    Each form is rendered at most once, on demand, and its lines are reused for the frame."""

    def __init__(self, priority: int, forms: list[Callable[[], RenderableType]]):
        self.priority = priority  # lower = kept longer
        self.forms = forms
        self.choice = 0
        self._lines: dict[int, list[list[Segment]]] = {}

    def lines(self, console: Console, options: ConsoleOptions) -> list[list[Segment]]:
        if self.choice >= len(self.forms):
            return []
        if self.choice not in self._lines:
            self._lines[self.choice] = console.render_lines(self.forms[self.choice](), options, pad=False)
        return self._lines[self.choice]


class _Lines:
    """Lines rendered already (no second layout pass when the frame is drawn)."""

    def __init__(self, lines: list[list[Segment]]):
        self.lines = lines

    def __rich_console__(self, console: Console, options: ConsoleOptions):
        new_line = Segment.line()
        for line in self.lines:
            yield from line
            yield new_line


def _side_by_side(panels: list[RenderableType], width: int, console: Console, options: ConsoleOptions) -> _Lines:
    """Fixed-width panels in one row, joined line by line (cheaper than a grid table)."""
    columns = [console.render_lines(p, options.update(width=width), pad=True) for p in panels]
    rows = max(len(c) for c in columns)
    blank = [Segment(" " * width)]
    gap = Segment(" ")
    return _Lines([[seg for i, col in enumerate(columns)
                    for seg in ([gap] if i else []) + (col[r] if r < len(col) else blank)]
                   for r in range(rows)])


def render(snap: Snapshot, console: Console, width: int, height: int) -> RenderableType:
    """The frame for a `width` x `height` terminal: never taller or wider than that."""
    options = console.options.update(width=width, height=None)
    per_row = max(1, min(PANELS_PER_ROW, (width + 1) // (PANEL_WIDTH + 1)))
    panel_width = max(PANEL_WIDTH, (width + 1) // per_row - 1)  # share the row's width
    slots = [
        _Slot(0, [lambda: estop_full(snap), lambda: estop_line(snap.estop, snap.clock_mode, snap.now_ns)]),
        _Slot(1, [lambda: header_line(snap)]),
        _Slot(1, [lambda: process_table(snap.processes, width), lambda: process_line(snap.processes)]),
    ]
    for i in range(0, len(SIDE_PANELS), per_row):  # rows of side-by-side panels, in priority order
        panels = SIDE_PANELS[i:i + per_row]
        forms = [lambda panels=panels: Group(*(p.line(snap) for p in panels))]
        if width >= PANEL_WIDTH:
            forms.insert(0, lambda panels=panels: _side_by_side([p.full(snap, panel_width) for p in panels],
                                                                panel_width, console, options))
        slots.append(_Slot(2 + i, forms))
    slots.append(_Slot(1, [lambda: key_line(snap)]))
    _fit(slots, height, console, options)
    lines = [line for slot in slots for line in slot.lines(console, options)]
    return _Lines(lines[:height])  # a terminal too small for even the one-line forms: cut at the bottom


def _fit(slots: list[_Slot], height: int, console: Console, options: ConsoleOptions) -> None:
    """Until the frame fits `height`: every slot to its more compact forms, lowest priority first;
    then drop slots, lowest priority first (a compact form of each before any is dropped)."""
    def total() -> int:
        return sum(len(s.lines(console, options)) for s in slots)

    by_priority = sorted(slots, key=lambda s: -s.priority)  # lowest priority first; equal ones in frame order
    for last in (-1, 0):  # the last form, then none
        for slot in by_priority:
            while total() > height and slot.choice < len(slot.forms) + last:
                slot.choice += 1
