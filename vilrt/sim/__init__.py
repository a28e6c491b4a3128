"""Simulation link and simulation servers: protobuf-over-UDP protocol (framing), NTP-style clock
sync, client endpoint (simlink), server core, track waypoint map, drive-cycle and SUMO worlds."""
