"""Parameters of the simulation link and the simulation servers (defaults: paper values where it
gives them, cited; vilrt choices otherwise, explained).  Mirrored 1:1 by ``etc/sim_server.toml``
and ``etc/simlink.toml``; the track itself is ``vilrt.track`` (``etc/track.toml``, ``etc/track_waypoints.csv``)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from vilrt.config import between


@dataclass(frozen=True, slots=True)
class SimLinkParams:
    """Client side (the simlink process, 10 Hz)."""

    server_host: str = "127.0.0.1"
    server_port: int = 47300
    local_host: str = "127.0.0.1"
    local_port: int = 0  # 0 = ephemeral
    vehicle_id: int = 1
    stale_after_s: float = 0.5  # five missed 10 Hz Sim2V -> surroundings stale
    resubscribe_interval_s: float = 1.0  # while not receiving, re-send Subscription this often
    v2v_delay_s: float = 0.1  # paper: V2V delay emulated as 100 ms
    plan_stale_after_s: float = 0.5
    clock_filter_window: int = 8
    max_datagram_bytes: int = 1400
    kernel_timestamps: bool = True  # wall-clock runs; False in lock-step on a simulated clock
    # shared key of the HMAC-SHA256 tag on every datagram (vilrt.sim.framing); "" = off. Must equal
    # the server's. Recommended on a track network (>= 32 random characters); the loopback bench needs none.
    auth_key: str = ""


@dataclass(frozen=True, slots=True)
class DriveCycleParams:
    """Drive-cycle world (paper section "Modified EPA drive cycle experiments")."""

    cycle: str = "us06"  # "us06" or "udds"
    us06_scale: float = 0.6  # paper: US06 scaled down by 40 %
    # paper text: UDDS scaled down by 20 %; its figure data (EPA_UDDS_modified) is 0.85 x UDDS,
    # and the modified cycle must reproduce the figure, so the figure's factor is the default.
    udds_scale: float = 0.85
    uturn_decel_mps2: float = 2.0  # paper a_c = -2.0 m/s^2 (section "Speed limit control logic")
    uturn_exit_accel_mps2: float = 1.5  # fitted to the figure data (the paper does not say)
    start_gap_m: float = 2.0  # paper: PV starts d_min ahead of the ego (Table mpc, d_min = 2.0 m)
    # The scenario ends once the ego has driven as far as its PV did in `passes` passes of the modified
    # cycle, or after the ego's `laps`-th lap if that comes first (the cycle loops until then).
    # The paper says its cycles were looped for 3 laps, but its tables score one pass of the cycle
    # (docs/fidelity.md, item 7: US06 6.75 km = 2.1 laps), so one pass is the default; 0: laps only.
    laps: int = between(1, 100000, 3)
    passes: int = between(0, 100000, 1)
    dt_s: float = 0.1  # step (stand-alone server; embedded: SimServerParams.at_rate)
    plan_horizon_steps: int = 17  # paper Table mpc: N = 17 for MPC-C
    plan_step_s: float = 1.0  # paper Table mpc: Delta t_h = 1.0 s
    pv_vehicle_id: int = 1001
    vehicle_length_m: float = 4.5


@dataclass(frozen=True, slots=True)
class W99Params:
    """Wiedemann 99 parameters, paper Table wie, for SUMO's own W99 (``traffic = "sumo_w99"``)."""

    cc0_m: float = 3.00
    cc1_s: float = 1.35
    cc2_m: float = 8.00
    cc3_m: float = -8.00
    cc4_mps: float = -0.35
    cc5_mps: float = 0.35
    cc6: float = 11.4  # 1/(m s), given to SUMO in 1e-4 units (REFERENCE.md)
    cc7_mps2: float = 0.25
    cc8_mps2: float = 3.50
    cc9_mps2: float = 1.50


@dataclass(frozen=True, slots=True)
class SumoWorldParams:
    """SUMO ring world (paper section "Microsimulator experiment")."""

    num_vehicles: int = 74  # paper: single-lane circuit of 74 vehicles
    num_cavs: int = 0  # simulated CAVs in front of the ego; 0 in `vilrt start`: the paper's 5 when the ego runs MPC-C
    laps: int = 6  # paper: the microsimulation ends after 6 laps of the ego
    # where the CAVs are: "ahead_of_ego" (paper MPC-C: the string directly ahead of the first ego),
    # "spread" (evenly over the ring) or "string" (consecutive, one platoon), both from the start
    # and without an ego (the penetration sweep)
    cav_placement: str = "ahead_of_ego"
    # who drives the ring's human vehicles: "vilrt_w99" (vilrt's W99 driver with the paper's
    # speed-limit logic and controllers.toml's Table wie, X per driver; the paper's VISSIM set-up)
    # or "sumo_w99" (SUMO's W99 car-following with [sumo.w99]); see vilrt.sim.sumo_world
    traffic: str = "vilrt_w99"
    # "vilrt_w99": each driver's desired speeds (the zone limits it drives to) times its own factor,
    # drawn once, uniform on [1 - spread, 1 + spread]: VISSIM gives its drivers a desired-speed
    # distribution, and the paper's lap-3 PV (vissimvel__WIE.csv) runs 20.3-23.3 m/s on the 22.3
    # m/s straights (23.3 / 22.3 = 1.045); 0 = all alike
    desired_speed_spread: float = 0.05
    dt_s: float = 0.1  # step, also the CAVs' control period (stand-alone server; embedded: SimServerParams.at_rate)
    seed: int = 42
    vehicle_length_m: float = 4.5
    max_decel_mps2: float = 5.5  # paper Table mpc u_min
    emergency_decel_mps2: float = 9.0
    w99: W99Params = field(default_factory=W99Params)
    leader_search_m: float = 3300.0  # getLeader look-ahead: a whole lap
    v2v_delay_s: float = 0.1  # paper: 100 ms emulated V2V delay between simulated CAVs


@dataclass(frozen=True, slots=True)
class SimServerParams:
    """Server side (``vilrt sim-server``). ``rate_hz`` and the worlds' ``dt_s`` (the server's step
    period) are the stand-alone ``vilrt sim-server``'s; embedded in ``vilrt start`` they come from
    the simserver process's rate in the stack table (:meth:`at_rate`)."""

    host: str = "127.0.0.1"
    port: int = 47300
    allowed_peer_host: str = "127.0.0.1"  # datagrams from any other host are WRONG_PEER
    # the ego vehicle ids this server hosts: a Subscription for any other id is refused (UNKNOWN_CLIENT),
    # so no process that can reach the port can put a vehicle of its own into the world
    vehicle_ids: tuple[int, ...] = (1,)
    # shared key of the HMAC-SHA256 tag on every datagram (vilrt.sim.framing); "" = off. Must equal
    # the clients'. Recommended on a track network (>= 32 random characters); the loopback bench needs none.
    auth_key: str = ""
    rate_hz: float = 10.0  # paper: server broadcasts at 10 Hz (stand-alone; embedded: at_rate)
    client_timeout_s: float = 3.0  # a client silent this long is unsubscribed
    v2v_delay_s: float = 0.1  # paper: 100 ms emulated V2V delay
    sim2v_max_vehicles: int = 8
    max_datagram_bytes: int = 1400
    kernel_timestamps: bool = True  # wall-clock runs; False in lock-step on a simulated clock
    world: str = "drive_cycle"  # "drive_cycle" or "sumo"
    # the track's waypoint map (vilrt.track; generated from etc/track.toml or recorded on a track);
    # a relative path: next to the config file (the run's etc_dir), else the packaged default (vilrt.config.find_config)
    waypoints_csv: str = "track_waypoints.csv"
    record_path: str = ""  # where to save the virtual-vehicle record (.npz) on exit; "" = not saved
    drive_cycle: DriveCycleParams = field(default_factory=DriveCycleParams)
    sumo: SumoWorldParams = field(default_factory=SumoWorldParams)

    def at_rate(self, rate_hz: float) -> SimServerParams:
        """These parameters with the server stepping at ``rate_hz`` and its worlds (and so the
        simulated CAVs' controllers) advancing ``1 / rate_hz`` per step."""
        dt_s = 1.0 / rate_hz
        return replace(self, rate_hz=rate_hz, drive_cycle=replace(self.drive_cycle, dt_s=dt_s),
                       sumo=replace(self.sumo, dt_s=dt_s))
