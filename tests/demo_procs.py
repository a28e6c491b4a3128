"""Demonstration processes (test fixtures of the demo stack, `demo_stack.DEMO`) that exercise the runtime.

- `demo_signal` (10 Hz) publishes a deterministic chirp on `demo.signal`;
- `demo_tracker` (100 Hz) follows the newest signal record with a first-order filter (the
  `latest()` pattern of a controller), rejects input older than `STALE_AFTER_NS`, publishes
  `demo.tracked`;
- `demo_monitor` (1 Hz) consumes every `demo.tracked` record in order (the `next()` pattern of
  a recorder) and publishes counts and the records it lost.

Each factory takes a `ProcessContext` and returns the loop body `step(now_ns)`.
"""

from __future__ import annotations

import math

from vilrt.core.runner import ProcessContext

STALE_AFTER_NS = 500_000_000
TRACKER_TIME_CONSTANT_S = 0.2


def demo_signal(ctx: ProcessContext):
    out = ctx.writer("demo.signal")
    rec = out.record
    index = 0

    def step(now_ns: int) -> None:
        nonlocal index
        t = now_ns * 1e-9
        rec["t_ns"] = now_ns
        rec["value"] = math.sin(0.2 * t + 0.05 * t * t)
        rec["rate"] = math.cos(0.2 * t + 0.05 * t * t) * (0.2 + 0.1 * t)
        rec["index"] = index
        out.publish()
        index += 1

    return step


def demo_tracker(ctx: ProcessContext):
    signal_in = ctx.reader("demo.signal")
    out = ctx.writer("demo.tracked")
    rec = out.record
    dt = 1.0 / ctx.process.rate_hz
    gain = dt / (TRACKER_TIME_CONSTANT_S + dt)
    state = {"value": 0.0}

    def step(now_ns: int) -> None:
        sig = signal_in.latest()
        rec["t_ns"] = now_ns
        if sig is None or now_ns - int(sig["t_ns"]) > STALE_AFTER_NS:
            rec["stale"] = 1
            rec["input_age_s"] = math.inf if sig is None else (now_ns - int(sig["t_ns"])) * 1e-9
        else:
            target = float(sig["value"])
            state["value"] += gain * (target - state["value"])
            rec["stale"] = 0
            rec["input_age_s"] = (now_ns - int(sig["t_ns"])) * 1e-9
            rec["error"] = target - state["value"]
        rec["value"] = state["value"]
        out.publish()

    return step


def demo_monitor(ctx: ProcessContext):
    tracked = ctx.reader("demo.tracked")
    out = ctx.writer("demo.stats")
    rec = out.record
    totals = {"received": 0, "abs_error": 0.0}

    def step(now_ns: int) -> None:
        while (r := tracked.next()) is not None:
            totals["received"] += 1
            totals["abs_error"] += abs(float(r["error"]))
        rec["t_ns"] = now_ns
        rec["received"] = totals["received"]
        rec["lost"] = tracked.lost
        rec["mean_error"] = totals["abs_error"] / max(1, totals["received"])
        out.publish()

    return step
