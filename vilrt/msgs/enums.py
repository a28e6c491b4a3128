"""Every enum and bit set that appears in a topic record, and the plan length of the records.

The record dtypes are in `vilrt.msgs.topics`, which imports this module; the modules that produce a
value (the loop, the supervisor, the low level, the controllers, the GNSS decoders, the pedal
controller) import it from here, and a reader decodes a record with nothing but this module (the
dashboard, reports, tools): no CAN, control or process code is imported with it.
"""

from __future__ import annotations

import enum

#: Samples in every planned trajectory (`planner.plan`, the V2V plan in `sim.surroundings`):
#: N + 1 for the longest horizon of the paper (MPC-C, N = 17).
PLAN_LEN = 18


class LoopState(enum.IntEnum):
    """`health.<process>.state`: the phase of a process's fixed-rate loop."""

    STARTING = 0
    RUNNING = 1
    STOPPING = 2
    STOPPED = 3
    FAILED = 4


class ProcState(enum.IntEnum):
    """`sup.<process>.state`: the supervisor's view of a process."""

    STOPPED = 0
    STARTING = 1
    RUNNING = 2
    BACKOFF = 3  # waiting to be restarted
    FAILED = 4  # exited and will not be restarted


class LowLevelMode(enum.IntEnum):
    """`ego.state.mode`: what the low level is following."""

    NORMAL = 0
    NO_PLAN = 1  # plan missing or stale: bounded fallback braking
    ESTOP_STOP = 2  # e-stop latched: controlled stop


class StaleSensor(enum.IntFlag):
    """`ego.state.stale_sensors`: the estimator's inputs that are too old."""

    INS_ACCEL = 1
    INS_SPEED = 2
    RTK = 4


class PedalFlag(enum.IntFlag):
    """`ego.state.pedal_flags`: what the pedal controller limited or refused this cycle."""

    SATURATED = 1
    RATE_LIMITED = 2
    BAD_COMMAND = 4
    BAD_ESTIMATE = 8
    BAD_ACCEL = 16
    BAD_DT = 32
    STANDSTILL_HOLD = 64


class PlanFlag(enum.IntFlag):
    """`planner.plan.flags`: status bits of a controller's command (0 = nominal)."""

    NONE = 0
    NO_PV = enum.auto()            # no preceding vehicle: free-road driving (normal, informative)
    BAD_EGO = enum.auto()          # ego state NaN/inf or negative speed (sanitised or fallback)
    BAD_PV = enum.auto()           # PV data NaN/inf/negative: fallback command
    BAD_LIMITS = enum.auto()       # speed limit NaN/<= 0: fallback command
    PLAN_STALE = enum.auto()       # MPC-C: V2V plan missing/too old/bad -> MPC-U used this step
    SOLVER_FAILED = enum.auto()    # QP not solved to tolerance (any PIQP status but SOLVED)
    FALLBACK_SHIFTED = enum.auto() # command taken from the previous plan, shifted in time
    FALLBACK_BRAKE = enum.auto()   # bounded braking (no usable plan)
    COLLISION_SLACK = enum.auto()  # epsilon_1 > 0: the collision constraint had to be relaxed
    SPEED_SLACK = enum.auto()      # epsilon_2/epsilon_3 > 0: speed bounds relaxed
    ACCEL_SLACK = enum.auto()      # epsilon_4 > 0: acceleration-state bound relaxed
    SPEED_LIMIT_BRAKE = enum.auto()  # IDM/W99: the speed-limit switch u+ = min(u, .) is active
    NO_TRAFFIC = enum.auto()       # planner: no fresh sim.surroundings (traffic ahead unknown): fallback


class FixType(enum.IntEnum):
    """`sensors.*.fix_type`, `bench.receivers.fix_type`: position fix quality, worst to best (NMEA
    GGA quality and UBX fixType/carrSoln map here)."""

    NO_FIX = 0
    DEAD_RECKONING = 1
    SINGLE = 2  # autonomous GNSS
    DGPS = 3  # code-differential (SBAS, DGPS, PPS)
    RTK_FLOAT = 4
    RTK_FIXED = 5
