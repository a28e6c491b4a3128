"""Build the configured high-level controller (the planner's is ``experiment.controller``).

    from vilrt.control.controllers import build_controller
    ctl = build_controller(cfg, "mpc_u", dt_s=period)  # cfg: ControllersConfig (etc/controllers.toml)
    cmd = ctl.step(ego, pv, limits)              # see vilrt.control.interface

Kinds: "mpc_u" (paper MPC-U), "mpc_c" (MPC-C, falls back to MPC-U per step without a fresh V2V
plan), "idm" (IDM baseline), "w99" (Wiedemann 99 baseline). Each call builds an independent
controller with its own state (one per simulated vehicle in the simulation server). ``dt_s`` is
the control period (``v_d = v + a_d * dt_s``), the caller's: the planner's from its rate in the
stack table, the simulation server's step for its CAVs; it is not a controllers.toml key.
"""

from __future__ import annotations

from collections.abc import Callable

from vilrt.control.following_params import ControllersConfig
from vilrt.control.idm import IdmController
from vilrt.control.interface import Controller
from vilrt.control.mpc import MpcController
from vilrt.control.w99 import W99Controller

BUILDERS: dict[str, Callable[..., Controller]] = {  # (cfg, *, dt_s) -> controller
    "mpc_u": lambda cfg, *, dt_s: MpcController(cfg, "u", dt_s=dt_s),
    "mpc_c": lambda cfg, *, dt_s: MpcController(cfg, "c", dt_s=dt_s),
    "idm": IdmController,
    "w99": W99Controller,
}


def build_controller(cfg: ControllersConfig, kind: str, *, dt_s: float) -> Controller:
    """A new controller of ``kind`` for the control period ``dt_s``; ValueError for an unknown
    kind or a period that is not a finite number > 0."""
    try:
        builder = BUILDERS[kind]
    except KeyError:
        raise ValueError(f"unknown controller kind {kind!r}; expected one of {sorted(BUILDERS)}") from None
    return builder(cfg, dt_s=dt_s)
