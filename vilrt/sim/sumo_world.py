"""SUMO ring world through libsumo (paper section "Microsimulator experiment"; the paper used PTV
VISSIM, vilrt uses SUMO).

- Network: the track as a single-lane closed loop (``vilrt.sim.sumo_net``), so SUMO lane
  position and track ``s`` coincide; the server maps the ego's RTK (x, y) to ``s`` with the
  waypoint map.
- Traffic: ``num_vehicles`` (paper: 74) W99 drivers with the paper's Table wie parameters, evenly
  spaced and at rest at t = 0 (paper: "the vehicles start from rest"), on repeat routes so they
  circulate for the whole run; ``--time-to-teleport -1`` (a jam never teleports), fixed seed,
  collisions detected and counted, never resolved by SUMO silently.
- Who drives them (``traffic``):

  * ``"vilrt_w99"`` (default): vilrt's own W99 driver (``vilrt.control.w99``, the ``drivers``
    config: controllers.toml's Table wie and the paper's speed-limit control logic, the same law
    as the W99 ego), one per vehicle with its own X drawn once, uniform on [0, 1] (paper App.:
    "a random variable unique to the driver with expected value 0.5") from ``seed``, and its own
    desired-speed factor on the zone limits, uniform on 1 +- ``desired_speed_spread`` (VISSIM's
    desired-speed distribution; without it every driver holds exactly 22.3 m/s on the
    straights, so a gap opened at a U-turn exit never closes).  Each step
    it sees its SUMO leader (``getLeader``) and the speed zones of the track and its command is
    applied with ``setSpeed``; SUMO only moves the vehicles (its safe-speed check stays on as a
    last safety net, as for the CAVs).  This is the paper's set-up: VISSIM drove every vehicle
    with W99 and slowed them for the U-turns; a ring of these drivers laps in ~287 s, the paper's
    1441 s per 5 laps.
  * ``"sumo_w99"``: SUMO's own W99 (``carFollowModel="W99"``; CC0 is the vType ``minGap``,
    ``cc6`` in SUMO's 1e-4 units, ``speedDev = 0``).  SUMO redraws W99's random term every step
    and its drivers brake late for the U-turns' lane speed, so this ring laps in ~238 s and its
    stop-and-go wave is shallower than VISSIM's (docs/fidelity.md, item 5).
- Egos: each client is a SUMO vehicle ``ego<id>`` inserted at its reported position (virtual
  vehicles in the way are moved to the largest free gap, so the count stays 74) with speed mode
  0, then every step moved to its reported position (``moveTo`` on its lane) with its reported
  speed.  Its leader is found every step with ``getLeader``.
- MPC-C: with ``num_cavs = k`` the k virtual vehicles directly ahead of the first ego become CAVs
  (``cav_placement = "spread"``: k vehicles evenly spaced over the ring; ``"string"``: k consecutive
  vehicles, one platoon; both from the start, with or without an ego: the penetration sweep), driven by the controllers that ``controller_factory`` returns
  (``vilrt.sim.vehicle_controller``); they exchange plans with a V2V delay of ``v2v_delay_s``.
  SUMO's own safe-speed check stays on for them as a last safety net.

libsumo is a process-wide singleton: one SumoWorld per process at a time (``close()`` it first).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING

import libsumo
import numpy as np

from vilrt.control.following_params import ControllersConfig
from vilrt.control.interface import PvInfo, SpeedLimitAhead
from vilrt.control.w99 import W99Controller
from vilrt.sim.params import SumoWorldParams
from vilrt.sim.sumo_net import lane_position, write_loop_net
from vilrt.sim.vehicle_controller import CavObservation, ControllerFactory
from vilrt.sim.world import EgoLaps, Neighbour, Plan, VehicleType

if TYPE_CHECKING:
    from vilrt.track import Track

_VIRTUAL_ID_BASE = 10_000  # wire ids of virtual vehicles: 10000 + index
_ROUTE_REPEATS = 1000  # laps a route lasts (> 2,000 km: no run ends by running out of route)
_C = libsumo.constants
CAV_PLACEMENTS = ("ahead_of_ego", "spread", "string")
TRAFFIC_MODELS = ("vilrt_w99", "sumo_w99")
_SUBSCRIBED = (_C.VAR_SPEED, _C.VAR_ACCELERATION, _C.VAR_DISTANCE)


@dataclasses.dataclass(slots=True)
class RingDriver:
    """A ring vehicle's driver (traffic "vilrt_w99"): its W99 law and its desired-speed factor."""

    w99: W99Controller
    speed_factor: float  # on the zone limits it drives to


def _ego_name(ego_id: int) -> str:
    return f"ego{ego_id}"


class SumoWorld:
    """74 W99 vehicles on the track loop, plus the egos, plus optional MPC CAVs."""

    def __init__(self, params: SumoWorldParams, track: Track, controller_factory: ControllerFactory | None = None,
                 workdir: str | Path | None = None, drivers: ControllersConfig | None = None) -> None:
        if params.num_cavs > 0 and controller_factory is None:
            raise ValueError("num_cavs > 0 needs a controller_factory for the simulated CAVs")
        if params.cav_placement not in CAV_PLACEMENTS:
            raise ValueError(f"cav_placement must be one of {', '.join(CAV_PLACEMENTS)}, not {params.cav_placement!r}")
        if params.traffic not in TRAFFIC_MODELS:
            raise ValueError(f"traffic must be one of {', '.join(TRAFFIC_MODELS)}, not {params.traffic!r}")
        if not 0.0 <= params.desired_speed_spread < 0.5:
            raise ValueError(f"desired_speed_spread must be in [0, 0.5), not {params.desired_speed_spread!r}")
        if not 0 <= params.num_cavs <= params.num_vehicles:
            raise ValueError(f"num_cavs must be 0..num_vehicles ({params.num_vehicles}), not {params.num_cavs}")
        self.params = params
        self.track = track
        self.dt_s = params.dt_s
        self.time_s = 0.0
        self.collisions = 0
        self.teleports = 0
        self.ego_move_errors = 0
        self._controller_factory = controller_factory
        self._driver_config = drivers or ControllersConfig()
        self._driver_x = np.random.default_rng(params.seed)  # each driver's X, drawn once
        self._speed_factor_rng = np.random.default_rng(params.seed + 1)  # ... and desired-speed factor
        self._drivers: dict[str, RingDriver] = {}  # SUMO id -> vilrt W99 driver ("vilrt_w99")
        self._min_gap: dict[str, float] = {}  # SUMO id -> its vType's minGap (getLeader measures from there)
        self.ego_laps = EgoLaps(track.lap_length_m, params.laps)
        self._tmp = tempfile.TemporaryDirectory(prefix="vilrt-sumo-") if workdir is None else None
        self._dir = Path(workdir if workdir is not None else self._tmp.name)
        self.edges = write_loop_net(track, self._dir / "loop.net.xml")
        self._edge_index = {e.edge_id: i for i, e in enumerate(self.edges)}
        self._write_routes(self._dir / "loop.rou.xml")
        libsumo.start(["sumo", "-n", str(self._dir / "loop.net.xml"), "-r", str(self._dir / "loop.rou.xml"),
                       "--step-length", f"{params.dt_s}", "--time-to-teleport", "-1", "--seed", str(params.seed),
                       "--no-step-log", "true", "--no-warnings", "true", "--collision.action", "warn",
                       "--collision.check-junctions", "true", "--begin", "0"])
        self._start_s: dict[str, float] = {}  # SUMO id -> s at departure (unwrapped base)
        self._wire_id: dict[str, int] = {}
        self._type_of: dict[str, int] = {}
        n = params.num_vehicles
        for i in range(n):
            self._add_virtual(f"v{i}", i * track.lap_length_m / n, _VIRTUAL_ID_BASE + i)
        self._egos: dict[int, str] = {}
        self._ego_plans: dict[str, Plan] = {}
        self._cavs: dict[str, object] = {}  # SUMO id -> controller
        self._cav_plans: dict[str, deque] = {}  # SUMO id -> deque of (publish time, Plan)
        self._leader_cache: dict[str, tuple[str, float] | None] = {}
        self._state: dict[str, dict] = {}
        libsumo.simulationStep()  # insert the traffic (at rest) so that it can be queried and moved
        self.time_s = self.dt_s
        self._refresh_state()
        if params.num_cavs and params.cav_placement == "spread":
            self._make_cavs([f"v{round(k * n / params.num_cavs)}" for k in range(params.num_cavs)])
        elif params.num_cavs and params.cav_placement == "string":  # v(k+1) drives right ahead of v(k)
            self._make_cavs([f"v{k}" for k in range(params.num_cavs)])

    # --- set-up -------------------------------------------------------------------------------
    def _write_routes(self, path: Path) -> None:
        p, w = self.params, self.params.w99
        ids = [e.edge_id for e in self.edges]
        common = f'length="{p.vehicle_length_m}" decel="{p.max_decel_mps2}" emergencyDecel="{p.emergency_decel_mps2}" speedDev="0"'
        lines = [
            "<routes>",
            f'  <vType id="w99" carFollowModel="W99" minGap="{w.cc0_m}" accel="{w.cc8_mps2}" {common} '
            f'cc1="{w.cc1_s}" cc2="{w.cc2_m}" cc3="{w.cc3_m}" cc4="{w.cc4_mps}" cc5="{w.cc5_mps}" cc6="{w.cc6}" '
            f'cc7="{w.cc7_mps2}" cc8="{w.cc8_mps2}" cc9="{w.cc9_mps2}"/>',
            # vilrt's W99 drivers: speed commanded each step; minGap = CC0 for SUMO's safety check;
            # accel = W99's largest a_max (CC8 + X at standstill, X <= 1) so SUMO never clips it
            f'  <vType id="driven_w99" minGap="{w.cc0_m}" accel="{w.cc8_mps2 + 1.0}" {common}/>',
            # CAVs: speed commanded each step; minGap = paper Table mpc d_min for SUMO's safety check
            f'  <vType id="cav" minGap="2.0" accel="{w.cc8_mps2}" {common} color="0,0,1"/>',
            # egos: placed each step; minGap 0 so getLeader's gap is bumper to bumper; speedFactor
            # high so SUMO does not clamp the reported speed to the lane limit
            f'  <vType id="ego" minGap="0" accel="10" {common} speedFactor="3" color="1,0,0"/>',
        ]
        for k in range(len(ids)):
            lines.append(f'  <route id="r{k}" edges="{" ".join(ids[k:] + ids[:k])}" repeat="{_ROUTE_REPEATS}"/>')
        lines.append("</routes>")
        path.write_text("\n".join(lines) + "\n")

    def _insert(self, sumo_id: str, s_m: float, type_id: str, speed_mps: float) -> None:
        edge, pos = lane_position(self.edges, self.track.lap_length_m, s_m)
        libsumo.vehicle.add(sumo_id, f"r{self._edge_index[edge.edge_id]}", typeID=type_id, depart="now",
                            departPos=f"{pos:.3f}", departSpeed=f"{max(speed_mps, 0.0):.3f}", departLane="0")
        libsumo.vehicle.subscribe(sumo_id, _SUBSCRIBED)
        self._start_s[sumo_id] = self.track.wrap(s_m)
        self._min_gap[sumo_id] = libsumo.vehicletype.getMinGap(type_id)

    def _remove(self, sumo_id: str) -> None:
        try:
            libsumo.vehicle.unsubscribe(sumo_id)
            libsumo.vehicle.remove(sumo_id)
        except libsumo.TraCIException:  # already gone
            pass
        self._state.pop(sumo_id, None)
        self._min_gap.pop(sumo_id, None)

    def _add_virtual(self, sumo_id: str, s_m: float, wire_id: int, driver: RingDriver | None = None) -> None:
        """A human-driven vehicle; ``driver``: the one it had before it was moved (vilrt_w99)."""
        if self.params.traffic == "vilrt_w99":
            self._insert(sumo_id, s_m, "driven_w99", 0.0)
            self._drivers[sumo_id] = driver or self._new_driver()
        else:
            self._insert(sumo_id, s_m, "w99", 0.0)
        self._wire_id[sumo_id] = wire_id
        self._type_of[sumo_id] = VehicleType.HUMAN

    def _new_driver(self) -> RingDriver:
        cfg = self._driver_config
        x = float(self._driver_x.uniform(0.0, 1.0))
        spread = self.params.desired_speed_spread
        factor = float(self._speed_factor_rng.uniform(1.0 - spread, 1.0 + spread))
        return RingDriver(W99Controller(dataclasses.replace(cfg, w99=dataclasses.replace(cfg.w99, driver_x=x)),
                                        dt_s=self.dt_s), factor)

    # --- state --------------------------------------------------------------------------------
    def _refresh_state(self) -> None:
        """Subscription results of the vehicles in the network (pending insertions report
        INVALID_DOUBLE_VALUE and are left out)."""
        invalid = _C.INVALID_DOUBLE_VALUE
        self._state = {k: r for k, r in libsumo.vehicle.getAllSubscriptionResults().items()
                       if r[_C.VAR_SPEED] != invalid}

    def _s(self, sumo_id: str) -> float:
        st = self._state.get(sumo_id)
        return self._start_s[sumo_id] + (st[_C.VAR_DISTANCE] if st else 0.0)

    def _in_network(self, sumo_id: str) -> bool:
        return sumo_id in self._state

    @property
    def finished(self) -> bool:
        """The first ego drove ``laps`` laps (paper: 6); without an ego the ring runs until stopped."""
        return self.ego_laps.finished

    # --- World protocol -----------------------------------------------------------------------
    def add_ego(self, ego_id: int, s_m: float, v_mps: float) -> None:
        name = _ego_name(ego_id)
        if ego_id in self._egos:
            return
        self._clear_slot(s_m)
        self._insert(name, s_m, "ego", v_mps)
        libsumo.vehicle.setSpeedMode(name, 0)
        self._egos[ego_id] = name
        self.ego_laps.update(ego_id, s_m)
        self._wire_id[name] = ego_id
        self._type_of[name] = VehicleType.EGO
        if self.params.num_cavs and not self._cavs:
            lap = self.track.lap_length_m
            virtual = [v for v in self._wire_id if self._type_of[v] == VehicleType.HUMAN]
            self._make_cavs(sorted(virtual, key=lambda v: (self._s(v) - s_m) % lap)[: self.params.num_cavs])

    def _clear_slot(self, s_m: float) -> None:
        """Move virtual vehicles whose body overlaps the ego's slot to the largest free gap."""
        lap = self.track.lap_length_m
        length = self.params.vehicle_length_m
        clearance = length + self.params.w99.cc0_m
        for vid in [v for v in self._wire_id if self._type_of[v] != VehicleType.EGO]:
            ahead = (self._s(vid) - s_m) % lap
            if ahead < length + clearance or ahead > lap - clearance:
                wire = self._wire_id[vid]
                self._remove(vid)
                positions = sorted([self.track.wrap(self._s(v)) for v in self._wire_id if v != vid] + [self.track.wrap(s_m)])
                gaps = np.diff(positions + [positions[0] + lap])
                k = int(np.argmax(gaps))
                new_id = f"{vid}r"
                del self._wire_id[vid], self._type_of[vid]
                driver = self._drivers.pop(vid, None)
                if driver is not None:
                    driver.w99.reset()  # it restarts at rest
                self._add_virtual(new_id, positions[k] + gaps[k] / 2.0, wire, driver)

    def _make_cavs(self, sumo_ids: list[str]) -> None:
        """Turn these virtual vehicles into CAVs driven by the controller factory."""
        for vid in sumo_ids:
            libsumo.vehicle.setType(vid, "cav")
            self._min_gap[vid] = libsumo.vehicletype.getMinGap("cav")
            self._drivers.pop(vid, None)
            self._type_of[vid] = VehicleType.CAV
            self._cavs[vid] = self._controller_factory(self._wire_id[vid])
            self._cav_plans[vid] = deque(maxlen=8)

    def remove_ego(self, ego_id: int) -> None:
        name = self._egos.pop(ego_id, None)
        if name is None:
            return
        self._remove(name)
        self._wire_id.pop(name, None)
        self._type_of.pop(name, None)
        self._ego_plans.pop(name, None)

    def set_ego_state(self, ego_id: int, s_m: float, v_mps: float) -> None:
        name = self._egos.get(ego_id)
        if name is None or not self._in_network(name):
            return
        edge, pos = lane_position(self.edges, self.track.lap_length_m, s_m)
        try:
            libsumo.vehicle.moveTo(name, edge.lane_id, pos)
            libsumo.vehicle.setSpeed(name, max(v_mps, 0.0))
        except libsumo.TraCIException:
            self.ego_move_errors += 1
            return
        # keep the unwrapped position of the ego equal to what it reported
        self._start_s[name] = s_m - self._state[name][_C.VAR_DISTANCE]
        self.ego_laps.update(ego_id, s_m)

    def set_ego_plan(self, ego_id: int, plan: Plan) -> None:
        name = self._egos.get(ego_id)
        if name is not None:
            self._ego_plans[name] = plan

    def step(self) -> None:
        for vid, controller in self._cavs.items():
            if self._in_network(vid):
                self._drive_cav(vid, controller)
        for vid, driver in self._drivers.items():
            if self._in_network(vid):
                self._drive_human(vid, driver)
        libsumo.simulationStep()
        self.time_s += self.dt_s
        self.collisions += libsumo.simulation.getCollidingVehiclesNumber()
        self.teleports += libsumo.simulation.getStartingTeleportNumber()
        self._refresh_state()
        self._leader_cache.clear()

    def _drive_cav(self, vid: str, controller) -> None:
        st = self._state[vid]
        v = st[_C.VAR_SPEED]
        s = self._s(vid)
        leader = self._leader(vid)
        limit_now, limit_next, dist_next = self.track.limits_ahead(s)
        lst = self._state.get(leader[0]) if leader is not None else None
        if lst is not None:
            lid, gap = leader
            obs = CavObservation(self.time_s, s, v, st[_C.VAR_ACCELERATION], True, gap, lst[_C.VAR_SPEED],
                                 lst[_C.VAR_ACCELERATION], self._visible_plan(lid), limit_now, limit_next, dist_next)
        else:
            obs = CavObservation(self.time_s, s, v, st[_C.VAR_ACCELERATION], False, math.inf, math.nan, math.nan,
                                 None, limit_now, limit_next, dist_next)
        cmd = controller(obs)
        accel = cmd.accel_mps2 if math.isfinite(cmd.accel_mps2) else -self.params.max_decel_mps2
        libsumo.vehicle.setSpeed(vid, max(v + accel * self.dt_s, 0.0))
        if cmd.plan is not None:
            self._cav_plans[vid].append((self.time_s, cmd.plan))

    def _drive_human(self, vid: str, driver: RingDriver) -> None:
        """One step of a vilrt W99 driver (traffic "vilrt_w99"): its law on SUMO's state."""
        st = self._state[vid]
        v = st[_C.VAR_SPEED]
        here, nxt, dist = self.track.limits_ahead(self._s(vid))
        leader = self._leader(vid)
        lst = self._state.get(leader[0]) if leader is not None else None
        pv = None if lst is None else PvInfo(leader[1], lst[_C.VAR_SPEED], lst[_C.VAR_ACCELERATION])
        f = driver.speed_factor
        accel = driver.w99.law(v, st[_C.VAR_ACCELERATION], pv, SpeedLimitAhead(here * f, nxt * f, dist))[0]
        libsumo.vehicle.setSpeed(vid, max(v + accel * self.dt_s, 0.0))

    def _visible_plan(self, sumo_id: str) -> Plan | None:
        """The latest plan of ``sumo_id`` published at least the V2V delay ago."""
        if sumo_id in self._ego_plans:
            return self._ego_plans[sumo_id]
        plans = self._cav_plans.get(sumo_id)
        if not plans:
            return None
        cutoff = self.time_s - self.params.v2v_delay_s + 1e-9
        for t_pub, plan in reversed(plans):
            if t_pub <= cutoff:
                return plan
        return None

    def _leader(self, sumo_id: str) -> tuple[str, float] | None:
        """(leader's SUMO id, bumper-to-bumper gap) or None, cached per step."""
        if sumo_id not in self._leader_cache:
            found = libsumo.vehicle.getLeader(sumo_id, self.params.leader_search_m)
            if found is None or not found[0]:
                self._leader_cache[sumo_id] = None
            else:
                self._leader_cache[sumo_id] = (found[0], found[1] + self._min_gap[sumo_id])
        return self._leader_cache[sumo_id]

    def neighbours(self, ego_id: int, max_count: int) -> tuple[bool, list[Neighbour]]:
        """The chain of vehicles ahead of the ego, its leader first."""
        name = self._egos.get(ego_id)
        if name is None or not self._in_network(name):
            return False, []
        out: list[Neighbour] = []
        current, total_gap = name, 0.0
        while len(out) < max_count:
            leader = self._leader(current)
            if leader is None or leader[0] == name:
                break
            lid, gap = leader
            total_gap += gap if current == name else gap + self.params.vehicle_length_m
            st = self._state.get(lid)
            if st is None:
                break
            a = st[_C.VAR_ACCELERATION]
            out.append(Neighbour(self._wire_id.get(lid, 0), int(self._type_of.get(lid, VehicleType.HUMAN)), total_gap,
                                 st[_C.VAR_SPEED], a, self.track.position(self._s(lid))[2], 0.0, a < -0.5))
            current = lid
        return bool(out), out

    def leader_plan(self, ego_id: int) -> Plan | None:
        name = self._egos.get(ego_id)
        if name is None:
            return None
        leader = self._leader(name) if self._in_network(name) else None
        if leader is None or leader[0] not in self._cav_plans:
            return None
        plans = self._cav_plans[leader[0]]
        return plans[-1][1] if plans else None  # the server applies the V2V delay on the wire

    def leader_gap(self, ego_id: int) -> float | None:
        """The ego's leader gap (bumper to bumper), or None (not inserted yet / no leader)."""
        name = self._egos.get(ego_id)
        leader = self._leader(name) if name is not None and self._in_network(name) else None
        return None if leader is None else leader[1]

    @property
    def driver_x(self) -> dict[int, float]:
        """Wire id -> X of each vilrt W99 driver (traffic "vilrt_w99"; empty for "sumo_w99")."""
        return {self._wire_id[v]: d.w99.params.driver_x for v, d in self._drivers.items()}

    @property
    def desired_speed_factor(self) -> dict[int, float]:
        """Wire id -> desired-speed factor of each vilrt W99 driver (as ``driver_x``)."""
        return {self._wire_id[v]: d.speed_factor for v, d in self._drivers.items()}

    @property
    def cav_wire_ids(self) -> list[int]:
        """Wire ids of the simulated CAVs."""
        return sorted(self._wire_id[v] for v in self._cavs)

    def snapshot(self):
        ids = [v for v in self._wire_id if self._type_of[v] != VehicleType.EGO and v in self._state]
        st = self._state
        return (np.fromiter((self._wire_id[v] for v in ids), np.int32, len(ids)),
                np.fromiter((self._s(v) for v in ids), float, len(ids)),
                np.fromiter((st[v][_C.VAR_SPEED] for v in ids), float, len(ids)),
                np.fromiter((st[v][_C.VAR_ACCELERATION] for v in ids), float, len(ids)))

    def close(self) -> None:
        libsumo.close()
        if self._tmp is not None:
            self._tmp.cleanup()
