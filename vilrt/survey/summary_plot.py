"""The summary PNG of a survey (``survey.png``): the centre line with its speed zones over the used
fixes, curvature and speed limit along s, and the lateral residual of every used fix."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vilrt.survey.build import SurveyedTrack


def plot_survey(result: SurveyedTrack, path: Path) -> Path:
    from matplotlib.figure import Figure  # Agg canvas via savefig: no pyplot, no display

    wp, line, summary = result.waypoints, result.line, result.summary
    fig = Figure(figsize=(11, 9), dpi=100, layout="constrained")
    grid = fig.add_gridspec(3, 2)
    ax = fig.add_subplot(grid[:2, 0])
    ax.plot(line.points_xy[:, 0], line.points_xy[:, 1], ".", markersize=1, color="grey", label="used RTK fixes")
    slow = wp[:, 4] < wp[:, 4].max()
    ax.plot(wp[:, 1], wp[:, 2], linewidth=1.0, label="centre line")
    ax.plot(np.where(slow, wp[:, 1], np.nan), np.where(slow, wp[:, 2], np.nan), linewidth=2.5, label="curve zones")
    ax.plot(wp[0, 1], wp[0, 2], "k>", label="s = 0")
    ax.set_aspect("equal")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"lap {summary.lap_length_m:.2f} m, {summary.laps} laps, {summary.points_used} fixes")
    kappa = fig.add_subplot(grid[0, 1])
    kappa.plot(wp[:, 0], wp[:, 5])
    kappa.set_ylabel("curvature [1/m]")
    limit = fig.add_subplot(grid[1, 1], sharex=kappa)
    limit.plot(wp[:, 0], wp[:, 4])
    limit.set_ylabel("speed limit [m/s]")
    limit.set_xlabel("s [m]")
    res = fig.add_subplot(grid[2, :])
    res.hist(line.residuals_m, bins=60)
    res.set_xlabel(f"lateral residual of the used fixes [m] (rms {summary.residual_rms_m:.3f}, "
                   f"max {summary.residual_max_m:.3f})")
    for a in (kappa, limit, res):
        a.grid(True, alpha=0.3)
    fig.savefig(path)
    return path
