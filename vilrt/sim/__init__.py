"""Simulation link and simulation servers (paper sections "Simulation data exchange", "Simulation
and control timing", "Experimental scenario description", Appendix "Protocol buffer structure").

Modules, one job each:
- ``vil.proto`` / ``vil_pb2``: the four message types; ``framing``: preamble + length framing,
  the optional HMAC tag and the validating decoder with per-kind drop counters; ``sequence``: the
  per-stream sequence windows that resynchronise; ``udp``: non-blocking socket with kernel
  receive timestamps; ``clocksync``: NTP offset/delay and s+ = s + v Delta t / 2.
- ``client``: ``SimLinkClient.step(now_ns, EgoState) -> Surroundings`` (the simlink process, 10 Hz).
- ``server``: ``SimServer`` (real time ``run()`` or lock-step ``poll()``/``step()``), any number of
  clients, records every virtual vehicle (``recorder``); ``server_main``: ``vilrt sim-server``.
- ``track``: waypoint map and (x, y) <-> s; ``world``: the world interface; ``drive_cycle``: the
  modified EPA cycle PV; ``sumo_net`` + ``sumo_world``: the SUMO ring; ``vehicle_controller`` +
  ``control_adapter``: simulated CAVs driven by ``vilrt.control``.
- ``params``: frozen parameter dataclasses, mirrored by ``etc/sim_server.toml`` and ``etc/simlink.toml``.
"""
