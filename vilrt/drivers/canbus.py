"""The one CAN bus factory: every driver gets its ``can.Bus`` from :func:`open_bus`.

Config (``[can]`` table, :class:`CanBusParams`) names any python-can interface: ``socketcan`` on the
vehicle computer, ``vilrt_shm`` (the lead's shared-memory bench bus plugin) across processes on the
bench, ``virtual`` inside one process in tests. Receive filters are given as three parallel tuples
(id, mask, extended) because the config contract allows only flat tuples; an empty ``filter_ids``
means "receive everything".
"""

from __future__ import annotations

from dataclasses import dataclass

import can


@dataclass(frozen=True, slots=True)
class CanBusParams:
    """One CAN bus as seen by one driver."""

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 500_000
    receive_own_messages: bool = False
    filter_ids: tuple[int, ...] = ()
    filter_masks: tuple[int, ...] = ()
    filter_extended: tuple[bool, ...] = ()


def can_filters(params: CanBusParams) -> list[dict] | None:
    """python-can ``can_filters`` list from the parallel filter tuples (None = accept all)."""
    n = len(params.filter_ids)
    if len(params.filter_masks) != n or (params.filter_extended and len(params.filter_extended) != n):
        raise ValueError("filter_ids, filter_masks and filter_extended must have the same length")
    if n == 0:
        return None
    filters = []
    for k in range(n):
        f = {"can_id": params.filter_ids[k], "can_mask": params.filter_masks[k]}
        if params.filter_extended:
            f["extended"] = params.filter_extended[k]
        filters.append(f)
    return filters


def open_bus(params: CanBusParams) -> can.BusABC:
    """Open the configured bus. Raises (start-up error) if the interface is unknown or unavailable."""
    return can.Bus(
        interface=params.interface,
        channel=params.channel,
        bitrate=params.bitrate,
        receive_own_messages=params.receive_own_messages,
        can_filters=can_filters(params),
    )


def drain(bus: can.BusABC, max_frames: int = 1000) -> list[can.Message]:
    """Read every frame already queued on ``bus`` without blocking, receive filters applied.

    ``bus.recv(timeout=0)`` is not usable for this: python-can returns ``None`` as soon as it reads
    one frame its software filter rejects, leaving the rest queued. So this uses the interface-level
    contract ``_recv_internal`` / ``_matches_filters`` that every python-can interface implements.
    Bounded by ``max_frames`` so a flood cannot stall a loop; a read error ends this drain (the next
    call tries again) instead of raising into the loop. A bus with a ``drain_queued(max_frames)``
    (the bench's `vilrt_shm`) returns the same frames itself, with fewer reads.
    """
    if (drain_queued := getattr(bus, "drain_queued", None)) is not None:
        try:
            return drain_queued(max_frames)
        except can.CanError:
            return []
    frames = []
    for _ in range(max_frames):
        try:
            msg, already_filtered = bus._recv_internal(timeout=0.0)
        except can.CanError:
            break
        if msg is None:
            break
        if already_filtered or bus._matches_filters(msg):
            frames.append(msg)
    return frames
