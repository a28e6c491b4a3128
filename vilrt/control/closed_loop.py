"""A controller on the paper's lag model behind a PV given as a function of time: the planner's
closed loop without the stack (10 Hz, eq. linmodel with tau_a), for tests and offline studies
(``tools/follow_offline.py``).

The PV is a pure function of time (rear-bumper position, speed, acceleration); with
``connected=True`` the PV's exact future trajectory is handed to the controller as its V2V plan
(a perfect MPC-C partner, as the paper's drive-cycle PV: "a priori knowledge of the PV
position"). Limits come from the ego's front position.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vilrt.control.interface import Command, Controller, EgoState, PvInfo, PvPlan, SpeedLimitAhead
from vilrt.control.lag_model import LagPlant

PvProfile = Callable[[float], tuple[float, float, float]]   # t -> (s_rear, v, a)
Limits = Callable[[float], SpeedLimitAhead]                   # ego front position -> limits

DT_S = 0.1


def plan_of(profile: PvProfile, t_s: float, n: int = 18) -> PvPlan:
    samples = [profile(t_s + k) for k in range(n)]
    return PvPlan(t_s=t_s, dt_s=1.0, s_m=np.array([p[0] for p in samples]),
                  v_mps=np.array([p[1] for p in samples]))


@dataclass
class Trace:
    t: list[float] = field(default_factory=list)
    s: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    a: list[float] = field(default_factory=list)
    gap: list[float] = field(default_factory=list)
    cmds: list[Command] = field(default_factory=list)

    def arr(self, name: str) -> np.ndarray:
        return np.asarray(getattr(self, name))


def run(controller: Controller, t_end_s: float, *, v0_mps: float = 0.0, pv: PvProfile | None = None,
        limits: Limits = lambda s: SpeedLimitAhead(22.3), connected: bool = False,
        stop_at_s_m: float = math.inf, tau_s: float = 0.275) -> Trace:
    plant = LagPlant(tau_s, 0.0, v0_mps, 0.0)
    tr = Trace()
    t = 0.0
    while t < t_end_s and plant.s_m < stop_at_s_m:
        info = None
        if pv is not None:
            s_r, v_r, a_r = pv(t)
            info = PvInfo(gap_m=s_r - plant.s_m, v_mps=v_r, a_mps2=a_r,
                          plan=plan_of(pv, t) if connected else None)
        cmd = controller.step(EgoState(t, plant.v_mps, plant.a_mps2), info, limits(plant.s_m))
        tr.t.append(t)
        tr.s.append(plant.s_m)
        tr.v.append(plant.v_mps)
        tr.a.append(plant.a_mps2)
        tr.gap.append(info.gap_m if info is not None else math.inf)
        tr.cmds.append(cmd)
        plant.step(cmd.a_d_mps2, DT_S)
        t = round(t + DT_S, 9)
    return tr
