"""The one interface shared by all high-level car-following controllers.

Every controller (MPC-U, MPC-C, IDM, Wiedemann 99) is built for a control period ``dt_s`` given by
its caller -- the planner process's period from its rate in the stack table (`vilrt.core.stack`),
the simulation server's step for its CAVs; ``v_d = v + a_d * dt_s`` -- and called once per period:

    cmd = controller.step(ego, pv, limits)

* ``ego``    -- :class:`EgoState`, the ego's own speed/acceleration and the time of the sample.
* ``pv``     -- :class:`PvInfo` or ``None`` when there is no preceding vehicle (free road).
* ``limits`` -- :class:`SpeedLimitAhead`, the current road speed limit and the next change ahead.

It returns a :class:`Command`: the desired acceleration ``a_d_mps2`` (u(0) of the paper), the
desired speed ``v_d_mps`` for the low-level controller, the planned trajectory X* over the
horizon (fixed-size arrays of ``PLAN_LEN`` samples spaced ``plan_dt_s``, sample 0 = now; the MPC
sends it to followers over V2V), status ``flags``, solver status, iterations and solve time.

``step`` never raises on bad data: NaN or negative values, a missing PV or a stale V2V plan set a
:class:`Flag` and produce a safe command. Exceptions are only raised for programming errors
(wrong types) and at construction time.

Coordinates: positions in a plan are metres along the road in the ego's frame at the time of the
sample -- the ego's front bumper is at 0, the PV's rear bumper at ``pv.gap_m``. Times are seconds
on the caller's clock (monotonic or simulated; only differences are used).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vilrt.msgs.enums import PLAN_LEN
from vilrt.msgs.enums import PlanFlag as Flag  # the controllers' name for planner.plan.flags

#: Spacing of the planned trajectory samples [s] (paper Table mpc, Delta t_h).
PLAN_DT_S = 1.0


#: Flags that mean "the command is a fallback, not the controller's nominal output".
FALLBACK_FLAGS = Flag.FALLBACK_SHIFTED | Flag.FALLBACK_BRAKE


def control_period_s(dt_s: float) -> float:
    """``dt_s`` checked as a control period (finite, > 0); ValueError otherwise."""
    if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"control period dt_s must be a finite number > 0 s, got {dt_s!r}")
    return float(dt_s)

@dataclass(slots=True)
class EgoState:
    """Ego vehicle state at time ``t_s``: speed [m/s] and actual acceleration [m/s^2]."""

    t_s: float
    v_mps: float
    a_mps2: float = 0.0


@dataclass(slots=True)
class PvPlan:
    """A connected PV's planned trajectory X_r* as received over V2V (paper sec. MPC-C).

    ``t_s`` is the time of sample 0 on the receiver's clock; samples are ``dt_s`` apart.
    ``s_m`` are positions in any frame fixed along the road (only differences are used: the plan
    is anchored to the measured gap), ``v_mps`` the planned speeds.
    """

    t_s: float
    dt_s: float
    s_m: np.ndarray
    v_mps: np.ndarray


@dataclass(slots=True)
class PvInfo:
    """Preceding vehicle as measured (radar or simulation): bumper-to-bumper gap, speed, accel."""

    gap_m: float
    v_mps: float
    a_mps2: float = 0.0
    plan: PvPlan | None = None


@dataclass(slots=True)
class SpeedLimitAhead:
    """Road speed limit now and the next change ahead (paper sec. Speed limit control logic).

    ``v_next_mps`` applies from ``distance_m`` ahead of the ego's front bumper; use
    ``distance_m = inf`` (the default) when no change is known.
    """

    v_now_mps: float
    v_next_mps: float = math.nan
    distance_m: float = math.inf


def _zeros() -> np.ndarray:
    return np.zeros(PLAN_LEN)


@dataclass(slots=True)
class Command:
    """Output of one controller step (see module docstring)."""

    a_d_mps2: float
    v_d_mps: float
    plan_s_m: np.ndarray = field(default_factory=_zeros)
    plan_v_mps: np.ndarray = field(default_factory=_zeros)
    plan_a_mps2: np.ndarray = field(default_factory=_zeros)
    plan_dt_s: float = PLAN_DT_S
    flags: Flag = Flag.NONE
    solver_status: str = ""     # PIQP status name for the MPC, "" for rule-based controllers
    iterations: int = 0
    solve_time_s: float = 0.0   # problem update + solve wall time (0 for rule-based controllers)
    mode: str = ""              # controller regime: "mpc_u"/"mpc_c", IDM "idm", W99 "A"/"B"/"f"/"w"
    collision_slack_m: float = 0.0  # MPC epsilon_1: how far the collision constraint was relaxed


class Controller(Protocol):
    """What the planner calls. Implementations keep their own small state (previous plan etc.)."""

    def step(self, ego: EgoState, pv: PvInfo | None, limits: SpeedLimitAhead) -> Command: ...

    def reset(self) -> None: ...


#: Plausibility bounds for inputs: anything beyond is treated as a bad value, not physics.
MAX_SPEED_MPS = 100.0
MAX_ABS_ACCEL_MPS2 = 30.0
MAX_GAP_M = 1e4             # beyond any sensor or simulation range
MIN_SPEED_LIMIT_MPS = 1.0


def finite(*values: float) -> bool:
    """True when every value is a finite float (cheap scalar check, no numpy)."""
    return all(math.isfinite(x) for x in values)


def sanitize_ego(ego: EgoState) -> tuple[bool, float, float, Flag]:
    """(usable, v, a, flags) for a controller.

    Unusable (-> fallback): non-finite time or speed, or speed above MAX_SPEED_MPS. Repaired and
    flagged BAD_EGO: negative speed -> 0; non-finite or implausible acceleration -> 0.
    """
    v, a = ego.v_mps, ego.a_mps2
    if not (finite(ego.t_s, v) and v <= MAX_SPEED_MPS):
        return False, 0.0, 0.0, Flag.BAD_EGO
    flags = Flag.NONE
    if v < 0.0:
        v, flags = 0.0, Flag.BAD_EGO
    if not (math.isfinite(a) and abs(a) <= MAX_ABS_ACCEL_MPS2):
        a, flags = 0.0, Flag.BAD_EGO
    return True, v, a, flags


def sanitize_pv(pv: PvInfo) -> tuple[PvInfo | None, Flag]:
    """(pv or None if unusable, flags). Unusable: non-finite or implausible gap or speed.

    Repaired and flagged BAD_PV: negative speed -> 0, bad acceleration -> 0 (plan kept as is;
    MPC-C checks it separately).
    """
    if not (finite(pv.gap_m, pv.v_mps) and pv.v_mps <= MAX_SPEED_MPS and pv.gap_m <= MAX_GAP_M):
        return None, Flag.BAD_PV
    if pv.v_mps >= 0.0 and math.isfinite(pv.a_mps2) and abs(pv.a_mps2) <= MAX_ABS_ACCEL_MPS2:
        return pv, Flag.NONE
    a = pv.a_mps2 if math.isfinite(pv.a_mps2) and abs(pv.a_mps2) <= MAX_ABS_ACCEL_MPS2 else 0.0
    return PvInfo(pv.gap_m, max(pv.v_mps, 0.0), a, pv.plan), Flag.BAD_PV


def limits_usable(limits: SpeedLimitAhead) -> bool:
    """Limits within [MIN_SPEED_LIMIT, MAX_SPEED]; a known change (finite distance) needs a
    valid next limit; the distance may be +inf (no change known) but not NaN."""
    if not MIN_SPEED_LIMIT_MPS <= limits.v_now_mps <= MAX_SPEED_MPS:
        return False
    if math.isnan(limits.distance_m):
        return False
    return (not math.isfinite(limits.distance_m)
            or MIN_SPEED_LIMIT_MPS <= limits.v_next_mps <= MAX_SPEED_MPS)


def rollout_plan(v_mps: float, a_d_mps2: float, v_cap_mps: float, out: Command) -> Command:
    """Fill ``out``'s plan with a constant-acceleration rollout, speed clipped to [0, v_cap].

    Used by the rule-based controllers (IDM, W99) and the bounded-braking fallback so that every
    command carries a plausible X* for followers. Positions integrate the clipped speed with the
    trapezoid rule (exact except in the one interval where the clip starts).
    """
    dt = out.plan_dt_s
    v = out.plan_v_mps
    np.multiply(_SAMPLE_INDEX, a_d_mps2 * dt, out=v)
    v += v_mps
    np.clip(v, 0.0, max(v_cap_mps, v_mps), out=v)
    s = out.plan_s_m
    s[0] = 0.0
    np.cumsum((v[1:] + v[:-1]) * (0.5 * dt), out=s[1:])
    a = out.plan_a_mps2
    a[:-1] = np.diff(v) / dt
    a[-1] = a[-2]
    return out


_SAMPLE_INDEX = np.arange(PLAN_LEN, dtype=float)


def plan_for_followers(cmd: Command, t_s: float) -> PvPlan:
    """The V2V message content of a command computed at ``t_s``: X* as a follower's PvPlan.

    Positions stay in the sender's frame (0 = its front bumper at t_s); the receiver anchors them
    to its measured gap, so the frame offset does not matter. Arrays are copied.
    """
    return PvPlan(t_s=t_s, dt_s=cmd.plan_dt_s, s_m=cmd.plan_s_m.copy(), v_mps=cmd.plan_v_mps.copy())
