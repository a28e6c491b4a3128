"""The soak test's fault catalogue, its seeded schedule, and the verdict on each observed reaction.

Pure logic (no processes, no shared memory): `vilrt.soak.run` injects what `make_schedule` plans,
observes the stack, and asks `verdict` whether the reaction was the expected one.

Catalogue (one `FaultKind` each; times in stack seconds: simulated in lock-step, else wall):
- KILL        kill -9 a random process: the supervisor restarts it; a process whose loss the
              stack cannot drive without (the critical ones and the sim server) latches the e-stop.
- STALL       SIGSTOP a random process (not the sim server: that is LINK_OUTAGE) and leave it
              stopped: the supervisor finds it silent (lock-step: it never finishes its turn),
              kills and restarts it; the e-stop expectation is that of KILL.
- PAUSE       SIGSTOP a 10 Hz process for `PAUSE_S` of wall time, then SIGCONT: shorter than
              its heartbeat timeout (5 periods + 0.3 s), so nothing at all may happen.
- LINK_OUTAGE SIGSTOP the sim server: the link goes silent, the e-stop latches on stale
              surroundings and the supervisor restarts the server.
- BUS_OUTAGE  the CAN_CUT switch for `hold_s`: e-stop on lost actuator feedback.
- NAN_SENSORS NaN INS and RTK for `hold_s`: e-stop on "no valid state estimate".
- BAD_CAN     a burst of malformed frames (actuator ids with a wrong checksum or length,
              OBD/ISO-TP garbage, random ids): the motor driver rejects them and goes to its
              failsafe until valid commands resume; no e-stop, no restart.
- BAD_UDP     a burst of malformed datagrams to the sim server (and the simlink client when its
              port is found): drop counters rise; no e-stop, no restart.
- FORGED_V2SIM_JUMP / FORGED_SIM2V_JUMP  well-formed V2Sim (to the server, from the simlink's
              address) / Sim2V (to the simlink, from the server's address) of the real session,
              10^6 sequence numbers ahead (issue 16, attacks 1 and 2);
  FORGED_TAKEOVER  Subscriptions for the ego's vehicle id in new sessions from another port
              (attack 3); FORGED_VEHICLE  Subscriptions for vehicle ids the server does not host
              (attack 4). Each forged datagram must be counted as exactly one drop and change
              nothing else: the drop counter rises by exactly the datagrams sent (a takeover
              would drop the real traffic too, or count nothing), no e-stop, no restart.

Reaction fragments of a lost process (`LOSS_REASONS`) are chosen from the e-stop triggers that
can win the race in real time: a stalled plant can be noticed first as stale INS/RTK, a stalled
simlink as stale surroundings. Schedule choice: faults are at least `interval_s` apart (gap
uniform in [1, 1.5) x interval) and the kinds are drawn round-robin from a reshuffled catalogue,
so a short run sees every kind once before any repeats.
"""

from __future__ import annotations

import enum
import random
from collections.abc import Sequence
from dataclasses import dataclass, field

PAUSE_S = 0.3  # wall seconds a PAUSE keeps its process stopped (heartbeat timeouts >= 0.8 s at 10 Hz)
HOLD_RANGE_S = (1.0, 3.0)  # duration of BUS_OUTAGE / NAN_SENSORS
BURST_RANGE = (20, 100)  # frames or datagrams per burst
FORGED_RANGE = (1, 10)  # forged datagrams per attack
WARMUP_S = 10.0  # first fault after start-up and the e-stop rules' grace time

LOSS_REASONS: dict[str, tuple[str, ...]] = {  # process -> e-stop reason fragments its loss may latch
    "plant": ("plant", "INS", "RTK"),
    "gnss": ("gnss", "RTK"),
    "ins": ("ins", "INS"),
    "lowlevel": ("lowlevel",),
    "planner": ("planner",),
    "simlink": ("simlink", "surroundings"),
    "simserver": ("simserver", "surroundings"),
}


class FaultKind(enum.StrEnum):
    KILL = "kill"
    STALL = "stall"
    PAUSE = "pause"
    LINK_OUTAGE = "link-outage"
    BUS_OUTAGE = "bus-outage"
    NAN_SENSORS = "nan-sensors"
    BAD_CAN = "bad-can"
    BAD_UDP = "bad-udp"
    FORGED_V2SIM_JUMP = "forged-v2sim-jump"
    FORGED_SIM2V_JUMP = "forged-sim2v-jump"
    FORGED_TAKEOVER = "forged-takeover"
    FORGED_VEHICLE = "forged-vehicle"


FORGED_KINDS = (FaultKind.FORGED_V2SIM_JUMP, FaultKind.FORGED_SIM2V_JUMP, FaultKind.FORGED_TAKEOVER,
                FaultKind.FORGED_VEHICLE)


@dataclass(frozen=True, slots=True)
class PlannedFault:
    at_s: float  # stack time at which it is due
    kind: FaultKind
    target: str = ""  # process name for KILL / STALL / PAUSE / LINK_OUTAGE
    hold_s: float = 0.0  # BUS_OUTAGE / NAN_SENSORS: stack seconds; PAUSE: wall seconds
    size: int = 0  # BAD_CAN / BAD_UDP / FORGED_*: frames or datagrams
    seed: int = 0  # content of a burst


def make_schedule(seed: int, duration_s: float, interval_s: float, processes: Sequence[tuple[str, float]],
                  start_s: float = WARMUP_S, kinds: Sequence[FaultKind] = tuple(FaultKind)) -> list[PlannedFault]:
    """The faults of a soak run: due from `start_s`, at least `interval_s` apart, the last one due
    no later than `duration_s - interval_s` (time to react and recover). `processes` are
    (name, rate_hz) of the running table; kinds without a possible target are skipped."""
    if interval_s <= 0:
        raise ValueError(f"fault interval must be > 0 s, got {interval_s}")
    rng = random.Random(seed)
    names = [n for n, _ in processes]
    targets = {
        FaultKind.KILL: names,
        FaultKind.STALL: [n for n in names if n != "simserver"],
        FaultKind.PAUSE: [n for n, rate in processes if rate <= 10.0],
        FaultKind.LINK_OUTAGE: [n for n in names if n == "simserver"],
    }
    usable = [k for k in kinds if k not in targets or targets[k]]
    if not usable:
        return []
    plan, bag, t = [], [], start_s
    while t <= duration_s - interval_s:
        if not bag:
            bag = list(usable)
            rng.shuffle(bag)
        kind = bag.pop()
        target = rng.choice(targets[kind]) if kind in targets else ""
        hold = rng.uniform(*HOLD_RANGE_S) if kind in (FaultKind.BUS_OUTAGE, FaultKind.NAN_SENSORS) else 0.0
        if kind is FaultKind.PAUSE:
            hold = PAUSE_S
        size = rng.randint(*BURST_RANGE) if kind in (FaultKind.BAD_CAN, FaultKind.BAD_UDP) else 0
        if kind in FORGED_KINDS:
            size = rng.randint(*FORGED_RANGE)
        plan.append(PlannedFault(round(t, 3), kind, target, round(hold, 3), size, rng.getrandbits(32)))
        t += interval_s * rng.uniform(1.0, 1.5)
    return plan


@dataclass(frozen=True, slots=True)
class Expectation:
    estop: tuple[str, ...] | None  # None: no e-stop may latch; else one fragment must be in the reason
    restarts: tuple[str, ...] = ()  # processes the supervisor must restart (no others may restart)
    rising: tuple[tuple[str, int], ...] = ()  # (counter, minimum increase) (see `Observation.rises`)
    at_most: tuple[tuple[str, int], ...] = ()  # (counter, maximum increase)


def expectation(fault: PlannedFault, critical: frozenset[str], server_datagrams: int = 0,
                link_datagrams: int = 0) -> Expectation:
    """The reaction `fault` must get. A bad datagram must be counted as exactly one drop, so the
    drop counters must rise by at least the datagrams sent to the server / the simlink client."""
    kind = fault.kind
    if kind in (FaultKind.KILL, FaultKind.STALL, FaultKind.LINK_OUTAGE):
        estop = LOSS_REASONS.get(fault.target, (fault.target,) if fault.target in critical else None)
        return Expectation(estop, restarts=(fault.target,))
    if kind is FaultKind.BUS_OUTAGE:
        return Expectation(("actuator feedback",))
    if kind is FaultKind.NAN_SENSORS:
        return Expectation(("no valid state estimate",))
    if kind is FaultKind.BAD_CAN:
        return Expectation(None, rising=(("motor_failsafe", 1),))
    if kind is FaultKind.BAD_UDP:
        rising = (("server_drops", server_datagrams),) if server_datagrams else ()
        return Expectation(None, rising=rising + ((("link_drops", link_datagrams),) if link_datagrams else ()))
    if kind in FORGED_KINDS:
        exact = (("link_drops", link_datagrams),) if kind is FaultKind.FORGED_SIM2V_JUMP else (
            ("server_drops", server_datagrams),)
        return Expectation(None, rising=tuple((c, n) for c, n in exact if n), at_most=exact)
    return Expectation(None)  # PAUSE


@dataclass(slots=True)
class Observation:
    """What the soak saw between injecting a fault and the end of its window, and the recovery."""

    estop_reason: str | None = None  # first new latch in the window
    restarts: dict[str, int] = field(default_factory=dict)  # process -> restarts in the window
    rises: dict[str, int] = field(default_factory=dict)  # counter -> increase in the window
    reaction_s: float | None = None  # stack seconds from injection to the first reaction
    recovered: bool = True
    recovery_note: str = ""

    def describe(self) -> str:
        parts = []
        if self.estop_reason is not None:
            parts.append(f"e-stop '{self.estop_reason}'")
        parts += [f"{p} restarted x{n}" for p, n in sorted(self.restarts.items()) if n]
        parts += [f"{c} +{n}" for c, n in sorted(self.rises.items()) if n]
        return "; ".join(parts) or "nothing"


def verdict(expected: Expectation, obs: Observation) -> list[str]:
    """Every way `obs` departs from `expected` (empty: the expected reaction)."""
    problems = []
    if expected.estop is None and obs.estop_reason is not None:
        problems.append(f"unexpected e-stop '{obs.estop_reason}'")
    elif expected.estop is not None:
        if obs.estop_reason is None:
            problems.append(f"no e-stop (expected one mentioning {' / '.join(expected.estop)})")
        elif not any(f in obs.estop_reason for f in expected.estop):
            problems.append(f"e-stop reason '{obs.estop_reason}' mentions none of {' / '.join(expected.estop)}")
    for proc in expected.restarts:
        if obs.restarts.get(proc, 0) < 1:
            problems.append(f"{proc} was not restarted")
    for proc, n in sorted(obs.restarts.items()):
        if n and proc not in expected.restarts:
            problems.append(f"unexpected restart of {proc}")
    for counter, minimum in expected.rising:
        if obs.rises.get(counter, 0) < minimum:
            problems.append(f"{counter} rose by {obs.rises.get(counter, 0)} (expected >= {minimum})")
    for counter, maximum in expected.at_most:
        if obs.rises.get(counter, 0) > maximum:
            problems.append(f"{counter} rose by {obs.rises.get(counter, 0)} (expected <= {maximum}: real traffic dropped)")
    if not obs.recovered:
        problems.append(f"no recovery: {obs.recovery_note}")
    return problems


def parse_kinds(text: str) -> tuple[FaultKind, ...]:
    """'kill,bad-can' -> the catalogue subset (ValueError names the known kinds)."""
    try:
        return tuple(FaultKind(k.strip()) for k in text.split(",") if k.strip())
    except ValueError:
        raise ValueError(f"unknown fault kind in '{text}'; known: {', '.join(FaultKind)}") from None
