"""The metrics as rich tables, like the paper's (the run, then one column a lap)."""

from __future__ import annotations

from rich.console import Group
from rich.table import Table
from rich.text import Text

from vilrt.analysis.report.metrics import Metrics, WindowMetrics
from vilrt.formatting import value_or_dash


ENDED = {"scenario": "at its scenario's end", "cap": "at its --duration cap",
         "early": "EARLY: before its scenario's end or --duration cap (stopped by the operator or a signal, "
                  "a process given up, or its supervisor killed)"}


def format_duration(seconds: float) -> str:
    """The paper's travel-time format: 9' 20"."""
    total = int(round(seconds))
    return f"{total // 60}' {total % 60:02d}\""


def _rows(w: WindowMetrics, kind: str | None) -> list[tuple[str, str]]:
    rows = [("Travel Time", format_duration(w.travel_time_s)),
            ("Avg. Headway [s]", value_or_dash(w.avg_headway_s, ".2f", dash="—")),
            ("Mean Gap [m]", value_or_dash(w.mean_gap_m, ".1f", dash="—")),
            ("Max. Gap [m]", value_or_dash(w.max_gap_m, ".1f", dash="—"))]
    if kind == "ev":
        rows += [("Net Energy [kWh]", value_or_dash(w.net_energy_kwh, ".3f", dash="—")), ("Economy [kWh/km]", value_or_dash(w.energy_kwh_per_km, ".3f", dash="—"))]
    else:
        rows += [("Net Fuel [L]", value_or_dash(w.net_fuel_l, ".3f", dash="—")), ("Economy [L/100 km]", value_or_dash(w.fuel_l_per_100km, ".2f", dash="—"))]
    rows += [("Distance [km]", value_or_dash(None if w.distance_m is None else w.distance_m / 1000, ".3f", dash="—"))]
    return rows


def render_table(m: Metrics) -> Group:
    """The run's metrics like the paper's tables, a per-lap table, and what was missing."""
    title = " · ".join(x for x in (m.controller, m.vehicle, m.scenario) if x) or "run"
    main = Table(title=f"vilrt report: {title}", show_header=True, header_style="bold")
    main.add_column("metric")
    main.add_column("value", justify="right")
    rows: list[tuple[str, str]] = []
    if m.run is not None:
        rows += _rows(m.run, m.vehicle)
        rows += [("Avg. Speed [m/s]", value_or_dash(m.run.avg_speed_mps, ".2f", dash="—")),
                 ("Headway samples (discarded v<0.1)", f"{m.run.headway_samples} ({m.run.headway_discarded})")]
        if m.vehicle == "ev":
            rows.append(("Battery out / regen [kWh]", f"{value_or_dash(m.run.battery_out_kwh, '.3f', dash='—')} / {value_or_dash(m.run.regen_kwh, '.3f', dash='—')}"))
    rows += [("E-stop latches", "—" if m.estop_latches is None else str(m.estop_latches)),
             ("E-stop latched [s]", value_or_dash(m.estop_latched_s, ".1f", dash="—"))]
    if m.truth is not None:
        unit = "L" if m.truth.quantity == "fuel_l" else "kWh"
        rows.append((f"OBD estimate vs truth [{unit}]", f"{m.truth.estimate:.3f} vs {m.truth.truth:.3f} "
                     f"({m.truth.error:+.3f}, {value_or_dash(m.truth.error_pct, '+.1f', dash='—')} %)"))
    rows.append(("Recording", f"{m.duration_s:.1f} s, {'complete' if m.complete else 'INCOMPLETE (cut short or damaged: read up to where it ends)'}"))
    if m.ended is not None:
        rows.append(("Run ended", ENDED[m.ended]))
    for name, value in rows:
        main.add_row(Text(name), Text(value))
    parts: list = [main]
    if m.laps:
        laps = Table(title=f"laps ({m.lap_length_m:.0f} m)", header_style="bold")
        laps.add_column("metric")
        for i, lap in enumerate(m.laps, 1):
            laps.add_column(f"lap {i}" + ("" if lap.complete else " (part)"), justify="right")
        names = [name for name, _ in _rows(m.laps[0], m.vehicle)]
        values = [[v for _, v in _rows(lap, m.vehicle)] for lap in m.laps]
        for r, name in enumerate(names):
            laps.add_row(Text(name), *(Text(col[r]) for col in values))
        parts.append(laps)
    for event in m.estop_events:
        parts.append(Text(f"e-stop at {event.t_s:.1f} s: {event.reason} ({event.source})", style="red"))
    for item in m.missing:
        parts.append(Text(f"missing: {item}", style="yellow"))
    return Group(*parts)
