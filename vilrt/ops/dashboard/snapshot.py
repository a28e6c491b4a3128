"""What one dashboard frame shows: copies of the newest record of each topic it reads."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from vilrt.msgs.topics import EGO, ENERGY, ESTOP, INS, LOWLEVEL_STATUS, PLAN, RTK, SIM_SERVER, SURROUNDINGS
from vilrt.ops.attach import Instance, ProcessRow
from vilrt.shm.instance import NoInstance, read_manifest


@dataclass
class Snapshot:
    """Everything one frame shows: copies of the newest records (None: never written)."""

    namespace: str
    clock_mode: str
    processes: list[ProcessRow]
    estop: np.void | None = None
    ego: np.void | None = None
    plan: np.void | None = None
    surroundings: np.void | None = None
    energy: np.void | None = None
    server: np.void | None = None
    now_ns: int = 0  # the instance's clock: monotonic, or in lock-step the newest e-stop record
    uptime_s: float | None = None
    notice: str = ""  # outcome of the operator's last key, shown on the key line
    quit_label: str = "quit"
    rtk: np.void | None = None
    ins: np.void | None = None
    status: np.void | None = None  # lowlevel.status


def read_snapshot(inst: Instance) -> Snapshot:
    """One frame's data; topics absent from the instance count as never written."""
    records = {}
    for spec in (ESTOP, EGO, LOWLEVEL_STATUS, PLAN, SURROUNDINGS, ENERGY, SIM_SERVER, RTK, INS):
        try:
            rec = inst.reader(spec.name).latest()
        except (KeyError, NoInstance):
            rec = None
        records[spec.name] = None if rec is None else rec.copy()
    estop = records[ESTOP.name]
    now_ns = inst.now_ns(estop)
    processes = [_starting(r) for r in inst.processes()]
    return Snapshot(inst.ns.name, inst.manifest.clock_mode, processes, estop, records[EGO.name], records[PLAN.name],
                    records[SURROUNDINGS.name], records[ENERGY.name], records[SIM_SERVER.name],
                    now_ns, time.time() - inst.manifest.started_unix_ns * 1e-9,
                    rtk=records[RTK.name], ins=records[INS.name], status=records[LOWLEVEL_STATUS.name])


def _starting(row: ProcessRow) -> ProcessRow:
    """A running process without a rate measurement yet (its first second, e.g. after a restart)
    as 'starting', not running at 0.0 Hz."""
    return replace(row, state="starting") if row.state == "running" and row.rate_hz == 0.0 else row


def instance_alive(inst: Instance) -> bool:
    """The attached instance still runs (the same supervisor, not a successor under its name)."""
    try:
        return read_manifest(inst.ns) == inst.manifest
    except NoInstance:
        return False
