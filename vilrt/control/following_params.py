"""Parameters of the high-level car-following controllers (frozen dataclasses).

Defaults are the paper's values; each field cites its table. ``etc/controllers.toml`` holds the
same defaults with tables/keys mapping 1:1 onto :class:`ControllersConfig` (nested dataclass =
sub-table); the lead's ``vilrt.config`` loader builds these objects from it.
Fields marked "(vilrt)" are not in the paper: they are choices of this implementation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from vilrt.config import BRAKING_MPS2, between
# the controller names' table is the config's (experiment.controller); imported here by the command lines
from vilrt.config import CONTROLLER_SPELLINGS, PAPER_CONTROLLER_NAMES, controller_kind  # noqa: F401
from vilrt.msgs.enums import PLAN_LEN

# Ranges (`between`): weights >= 0 (a negative one makes the QP non-convex: PIQP stops at its
# iteration limit); braking bounds in BRAKING_MPS2, so a sign slip cannot make "braking" accelerate;
# time constants, headways and gaps >= 0 and at most a few times the paper's.


@dataclass(frozen=True, slots=True)
class MpcParams:
    """MPC weights, limits and model (paper Table mpc, eq. mini). Defaults: the MPC-U column."""

    # N [steps of dt_h]: the QP needs 2; the plan record holds N + 1 samples
    horizon_steps: int = between(2, PLAN_LEN - 1, 16)
    q_a: float = between(0.0, 1e9, 2050.0)         # acceleration penalty (u and a)
    q_g: float = between(0.0, 1e9, 1.0)            # gap penalty
    headway_s: float = between(0.0, 10.0, 1.3)     # T, reference headway
    ref_gap_m: float = between(0.0, 100.0, 2.0)    # d_r, reference gap
    min_gap_m: float = between(0.0, 100.0, 2.0)    # d_min (underline d), minimum gap
    rho: tuple[float, ...] = between(0.0, 1e12, (1e6, 5e5, 5e5, 1e6))  # slack penalties rho_1..rho_4
    accel_slope: tuple[float, ...] = (0.285, -0.121)   # m_1, m_2 [1/s]
    accel_intercept: tuple[float, ...] = between(0.0, 20.0, (2.00, 4.83))  # b_1, b_2 [m/s^2]: the car's acceleration at v = 0
    u_min_mps2: float = between(*BRAKING_MPS2, -5.5)  # underline u, hard braking limit
    tau_a_s: float = between(0.01, 10.0, 0.275)    # acceleration lag tau_a (eq. linmodel)
    dt_h_s: float = between(0.01, 10.0, 1.0)       # discretisation step Delta t_h
    free_road_gap_m: float = between(1.0, 10_000.0, 150.0)  # (vilrt) virtual PV distance with no PV
    fallback_plan_max_age_s: float = between(0.0, 60.0, 3.0)  # (vilrt) max age of a plan reused as fallback
    backend: str = "dense"                         # (vilrt) PIQP "dense" or "sparse" (measured)
    max_iter: int = between(1, 100_000, 100)       # (vilrt) PIQP iteration limit
    eps_abs: float = between(1e-12, 1.0, 1e-6)     # (vilrt) PIQP abs. tolerance (also duality gap)
    eps_rel: float = between(0.0, 1.0, 1e-7)       # (vilrt) PIQP rel. tolerance (also duality gap)


def _mpc_c_defaults() -> MpcParams:
    """Paper Table mpc, MPC-C column."""
    return MpcParams(horizon_steps=17, q_a=4000.0, headway_s=0.0, ref_gap_m=6.0)


@dataclass(frozen=True, slots=True)
class ChanceParams:
    """MPC-U chance constraint (paper eqs. for Lambda(i), s_alpha and eq. alpha)."""

    sigma_a_mps2: float = between(0.0, 10.0, 1.0)  # (vilrt choice) PV acceleration std; gives the paper's 9.4 m peak
    # probabilities: below 0.5 the buffer is negative, Phi^-1(1) is infinite
    alpha_max: float = between(0.5, 0.999_999_999, 0.99999)  # overline alpha, at t = 0
    alpha_min: float = between(0.5, 0.999_999_999, 0.5)      # underline alpha, reached at t_f
    t_f_s: float = between(0.1, 100.0, 10.0)  # t_f


@dataclass(frozen=True, slots=True)
class V2vParams:
    """MPC-C use of the PV's communicated plan (paper sec. Connected case)."""

    max_plan_age_s: float = between(0.0, 10.0, 0.5)  # (vilrt) older plans -> MPC-U for that step (V2V delay 0.1 s)


@dataclass(frozen=True, slots=True)
class SpeedLimitParams:
    """Speed limit control logic (paper sec. Speed limit control logic, eqs. vdv, deltas)."""

    a_c_mps2: float = between(*BRAKING_MPS2, -2.0)  # comfortable approach deceleration a_c
    lead_time_s: float = between(0.0, 10.0, 0.375)  # (vilrt) IDM/W99 anticipation: tau_a + one 0.1 s control period
    mpc_anticipation_s: float = between(0.0, 10.0, 0.0)  # (vilrt) MPC: a slower zone seen this much earlier; 0: paper's s~(i)
    mpc_margin_mps: float = between(0.0, 10.0, 0.0)  # (vilrt) MPC: a bound lowered for a slower zone tightened by this; paper 0


@dataclass(frozen=True, slots=True)
class IdmParams:
    """Intelligent driver model (paper eq. idm, Table idm). v_0 = the road speed limit."""

    a0_mps2: float = between(0.1, 10.0, 1.52)   # maximum acceleration (> 0: s* divides by sqrt(a0 b0))
    b0_mps2: float = between(0.1, 10.0, 3.24)   # comfortable deceleration, a magnitude (> 0)
    headway_s: float = between(0.0, 10.0, 1.02)  # T
    s0_m: float = between(0.0, 100.0, 10.0)      # standstill distance
    delta: float = between(0.1, 20.0, 4.0)       # acceleration exponent


@dataclass(frozen=True, slots=True)
class TargetGeneratorParams:
    """IDM-based dynamic target generator for speed-profile tests (paper sec. speed tracking)."""

    a0_mps2: float = between(0.1, 10.0, 2.0)  # +-a_0, a magnitude
    delta: float = between(0.1, 20.0, 4.0)    # exponent (as the IDM)


@dataclass(frozen=True, slots=True)
class W99Params:
    """Wiedemann 99 (paper Table wie). cc6 in the table's number; applied as cc6 * 1e-4."""

    cc0_m: float = between(0.0, 100.0, 3.00)      # standstill gap
    cc1_s: float = between(0.0, 10.0, 1.35)       # desired headway (mean)
    cc2_m: float = between(0.0, 100.0, 8.00)      # following oscillation amplitude
    cc3: float = between(-100.0, 0.0, -8.00)      # distance threshold (entering following) [s]
    cc4_mps: float = between(-10.0, 0.0, -0.35)   # negative speed-difference threshold
    cc5_mps: float = between(0.0, 10.0, 0.35)     # positive speed-difference threshold
    cc6: float = between(0.0, 1000.0, 11.4)       # speed perception threshold [1e-4 1/(m s)]
    cc7_mps2: float = between(0.0, 10.0, 0.25)    # acceleration oscillation amplitude
    cc8_mps2: float = between(0.1, 10.0, 3.50)    # maximum acceleration at 0 km/h
    cc9_mps2: float = between(0.1, 10.0, 1.50)    # maximum acceleration at 80 km/h
    driver_x: float = between(0.0, 1.0, 0.35)     # per-driver random variable X (table: 0.35 in the experiments)
    comfort_decel_mps2: float = between(0.1, 10.0, 3.5)  # (vilrt) braking bound (a magnitude) unless a collision is imminent


@dataclass(frozen=True, slots=True)
class ControllersConfig:
    """Everything the planner needs to build the configured controller (see controllers.py)."""

    fallback_decel_mps2: float = between(*BRAKING_MPS2, -3.0)  # (vilrt) bounded braking when inputs/plans are unusable
    u_min_mps2: float = between(*BRAKING_MPS2, -5.5)  # hardware braking limit for IDM/W99 (Table mpc, underline u)
    mpc_u: MpcParams = field(default_factory=MpcParams)
    mpc_c: MpcParams = field(default_factory=_mpc_c_defaults)
    chance: ChanceParams = field(default_factory=ChanceParams)
    v2v: V2vParams = field(default_factory=V2vParams)
    speed_limit: SpeedLimitParams = field(default_factory=SpeedLimitParams)
    idm: IdmParams = field(default_factory=IdmParams)
    w99: W99Params = field(default_factory=W99Params)
    target_generator: TargetGeneratorParams = field(default_factory=TargetGeneratorParams)
