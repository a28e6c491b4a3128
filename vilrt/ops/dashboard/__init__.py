"""The operator's terminal dashboard (`vilrt dash`, and the default view of `vilrt start`).

It attaches to a running instance through shared memory exactly like `vilrt status`: it only
opens readers and takes the newest record of each topic (`RingReader.latest`), so any number of
dashboards may attach and none ever slows a loop down. It is not read-only: its `e` and `r` keys
send the supervisor e-stop and reset commands (`vilrt.core.estop`). It refreshes at `REFRESH_HZ`.

Panels (all from the topic table, `vilrt.msgs.topics`):
- e-stop: state, reason, source and how long ago it latched (a red banner when latched);
- processes: state, measured/nominal rate, wake latency p99, overruns, restarts, heartbeat age
  (a running process without a rate measurement yet, its first second after a (re)start, is
  shown 'starting', not running at 0.0 Hz);
- vehicle (`ego.state`, `sim.surroundings`): speed (a negative one above -0.05 m/s, standstill
  noise, as 0.00), acceleration, PV gap, time headway (gap / v, '-' below
  `HEADWAY_MIN_SPEED_MPS`, as the paper discards v < 0.1 m/s), the low-level mode;
- controller (`planner.plan`): controller, its mode, decoded `Flag` bits, the plan's a_d / v_d
  (dim and "not applied: e-stop" while the e-stop is latched or the low level is in ESTOP_STOP),
  solver status, iterations and solve time ('-' when it has not solved);
- energy and link (`energy`, `sim.surroundings`, `sim.server`): fuel [L] for the ICEV or
  battery energy [kWh] for the EV, surroundings freshness and age, clock offset, one-way delay
  ('-' before the first Sim2V), drops, simulation time;
- sensors (`sensors.rtk`, `sensors.ins`): RTK fix type (and "LOST" while the fix-loss e-stop
  flag is set), satellites used, age of the corrections, position std East/North, the age of
  the newest RTK and INS records, the INS's speed and heading std;
- a key help line: `e` latches the e-stop, `r` asks for a reset (the line then shows the
  supervisor's answer: accepted, refused with its reason, or no answer within `RESET_ANSWER_S`),
  `q` quits (in `vilrt start`: stops the instance).

Degradation (deliberate choices):
- a value that is missing (topic never written, e.g. under the demo config), NaN or infinite is
  shown as '-';
- the frame always fits the terminal: every line is cropped with an ellipsis instead of wrapping;
  when the height is short, blocks fall back to their one-line forms, lowest priority first
  (sensors, link/energy, controller, vehicle, process table, e-stop banner), and only when all are
  one-line are they dropped in the same order (the title after the panels); the energy & link
  line leads with the simulation time and link age, the sensors line with the RTK fix and its
  age, so 80x24 keeps the title, the e-stop banner, the process table and both, latched or not;
- a dumb terminal (`TERM=dumb`) or an output that is no terminal (a file, a pipe) gets whole
  plain frames, one after the other, at `DUMB_REFRESH_HZ`;
- colour follows rich's detection (`NO_COLOR`, `TERM=dumb`, not a terminal); without colour the
  latched e-stop is still unmistakable (capitals, reverse video where supported);
- the vehicle is taken to be an EV when the `energy` record carries battery energy (any of
  discharge, regen or power non-zero), otherwise fuel is shown;
- an instance that stops (or is replaced by a new one under the same namespace) ends the
  dashboard with "instance stopped" and exit status 0.
"""

from vilrt.ops.dashboard.app import DUMB_REFRESH_HZ, REFRESH_HZ, RESET_ANSWER_S, Dashboard, run_dash
from vilrt.ops.dashboard.panels import (FIX_NAMES, HEADWAY_MIN_SPEED_MPS, PANEL_WIDTH, PANELS_PER_ROW, SIDE_PANELS,
                                        SidePanel, estop_full, flag_names, header_line, headway_s, key_line, render)
from vilrt.ops.dashboard.snapshot import Snapshot, instance_alive, read_snapshot

__all__ = ["DUMB_REFRESH_HZ", "FIX_NAMES", "HEADWAY_MIN_SPEED_MPS", "PANELS_PER_ROW", "PANEL_WIDTH", "REFRESH_HZ",
           "RESET_ANSWER_S", "SIDE_PANELS", "Dashboard", "SidePanel", "Snapshot", "estop_full", "flag_names",
           "header_line", "headway_s", "instance_alive", "key_line", "read_snapshot", "render", "run_dash"]
