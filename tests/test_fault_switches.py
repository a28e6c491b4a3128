"""Fault switches: set / clear are atomic, so processes that switch different faults at once never
undo each other's bits."""

import multiprocessing as mp

from vilrt.core import faults
from vilrt.core.faults import Fault, FaultSwitches
from vilrt.shm.namespace import Namespace

ROUNDS = 20_000


def toggle(namespace: str, fault: int, start, results) -> None:
    """Set and clear one fault `ROUNDS` times; count the times its own bit was not as it left it."""
    switches, own = FaultSwitches(Namespace(namespace)), Fault(fault)
    start.wait()
    wrong = 0
    for _ in range(ROUNDS):
        switches.set(own)
        wrong += not switches.active() & own
        switches.clear(own)
        wrong += bool(switches.active() & own)
    results.put(wrong)


def test_two_processes_switching_different_faults_never_lose_a_bit(ns):
    faults.create(ns)
    ctx = mp.get_context("spawn")
    start, results = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=toggle, args=(ns.name, int(f), start, results)) for f in (Fault.NAN_INS, Fault.NAN_RTK)]
    for p in procs:
        p.start()
    wrong = [results.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(30)
    assert wrong == [0, 0]
    assert FaultSwitches(ns).active() == Fault(0)


def test_clear_keeps_the_other_bits(ns):
    faults.create(ns)
    switches = FaultSwitches(ns)
    switches.set(Fault.NAN_INS | Fault.CAN_CUT)
    switches.clear(Fault.NAN_INS)
    assert switches.active() == Fault.CAN_CUT
