"""PNG figures of a campaign in the style of the paper's, from the recorded runs:

- per (scenario, vehicle): velocity and fuel rate (ICEV) or battery power (EV) against position
  within one lap, one line per controller (`LAP`, 1-based; the last complete lap when a run has
  fewer, the whole drive when it has none), and for the EV battery power out and in
  (regeneration) per controller;
- per microsimulation run: the time-space diagram of the ring (virtual vehicles grey, CAVs
  blue, the ego red) from its `traffic.npz`;
- ring (penetration) runs: see `vilrt.campaign.penetration`.

Reading a run's recording is most of the work (a quarter of the campaign's wall time on 2 workers
when it was serial), so the runs are read `jobs` at a time in spawned processes (the campaign's
process has threads, the progress display's and Ray's: no fork).
"""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from functools import partial
from pathlib import Path

import numpy as np

from vilrt.analysis.report import Series, distance, driving_window, ego_speed, energy_rate, lap_bounds, lap_length_from_config, load_run
from vilrt.campaign.paper import paper_controller
from vilrt.campaign.plan import experiment_of

LAP = 2  # the lap the per-controller figures show (paper: a lap in the middle of the run)


Map = Callable[[Callable, list], list]  # fn over items, results in order


def _serial(fn: Callable, items: list) -> list:
    return [fn(item) for item in items]


@contextmanager
def _mapper(jobs: int) -> Iterator[Map]:
    """A map over `jobs` spawned processes (one pool for every figure), or in this process for 1."""
    if jobs <= 1:
        yield _serial
        return
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield lambda fn, items: list(pool.map(fn, items))


def _lap_window(run, speed: Series, dist: Series) -> tuple[float, float, str]:
    """(start, end, "lap N" or "the whole drive") of lap `LAP` of the run (see the module docstring
    for shorter runs)."""
    lap_m = lap_length_from_config(run.config)
    drive = driving_window(speed)
    laps = [(a, b) for a, b, done in lap_bounds(dist, *drive, lap_m) if done] if lap_m else []
    n = min(LAP, len(laps))
    return (*laps[n - 1], f"lap {n}") if laps else (*drive, "the whole drive")


def _load(entry: dict):
    """The run's recording; None, with a warning naming the run, when it is missing or unusable."""
    from vilrt.analysis.report import RecordingError

    try:
        return load_run(entry["result"])
    except RecordingError as exc:
        print(f"vilrt campaign: figures: run {entry['name']} left out: {exc}", file=sys.stderr, flush=True)
        return None


def _lap_lines(entry: dict):
    """(position [m], speed, rate label, rate position [m], rate, window) of one run's lap (window:
    "lap N" or "the whole drive"); None without data."""
    run = _load(entry)
    speed = ego_speed(run) if run is not None else None
    if speed is None:
        return None
    dist = distance(speed)
    rate = energy_rate(run)
    if rate is None:
        return None
    a, b, window = _lap_window(run, speed, dist)
    keep = (speed.t_s >= a) & (speed.t_s <= b)
    x0 = float(dist.at(a))
    label, [(series, _)] = rate
    rkeep = (series.t_s >= a) & (series.t_s <= b)
    return (dist.at(speed.t_s[keep]) - x0, speed.y[keep], label,
            dist.at(series.t_s[rkeep]) - x0, series.y[rkeep], window)


def _figure(rows: int):
    from matplotlib.figure import Figure  # Agg canvas via savefig: no pyplot, no display

    fig = Figure(figsize=(10, 3.0 * rows), dpi=100, layout="constrained")
    return fig, fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]


def controller_figures(entries: list[dict], out: Path, map_: Map = _serial) -> list[Path]:
    groups: dict[tuple[str, str], list[tuple[str, tuple]]] = {}
    runs = [e for e in entries if e["status"] == "done" and e["kind"] == "stack"]
    for e, lines in zip(runs, map_(_lap_lines, runs)):
        scenario, vehicle, controller = experiment_of(e["settings"], e["config"])
        if lines is not None:
            groups.setdefault((scenario, vehicle), []).append((f"{paper_controller(controller)} ({e['name']})", lines))
    paths = []
    for (scenario, vehicle), runs in sorted(groups.items()):
        ev = vehicle == "ev"
        fig, axes = _figure(3 if ev else 2)
        windows = sorted({lines[5] for _, lines in runs})
        for name, (x, v, _, xr, r, window) in runs:
            if len(windows) > 1:
                name = f"{name}, {window}"
            axes[0].plot(x, v, label=name, linewidth=1.0)
            axes[1].plot(xr, r, label=name, linewidth=1.0)
            if ev:
                axes[2].plot(xr, np.maximum(r, 0.0), label=f"{name} out", linewidth=1.0)
                axes[2].plot(xr, np.minimum(r, 0.0), label=f"{name} in (regen)", linewidth=1.0, linestyle="--")
        axes[0].set_ylabel("velocity [m/s]")
        axes[1].set_ylabel(runs[0][1][2])
        if ev:
            axes[2].set_ylabel("battery power out / in [kW]")
        for ax in axes:
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize="small")
        axes[-1].set_xlabel(f"position in {windows[0] if len(windows) == 1 else 'the window in the legend'} [m]")
        axes[0].set_title(f"{scenario} {vehicle}: velocity and {'battery power' if ev else 'fuel rate'} per controller")
        path = out / f"{scenario}-{vehicle}-controllers.png"
        fig.savefig(path)
        paths.append(path)
    return paths


def time_space_figures(entries: list[dict], out: Path, map_: Map = _serial) -> list[Path]:
    """Time-space diagrams of the microsimulation runs (position on the ring against time)."""
    runs = [e for e in entries if e["status"] == "done" and e["kind"] == "stack"
            and experiment_of(e["settings"], e["config"])[0] == "microsim"
            and (Path(e["result"]).parent / "traffic.npz").is_file()]
    return [path for path in map_(partial(_time_space_figure, out=out), runs) if path is not None]


def _time_space_figure(e: dict, out: Path) -> Path | None:
    """One microsimulation run's time-space diagram; None when its recording is unusable."""
    run = _load(e)
    if run is None:
        return None
    lap_m = lap_length_from_config(run.config) or 1.0
    path = out / f"{e['name']}-time-space.png"
    fig, (ax,) = _figure(1)
    plot_time_space(ax, np.load(Path(e["result"]).parent / "traffic.npz"), lap_m)
    speed = ego_speed(run)
    if speed is not None:
        start_m = float(run.config.get("experiment", {}).get("start_s_m", 0.0))
        ax.plot(speed.t_s, (distance(speed).y + start_m) % lap_m, ",", color="red", label="ego")
    ax.set_title(f"{e['name']}: time-space diagram of the ring")
    ax.legend(loc="upper right")
    fig.savefig(path)
    return path


def plot_time_space(ax, traffic, lap_m: float, cav_ids: set[int] = frozenset()) -> None:
    """Every virtual vehicle's position on the ring against time (CAVs in blue)."""
    ids = traffic["vehicle_id"]
    for vid in np.unique(ids):
        mine = ids == vid
        ax.plot(traffic["t_s"][mine], traffic["s_m"][mine] % lap_m, ",", color="tab:blue" if int(vid) in cav_ids else "grey")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position on the ring [m]")


def write_figures(entries: list[dict], out: Path, jobs: int = 1) -> list[Path]:
    """Every figure of these runs into `out`, the recordings read `jobs` at a time; the PNGs of an
    earlier report that these runs do not have are removed."""
    from vilrt.campaign.penetration import penetration_figures

    out.mkdir(parents=True, exist_ok=True)
    with _mapper(jobs) as map_:
        paths = controller_figures(entries, out, map_) + time_space_figures(entries, out, map_) + penetration_figures(entries, out)
    for stale in set(out.glob("*.png")) - set(paths):
        stale.unlink()
    return paths
