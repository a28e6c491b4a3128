"""Preceding-vehicle trajectory over the MPC horizon, in the ego frame (PV rear at gap_m now).

* :func:`predict_unconnected` -- MPC-U (paper eqs. for a_r, v_r, s_r): constant acceleration
  a_r(0), the speed saturated to [0, v_max]; a_r(i) = 0 once saturated. Choices: (1) in the step
  where the speed saturates, the position integrates the saturated motion exactly (the printed
  s_r(i+1) = s_r(i) + v_r(i) dt + a_r dt^2/2 would move a PV braking from 1 m/s at -5.5 m/s^2
  1.75 m *backwards*); (2) a_r is zeroed only while it pushes further into saturation, so a
  stopped PV that accelerates is predicted to drive off (the printed 0 < v_r < v_bar test would
  keep it stopped forever); (3) the cap is max(v_bar, v_r(0)) so a PV already faster than the
  ego's limit (e.g. it is in a faster zone) is not predicted to brake instantly.
* :func:`resample_plan` -- MPC-C (paper sec. Connected case): the PV's communicated positions
  X_r*, re-timed to the ego's sample times (linear interpolation; the received plan started
  ``now - plan.t_s`` ago), anchored to the measured gap, and extended past its end at its last
  planned speed.
"""

from __future__ import annotations

import numpy as np

from vilrt.control.interface import PvPlan


def predict_unconnected(gap_m: float, v_mps: float, a_mps2: float, v_max_mps: float,
                        dt_s: float, out: np.ndarray) -> np.ndarray:
    """s_r(i), i = 0..len(out)-1, under the MPC-U prediction; written into ``out``."""
    v_cap = max(v_max_mps, v_mps)
    s, v = gap_m, v_mps
    out[0] = s
    a = a_mps2
    for i in range(1, out.shape[0]):
        if (v <= 0.0 and a <= 0.0) or (v >= v_cap and a >= 0.0):
            a = 0.0
        v_next = v + a * dt_s
        if a != 0.0 and not 0.0 <= v_next <= v_cap:        # saturates within this step
            v_sat = 0.0 if v_next < 0.0 else v_cap
            t_sat = (v_sat - v) / a
            s += 0.5 * (v + v_sat) * t_sat + v_sat * (dt_s - t_sat)
            v, a = v_sat, 0.0
        else:
            s += v * dt_s + 0.5 * a * dt_s * dt_s           # paper eq. s_r(i+1)
            v = v_next
        out[i] = s
    return out


def resample_plan(plan: PvPlan, now_s: float, gap_m: float, dt_s: float,
                  out: np.ndarray) -> np.ndarray:
    """s_r(i) = gap + X_r*(now + i dt) - X_r*(now), i = 0..len(out)-1; written into ``out``."""
    n_plan = plan.s_m.shape[0]
    t_plan = plan.t_s + plan.dt_s * np.arange(n_plan)
    t_q = now_s + dt_s * np.arange(out.shape[0])
    t_end = t_plan[-1]
    inside = np.interp(np.minimum(t_q, t_end), t_plan, plan.s_m)
    beyond = np.maximum(t_q - t_end, 0.0) * plan.v_mps[-1]
    np.add(inside, beyond, out=out)
    out += gap_m - out[0]
    return out
