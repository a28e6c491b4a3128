"""CAV penetration in the ring: what a ring run's recorded traffic says, and its tables and plots.

Per run (`ring_metrics`, over the recorded traffic after `WARMUP_FRACTION` of the run, as the
ring starts from rest):
- throughput [veh/h]: Edie's flow over the whole ring, sum of distances driven / (lap x time);
- mean speed and speed standard deviation [m/s] over every vehicle and sample;
- oscillation growth along the string [% per vehicle]: each vehicle's speed std against its
  position k behind the nearest CAV ahead (k = 0 the CAV; without CAVs behind vehicle 0), the
  slope of log(std) over k (exp(slope) - 1): > 0 oscillations grow upstream, < 0 they decay;
- energy per vehicle: every vehicle's recorded speed trace driven by vilrt's simulated car
  (`vilrt.plant`, etc/vehicles/<vehicle>.toml, `vilrt.plant.speed_trace`), fuel [L] or battery
  energy [kWh] per vehicle and per 100 km.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from vilrt.formatting import value_or_dash

WARMUP_FRACTION = 1 / 3
ENERGY_SUBSTEP_S = 0.05  # the simulated car's sub-step on the traces (its 0.01 s default: within 1 %, 8x slower)
VIRTUAL_BASE_ID = 10_000  # vehicle 0 of the ring (vilrt.sim.sumo_world)


def _traces(rows: np.ndarray, t_from: float) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """vehicle id -> (t, s, v) over t >= t_from."""
    rows = rows[rows["t_s"] >= t_from - 1e-9]
    rows = rows[np.lexsort((rows["t_s"], rows["vehicle_id"]))]
    ids, starts = np.unique(rows["vehicle_id"], return_index=True)
    parts = np.split(rows, starts[1:])
    return {int(i): (p["t_s"], p["s_m"], p["v_mps"].astype(float)) for i, p in zip(ids, parts) if len(p) > 1}


def string_positions(start_s: dict[int, float], anchors: set[int], lap_m: float) -> dict[int, int]:
    """Each vehicle's count of vehicles back to the nearest anchor ahead of it (anchor: 0)."""
    order = sorted(start_s, key=lambda v: -(start_s[v] % lap_m))  # downstream first, going upstream
    n = len(order)
    out = {}
    for j, vid in enumerate(order):
        k = 0
        while order[(j - k) % n] not in anchors and k < n:
            k += 1
        out[vid] = k
    return out


def oscillation_growth(stds: dict[int, float], positions: dict[int, int]) -> float | None:
    """exp(slope of log(speed std) over the string position) - 1, in %; None when undefined."""
    ks = np.array([positions[v] for v in stds], float)
    ys = np.array([stds[v] for v in stds])
    ok = ys > 1e-6
    if ok.sum() < 3 or np.ptp(ks[ok]) == 0:
        return None
    slope = np.polyfit(ks[ok], np.log(ys[ok]), 1)[0]
    return 100.0 * (math.exp(slope) - 1.0)


def vehicle_energy(vehicle_cfg, t: np.ndarray, v: np.ndarray) -> float:
    """Fuel [L] (ICEV) or net battery energy [kWh] (EV) of vilrt's simulated car along (t, v)."""
    from vilrt.plant.speed_trace import follow_speed_trace
    from vilrt.plant.vehicle import EvConfig, VehiclePlant

    cfg = dataclasses.replace(vehicle_cfg, vehicle=dataclasses.replace(vehicle_cfg.vehicle, max_substep_s=ENERGY_SUBSTEP_S))
    plant = VehiclePlant.from_config(cfg, v0_mps=float(v[0]))
    if isinstance(vehicle_cfg, EvConfig):
        return float(follow_speed_trace(plant, t, v, lambda p: p.powertrain.energy_net_j)[-1]) / 3.6e6
    return float(follow_speed_trace(plant, t, v, lambda p: p.powertrain.fuel_volume_l)[-1])


def ring_metrics(rows: np.ndarray, lap_m: float, cav_ids: list[int], vehicle_cfg) -> dict:
    """The metrics of the module docstring from a ring run's traffic record."""
    t_end = float(rows["t_s"].max())
    t_from = WARMUP_FRACTION * t_end
    traces = _traces(rows, t_from)
    span = t_end - t_from
    dist = {vid: float(s[-1] - s[0]) for vid, (_, s, _) in traces.items()}
    speeds = np.concatenate([v for _, _, v in traces.values()])
    anchors = set(cav_ids) or {VIRTUAL_BASE_ID}
    positions = string_positions({vid: float(s[0]) for vid, (_, s, _) in traces.items()}, anchors, lap_m)
    stds = {vid: float(np.std(v)) for vid, (_, _, v) in traces.items()}
    energies = [vehicle_energy(vehicle_cfg, t, v) for t, _, v in traces.values()]
    total_km = sum(dist.values()) / 1000.0
    return {
        "vehicles": len(traces), "window_s": [t_from, t_end],
        "throughput_veh_per_h": sum(dist.values()) / (lap_m * span) * 3600.0 if span > 0 else None,
        "mean_speed_mps": float(speeds.mean()), "speed_std_mps": float(speeds.std()),
        "oscillation_growth_pct_per_vehicle": oscillation_growth(stds, positions),
        "speed_std_by_string_position": {str(k): float(np.mean([stds[v] for v in stds if positions[v] == k]))
                                         for k in sorted(set(positions.values()))},
        "energy_per_vehicle": float(np.mean(energies)),
        "energy_per_100km": 100.0 * sum(energies) / total_km if total_km > 0 else None,
        "energy_unit": "kWh" if type(vehicle_cfg).__name__ == "EvConfig" else "L",
    }


COLUMNS = (("throughput_veh_per_h", "throughput [veh/h]", ".0f"), ("mean_speed_mps", "mean speed [m/s]", ".2f"),
           ("speed_std_mps", "speed std [m/s]", ".2f"),
           ("oscillation_growth_pct_per_vehicle", "oscillation growth [%/veh]", "+.2f"),
           ("energy_per_vehicle", "energy / vehicle", ".4f"), ("energy_per_100km", "energy / 100 km", ".2f"))


def _share(m: dict) -> float:
    return 100.0 * m["num_cavs"] / m["vehicles"] if m.get("vehicles") else 0.0


def _done(entries: list[dict]) -> list[dict]:
    return sorted((e["metrics"] for e in entries if e["status"] == "done" and e["metrics"]),
                  key=lambda m: (m["controller"], m["placement"], m["num_cavs"], m["seed"]))



def penetration_table(entries: list[dict]) -> str:
    """Markdown: one row per ring run, then the means over seeds per controller, placement and CAV count."""
    runs = _done(entries)
    head = "| controller | placement | CAVs | penetration [%] | seed | " + " | ".join(c[1] for c in COLUMNS) + " | collisions |"
    rows = [head, "|" + "---|" * (len(COLUMNS) + 6)]
    for m in runs:
        rows.append(f"| {m['controller']} | {m['placement']} | {m['num_cavs']} | {_share(m):.1f} | {m['seed']} | "
                    + " | ".join(value_or_dash(m[k], spec) for k, _, spec in COLUMNS) + f" | {m['collisions']} |")
    rows += ["", "Means over the seeds:", "", "| controller | placement | CAVs | penetration [%] | runs | "
             + " | ".join(c[1] for c in COLUMNS) + " |", "|" + "---|" * (len(COLUMNS) + 5)]
    for (ctl, placement, n), group in _groups(runs).items():
        rows.append(f"| {ctl} | {placement} | {n} | {_share(group[0]):.1f} | {len(group)} | "
                    + " | ".join(value_or_dash(_mean(group, k), spec) for k, _, spec in COLUMNS) + " |")
    unit = runs[0]["energy_unit"] if runs else "L"
    return "\n".join(rows) + f"\n\nenergy in {unit} (vilrt's simulated {runs[0]['vehicle'] if runs else 'icev'} on every trace)"


def _groups(runs: list[dict]) -> dict[tuple[str, str, int], list[dict]]:
    groups: dict[tuple[str, str, int], list[dict]] = {}
    for m in runs:
        groups.setdefault((m["controller"], m["placement"], m["num_cavs"]), []).append(m)
    return groups


def _mean(group: list[dict], key: str) -> float | None:
    values = [m[key] for m in group if m[key] is not None]
    return float(np.mean(values)) if values else None


def penetration_figures(entries: list[dict], out: Path) -> list[Path]:
    """One PNG: each metric against penetration, one line per controller and placement (seeds as points)."""
    runs = _done([e for e in entries if e["kind"] == "ring"])
    if not runs:
        return []
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 2.6 * len(COLUMNS)), dpi=100, layout="constrained")
    axes = fig.subplots(len(COLUMNS), 1, sharex=True)
    groups = _groups(runs)
    for ctl, placement in sorted({(c, p) for c, p, _ in groups}):
        keys = sorted(n for c, p, n in groups if (c, p) == (ctl, placement))
        for ax, (key, label, _) in zip(axes, COLUMNS):
            x = [_share(groups[(ctl, placement, n)][0]) for n in keys]
            means = [_mean(groups[(ctl, placement, n)], key) for n in keys]
            line, = ax.plot(x, [np.nan if m is None else m for m in means], marker="o", label=f"{ctl}, {placement}")
            for n in keys:
                for m in groups[(ctl, placement, n)]:
                    ax.plot(_share(m), np.nan if m[key] is None else m[key], ".", color=line.get_color(), alpha=0.5)
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best")
    axes[0].set_title("CAV penetration in the ring (74 vehicles)")
    axes[-1].set_xlabel("CAV penetration [%]")
    path = out / "penetration.png"
    fig.savefig(path)
    return [path]
