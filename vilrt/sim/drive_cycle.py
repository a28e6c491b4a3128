"""Drive-cycle world: one preceding vehicle (PV) driving a modified EPA cycle (paper section
"Modified EPA drive cycle experiments", Fig. VILDriveCycles).

The PV's speed is the EPA cycle (shipped in ``vilrt/data/cycles``), scaled to the track
(US06 x 0.6; UDDS x 0.85, see ``DriveCycleParams.udds_scale``), looped, and capped near the
U-turns by the paper's speed-limit logic (section "Speed limit control logic"):

    v(t)   = min(v_cycle(t), v_cap(s(t))),    s(t + dt) = s(t) + v(t) dt
    v_cap  = v1                                   inside a U-turn zone
           = sqrt(v1^2 + 2 |a_c| d_entry)         before it (eq. vdv, a_c = -2.0 m/s^2)
           = sqrt(v1^2 + 2 a_exit d_exit)         after it

so the PV brakes at a_c into the U-turn, holds 7.0 m/s through it and accelerates out at a_exit
until it meets the cycle again.  The paper says "similar logic" without the exit rule; its
figure data shows a constant ~1.5 m/s^2 climb out of every U-turn, which is what a_exit is.
Because the PV ignores the ego, its trajectory is computed ahead of the world (one cycle period
at a time, :class:`PvTrajectory`) from when the PV starts (d_min ahead of the first ego) until
``laps`` laps plus one plan horizon are driven; stepping is then an array lookup, and the PV's future
positions over the MPC-C horizon (its V2V plan, "a priori knowledge of the PV position") are read
from the same arrays.

``PAPER_PV_START_BEFORE_UTURN_M`` is where the paper's PV started relative to the first U-turn
(fitted to the figure data together with the track's zone lengths); tests start the PV there to
reproduce the paper's curves, whose time axis is offset by ``PAPER_FIGURE_TIME_OFFSET_S``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vilrt.sim.params import DriveCycleParams
from vilrt.sim.world import FINISH_MARGIN_M, EgoLaps, Neighbour, Plan, VehicleType
from vilrt.track import Track

CYCLE_DIR = Path(__file__).resolve().parent.parent / "data" / "cycles"
PAPER_PV_START_BEFORE_UTURN_M = 1302.5
PAPER_FIGURE_TIME_OFFSET_S = 28.0


def load_cycle(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(time [s], speed [m/s]) of a shipped EPA cycle ("us06" or "udds")."""
    path = CYCLE_DIR / f"{name.lower()}.csv"
    if not path.is_file():
        raise ValueError(f"unknown drive cycle {name!r}: no {path}")
    data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=(0, 1))
    return data[:, 0], data[:, 1]


def cycle_scale(p: DriveCycleParams) -> float:
    return {"us06": p.us06_scale, "udds": p.udds_scale}[p.cycle.lower()]


def uturn_speed_cap(track: Track, s_m: float, decel_mps2: float, exit_accel_mps2: float) -> float:
    """Speed cap at along-track position ``s_m`` from the U-turn zones (eq. vdv)."""
    s = track.wrap(s_m)
    v1 = track.speed_limit_mps.min()
    lap = track.lap_length_m
    d_entry = d_exit = math.inf
    for entry, exit_ in track.uturns:
        if entry <= s < exit_:
            return float(v1)
        d_entry = min(d_entry, (entry - s) % lap)
        d_exit = min(d_exit, (s - exit_) % lap)
    return math.sqrt(min(v1 * v1 + 2.0 * decel_mps2 * d_entry, v1 * v1 + 2.0 * exit_accel_mps2 * d_exit))


class PvTrajectory:
    """The PV's trajectory (t, s, v, a) on a ``dt_s`` grid from rest at ``pv_start_s_m``, computed
    one cycle period at a time as far as it is asked for (:meth:`cover`): a long run (a soak's
    hundreds of laps) computes and holds what the world reached, and no lock-step turn computes
    more than one period. It ends (``finished``) once ``laps`` laps plus one plan horizon are
    driven, or after ``duration_s``. ``a`` is ``np.gradient(v)`` of the whole trajectory (its
    last sample one-sided until the next block is known).
    """

    def __init__(self, p: DriveCycleParams, track: Track, pv_start_s_m: float, duration_s: float | None = None):
        self.p, self.track, self.duration_s = p, track, duration_s
        self._cyc_t, self._cyc_v = load_cycle(p.cycle)
        self._period = float(self._cyc_t[-1])
        self._scale = cycle_scale(p)
        self._start = self._pos = pv_start_s_m
        self._target_m = p.laps * track.lap_length_m
        self._horizon_s = p.plan_horizon_steps * p.plan_step_s
        self._max_steps = int(math.ceil((duration_s if duration_s is not None else 20 * p.laps * self._period)
                                        / p.dt_s)) + 1
        self._block = max(1, int(math.ceil(self._period / p.dt_s)))
        self._done_at: float | None = None
        self._buf = np.empty((4, 0))  # rows t, s, v, a; capacity doubles
        self.n = 0
        self.finished = False

    @property
    def period_s(self) -> float:
        """One pass of the (looped) cycle [s]."""
        return self._period

    def distance_at(self, tau_s: float) -> float | None:
        """How far the PV has driven [m] at trajectory time ``tau_s``; None while the trajectory
        does not reach it yet (or never will: it ended before)."""
        if self.n == 0 or self._buf[0, self.n - 1] < tau_s:
            return None
        return float(np.interp(tau_s, self.t, self.s)) - self._start

    @property
    def t(self) -> np.ndarray:
        return self._buf[0, :self.n]

    @property
    def s(self) -> np.ndarray:
        return self._buf[1, :self.n]

    @property
    def v(self) -> np.ndarray:
        return self._buf[2, :self.n]

    @property
    def a(self) -> np.ndarray:
        return self._buf[3, :self.n]

    def cover(self, tau_s: float) -> None:
        """Compute until two samples lie beyond `tau_s` (the interpolation's right sample then has
        its final ``a``) or the trajectory ends."""
        while not self.finished and (self.n < 3 or self._buf[0, self.n - 2] <= tau_s):
            self._extend()

    def _extend(self) -> None:
        p, n0 = self.p, self.n
        t = np.arange(n0, min(n0 + self._block, self._max_steps)) * p.dt_s
        v_cycle = self._scale * np.interp(t % self._period, self._cyc_t, self._cyc_v)
        s = np.empty(t.size)
        v = np.empty(t.size)
        pos = self._pos
        for k in range(t.size):
            s[k] = pos
            v[k] = min(v_cycle[k], uturn_speed_cap(self.track, pos, p.uturn_decel_mps2, p.uturn_exit_accel_mps2))
            pos += v[k] * p.dt_s
            if self.duration_s is None:
                if self._done_at is None and pos - self._start >= self._target_m:
                    self._done_at = t[k]
                if self._done_at is not None and t[k] >= self._done_at + self._horizon_s:
                    t, s, v, self.finished = t[:k + 1], s[:k + 1], v[:k + 1], True
                    break
        self._pos = pos
        n = n0 + t.size
        if n >= self._max_steps:
            self.finished = True
        if n > self._buf.shape[1]:
            grown = np.empty((4, max(n, 2 * self._buf.shape[1])))
            grown[:, :n0] = self._buf[:, :n0]
            self._buf = grown
        self._buf[0, n0:n], self._buf[1, n0:n], self._buf[2, n0:n] = t, s, v
        lo = max(0, n0 - 2)  # the gradient of the samples whose neighbours changed, as np.gradient of all
        if n - lo > 1:
            self._buf[3, max(0, n0 - 1):n] = np.gradient(self._buf[2, lo:n], p.dt_s)[max(0, n0 - 1) - lo:]
        else:
            self._buf[3, :n] = 0.0
        self.n = n


def modified_cycle(p: DriveCycleParams, track: Track, pv_start_s_m: float, duration_s: float | None = None):
    """The whole PV trajectory (t, s, v, a) of :class:`PvTrajectory` (for tools and tests)."""
    traj = PvTrajectory(p, track, pv_start_s_m, duration_s)
    traj.cover(math.inf)
    return traj.t.copy(), traj.s.copy(), traj.v.copy(), traj.a.copy()


class DriveCycleWorld:
    """World of the drive-cycle experiments: the PV plus the subscribed egos."""

    def __init__(self, params: DriveCycleParams, track: Track) -> None:
        self.params = params
        self.track = track
        self.dt_s = params.dt_s
        self.time_s = 0.0
        self._egos: dict[int, tuple[float, float]] = {}  # id -> (s front bumper, v)
        self._traj: PvTrajectory | None = None
        self._t_start_s = 0.0
        self._pv_start_s = 0.0
        self.ego_laps = EgoLaps(track.lap_length_m, params.laps)
        self._passes_m: float | None = None  # how far the PV drove in its `passes` passes, once known

    # --- PV ---------------------------------------------------------------------------------
    def start_pv(self, pv_start_s_m: float) -> None:
        """Start the PV (front bumper at ``pv_start_s_m``) at the current world time."""
        self._traj = PvTrajectory(self.params, self.track, pv_start_s_m)
        self._passes_m = None
        self._t_start_s = self.time_s
        self._pv_start_s = pv_start_s_m

    def pv_state(self, t_s: float | None = None) -> tuple[float, float, float]:
        """(s, v, a) of the PV at world time ``t_s`` (default: now); at rest after the run."""
        traj = self._traj
        tau = (self.time_s if t_s is None else t_s) - self._t_start_s
        traj.cover(tau)
        t, s, v, a = traj.t, traj.s, traj.v, traj.a
        if tau >= t[-1]:
            return float(s[-1]), 0.0, 0.0
        k = min(int(tau / self.dt_s), len(t) - 2)
        u = (tau - t[k]) / self.dt_s
        return (float(s[k] + u * (s[k + 1] - s[k])), float(v[k] + u * (v[k + 1] - v[k])),
                float(a[k] + u * (a[k + 1] - a[k])))

    @property
    def pv_distance_m(self) -> float:
        return 0.0 if self._traj is None else self.pv_state()[0] - self._pv_start_s

    @property
    def laps_completed(self) -> int:
        return int(self.pv_distance_m // self.track.lap_length_m)

    @property
    def finished(self) -> bool:
        """The ego drove as far as the PV in its ``passes`` passes of the cycle (plus
        ``FINISH_MARGIN_M``), or its ``laps`` laps, whichever came first."""
        return self.ego_laps.finished or self._passes_driven()

    def _passes_driven(self) -> bool:
        if self._passes_m is None:
            if self.params.passes == 0 or self._traj is None:
                return False
            # known once the trajectory, always computed ahead of the world, gets there
            self._passes_m = self._traj.distance_at(self.params.passes * self._traj.period_s)
            if self._passes_m is None:
                return False
        return self.ego_laps.ego_id is not None and self.ego_laps.driven_m >= self._passes_m + FINISH_MARGIN_M

    # --- World protocol ---------------------------------------------------------------------
    def add_ego(self, ego_id: int, s_m: float, v_mps: float) -> None:
        self._egos[ego_id] = (s_m, v_mps)
        self.ego_laps.update(ego_id, s_m)
        if self._traj is None:  # paper: PV starts d_min ahead of the ego
            self.start_pv(s_m + self.params.start_gap_m + self.params.vehicle_length_m)

    def remove_ego(self, ego_id: int) -> None:
        self._egos.pop(ego_id, None)

    def set_ego_state(self, ego_id: int, s_m: float, v_mps: float) -> None:
        if ego_id in self._egos:
            self._egos[ego_id] = (s_m, v_mps)
            self.ego_laps.update(ego_id, s_m)

    def set_ego_plan(self, ego_id: int, plan: Plan) -> None:
        """The drive-cycle PV does not react to the ego: plans are accepted and ignored."""

    def step(self) -> None:
        self.time_s += self.dt_s

    def neighbours(self, ego_id: int, max_count: int) -> tuple[bool, list[Neighbour]]:
        """The PV and the other egos ahead of ``ego_id``, nearest first (unwrapped positions)."""
        if ego_id not in self._egos or self._traj is None:
            return False, []
        s_ego, _ = self._egos[ego_id]
        s_pv, v_pv, a_pv = self.pv_state()
        length = self.params.vehicle_length_m
        found = [Neighbour(self.params.pv_vehicle_id, VehicleType.DRIVE_CYCLE, s_pv - length - s_ego, v_pv, a_pv,
                           self.track.position(s_pv)[2], 0.0, a_pv < -0.5)]
        for other, (s_o, v_o) in self._egos.items():
            gap = s_o - length - s_ego
            if other != ego_id and gap > -length:
                found.append(Neighbour(other, VehicleType.EGO, gap, v_o, 0.0, self.track.position(s_o)[2]))
        found.sort(key=lambda n: n.gap_m)
        return True, found[:max_count]

    def leader_plan(self, ego_id: int) -> Plan | None:
        """The PV's future positions over the MPC-C horizon (paper: S_r communicated a priori),
        samples i = 0..N, N = plan_horizon_steps."""
        if self._traj is None:
            return None
        p = self.params
        s0 = self.pv_state()[0]
        tau = self.time_s - self._t_start_s + p.plan_step_s * np.arange(p.plan_horizon_steps + 1)
        traj = self._traj
        traj.cover(tau[-1])
        t, s, v = traj.t, traj.s, traj.v
        disp = np.interp(tau, t, s) - s0
        disp[0] = 0.0
        return Plan(p.pv_vehicle_id, self.time_s, p.plan_step_s, disp, np.interp(tau, t, v, right=0.0))

    def snapshot(self):
        if self._traj is None:
            return np.zeros(0, np.int32), np.zeros(0), np.zeros(0), np.zeros(0)
        s, v, a = self.pv_state()
        return (np.array([self.params.pv_vehicle_id], np.int32), np.array([s]), np.array([v]), np.array([a]))
