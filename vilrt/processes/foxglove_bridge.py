"""foxglove (optional, non-critical): every topic of the stack live in Foxglove over WebSocket.

Runs the Foxglove WebSocket server of `foxglove-sdk` (subprotocol "foxglove.sdk.v1") on
`[foxglove] host:port` (127.0.0.1 by default; any other address is a warning in the log).

- Every topic of the table is a JSON channel with the schema and the encoding of
  `vilrt.msgs.schemas`, exactly what the recorder writes, at most `max_rate_hz` messages a second
  each (decimated on the records' own time; log time = the record's `t_ns`).
- The scene, in the track frame (`vilrt.ops.foxglove_scene`): `scene.ego` (the ego estimate),
  `scene.traffic` (every vehicle of `sim.world`, the PV highlighted; without a world, the PV
  from `sim.surroundings`), `scene.track` (the centre line, once a second), and `gps.ego`
  (LocationFix) when a geodetic origin is configured.

It never blocks the stack: it reads rings like any reader but skips ahead (never "loses") when
it falls behind, and the SDK queues at most `backlog_messages` per client, dropping the oldest
for a client that does not keep up, so a slow or vanished client costs nothing but its own data.
"""

from __future__ import annotations

import json

import foxglove
from foxglove import Channel, Schema
from foxglove.channels import LocationFixChannel, SceneUpdateChannel

from vilrt.config import FoxgloveConfig
from vilrt.core.runner import ProcessContext
from vilrt.msgs.schemas import RecordEncoder, json_schema
from vilrt.msgs.topics import EGO, SURROUNDINGS, WORLD
from vilrt.ops.foxglove_scene import (CAR_LENGTH_M, EGO_COLOUR, GeodeticOrigin, Vehicle, track_update, vehicles_update,
                                  world_vehicles)
from vilrt.shm.namespace import TopicSpec
from vilrt.shm.ring import RingReader
from vilrt.track import experiment_track

TRACK_PERIOD_NS = 1_000_000_000  # the centre line is re-sent this often (for clients that join late)


class RateLimit:
    """At most `rate_hz` accepted times per second on average, on a grid of 1 / rate_hz.

    `accept(t_ns)` is true for the first time at or past the next grid point; after a gap longer
    than one period the grid re-anchors on the accepted time (never a burst to catch up).
    """

    def __init__(self, rate_hz: float):
        self.period_ns = round(1e9 / rate_hz)
        self._next_ns: int | None = None

    def accept(self, t_ns: int) -> bool:
        if self._next_ns is not None and t_ns < self._next_ns:
            return False
        on_grid = self._next_ns is not None and t_ns < self._next_ns + self.period_ns
        self._next_ns = (self._next_ns if on_grid else t_ns) + self.period_ns
        return True


def catch_up(reader: RingReader) -> None:
    """Skip (not lose) whatever is older than half the ring, so the reader is never lapped."""
    reader.cursor = max(reader.cursor, reader.write_count - reader.depth // 2)


class TopicRelay:
    """One topic onto one JSON channel with the recorder's schema, decimated."""

    def __init__(self, spec: TopicSpec, reader: RingReader, context: foxglove.Context, rate_hz: float):
        self.reader = reader
        schema = Schema(name=spec.name, encoding="jsonschema", data=json.dumps(json_schema(spec)).encode())
        self.channel = Channel(spec.name, schema=schema, message_encoding="json", context=context,
                               metadata={"writer": spec.writer, "nominal_rate_hz": f"{spec.rate_hz:g}"})
        self.encoder = RecordEncoder(spec.dtype)
        self.limit = RateLimit(rate_hz)
        self.sent = 0
        reader.cursor = reader.write_count  # live: from now on

    def pump(self) -> None:
        catch_up(self.reader)
        batch = self.reader.next_batch(self.reader.depth)
        keep = [i for i, t in enumerate(batch["t_ns"].tolist()) if self.limit.accept(t)] if len(batch) else []
        if not keep or not self.channel.has_sinks():
            return
        picked = batch[keep]
        for t_ns, data in zip(picked["t_ns"].tolist(), self.encoder.encode(picked)):
            self.channel.log(data, log_time=max(0, t_ns))
        self.sent += len(keep)


class SceneRelay:
    """The 3D scene (and the map fix) from ego.state, sim.world and sim.surroundings."""

    def __init__(self, ctx: ProcessContext, context: foxglove.Context, cfg: FoxgloveConfig):
        self.track = experiment_track(ctx.runtime.experiment.track)
        self.ego, self.world, self.surroundings = (ctx.reader(s.name) for s in (EGO, WORLD, SURROUNDINGS))
        self.ego_channel = SceneUpdateChannel("scene.ego", context=context)
        self.traffic_channel = SceneUpdateChannel("scene.traffic", context=context)
        self.track_channel = SceneUpdateChannel("scene.track", context=context)
        self.origin = None
        self.fix_channel = None
        if cfg.origin_latitude_deg is not None:
            self.origin = GeodeticOrigin(cfg.origin_latitude_deg, cfg.origin_longitude_deg, cfg.origin_altitude_m)
            self.fix_channel = LocationFixChannel("gps.ego", context=context)
        self.ego_limit = RateLimit(cfg.max_rate_hz)
        self._last_world_ns = self._last_surroundings_ns = -1
        self._next_track_ns = 0

    def pump(self, now_ns: int) -> None:
        ego = self.ego.latest()
        if ego is not None and self.ego_limit.accept(int(ego["t_ns"])):
            self._publish_ego(ego)
        self._publish_traffic(ego)
        if now_ns >= self._next_track_ns and self.track_channel.has_sinks():
            self.track_channel.log(track_update(self.track, now_ns), log_time=max(0, now_ns))
            self._next_track_ns = now_ns + TRACK_PERIOD_NS

    def _publish_ego(self, ego) -> None:
        t_ns, x, y = int(ego["t_ns"]), float(ego["x_m"]), float(ego["y_m"])
        if self.ego_channel.has_sinks():
            me = Vehicle("ego", f"ego {float(ego['v_mps']):.1f} m/s", x, y, float(ego["heading_rad"]), EGO_COLOUR)
            self.ego_channel.log(vehicles_update([me], t_ns, replace_all=False), log_time=max(0, t_ns))
        if self.origin is not None and self.fix_channel.has_sinks() and (fix := self.origin.fix(x, y, t_ns)):
            self.fix_channel.log(fix, log_time=max(0, t_ns))

    def _publish_traffic(self, ego) -> None:
        """Every vehicle of a new sim.world record; with no world on this computer (a remote
        simulation server), the PV alone, placed from sim.surroundings' gap ahead of the ego."""
        if not self.traffic_channel.has_sinks():  # built only for someone watching
            return
        sur = self.surroundings.latest()
        pv_id = int(sur["pv_id"]) if sur is not None and sur["has_leader"] else -1
        world = self.world.latest()
        if world is not None and int(world["t_ns"]) != self._last_world_ns:
            t_ns = self._last_world_ns = int(world["t_ns"])
            vehicles = world_vehicles(self.track, world["vehicle_id"], world["s_m"], pv_id)
        elif world is None and sur is not None and ego is not None and int(sur["t_ns"]) != self._last_surroundings_ns:
            t_ns = self._last_surroundings_ns = int(sur["t_ns"])
            pv_front_s = float(ego["s_m"]) + float(sur["gap_m"]) + CAR_LENGTH_M
            vehicles = world_vehicles(self.track, [pv_id], [pv_front_s], pv_id)
        else:
            return
        self.traffic_channel.log(vehicles_update(vehicles, t_ns, replace_all=True), log_time=max(0, t_ns))


def bind_warning(cfg: FoxgloveConfig) -> str | None:
    """The warning logged when the bridge binds anything but loopback, else None."""
    if cfg.loopback:
        return None
    return (f"the Foxglove bridge binds {cfg.host}, not loopback: anyone who reaches this address sees "
            f"every topic of the stack")


class FoxgloveBridge:
    def __init__(self, ctx: ProcessContext):
        cfg = ctx.runtime.foxglove
        self.log = ctx.log
        if (warning := bind_warning(cfg)) is not None:
            ctx.log.warning("%s", warning)
        self.context = foxglove.Context()
        self.relays = [TopicRelay(spec, ctx.reader(spec.name), self.context, cfg.max_rate_hz)
                       for spec in ctx.topics.values()]
        self.scene = SceneRelay(ctx, self.context, cfg)
        self.server = foxglove.start_server(name=f"vilrt {ctx.ns.name}", host=cfg.host, port=cfg.port,
                                            context=self.context, message_backlog_size=cfg.backlog_messages)
        ctx.log.info("Foxglove WebSocket server on ws://%s:%d (%d topics, at most %g Hz each)",
                     cfg.host, self.server.port, len(self.relays), cfg.max_rate_hz)

    def __call__(self, now_ns: int) -> None:
        for relay in self.relays:
            relay.pump()
        self.scene.pump(now_ns)

    def close(self) -> None:
        self.log.info("messages sent: %d", sum(r.sent for r in self.relays))
        self.server.stop()


def foxglove_bridge(ctx: ProcessContext) -> FoxgloveBridge:
    return FoxgloveBridge(ctx)
