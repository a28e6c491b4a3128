"""recorder: every topic of the table into one MCAP file per run (`<run_dir>/recording.mcap`).

Each cycle drains every topic in order (`next_batch`); a reader lapped by its writer counts what
it lost. A (re)started recorder begins `RECORDER_GAP_S` of records back in each ring
(`vilrt.msgs.topics.replay_start`), and the rings hold `RING_MARGIN` times that (`ring_depth`), so a
killed recorder loses nothing and no writer overwrites a record before the new one reads it: the
new file repeats what the old one had drained but not yet flushed. Every file the run loaded,
its overrides, the package version and git revision are embedded (metadata `vilrt.inputs`, `vilrt.analysis.provenance`). The file is
flushed and fsynced at least every `FLUSH_PERIOD_NS` of real time. The summary at the end holds,
per topic, the records lost (`lost.<topic>`) and the topic's write count at the last drain
(`records.<topic>`: the records a complete set of this run's files holds).
"""

from __future__ import annotations

import dataclasses
import json
import time

from vilrt.analysis import provenance
from vilrt.analysis.recording import RecordingWriter, new_recording_path
from vilrt.core.runner import ProcessContext
from vilrt.msgs.topics import replay_start
from vilrt.track import experiment_track

FLUSH_PERIOD_NS = 1_000_000_000


class Recorder:
    def __init__(self, ctx: ProcessContext):
        specs = list(ctx.topics.values())
        self.readers = {spec.name: ctx.reader(spec.name) for spec in specs}
        for spec in specs:  # from the start of the run (or the worst gap back), not from now
            reader = self.readers[spec.name]
            reader.cursor = replay_start(spec, reader.write_count)
        self.path = new_recording_path(ctx.run_dir)
        self.writer = RecordingWriter(self.path, specs, ctx.runtime.source, {
            "namespace": ctx.ns.name, "clock": ctx.runtime.clock.mode, "process": ctx.process.name,
            "overrides": json.dumps(list(ctx.runtime.overrides)),
            "experiment": json.dumps(dataclasses.asdict(ctx.runtime.experiment)),  # in effect, overrides applied
            "lap_length_m": f"{experiment_track(ctx.runtime.experiment.track).lap_length_m:.3f}"}, {provenance.METADATA: provenance.snapshot(ctx.runtime)})
        self._next_flush = time.monotonic_ns() + FLUSH_PERIOD_NS
        ctx.log.info("recording to %s", self.path)

    def __call__(self, now_ns: int) -> None:
        for name, reader in self.readers.items():
            while len(batch := reader.next_batch(reader.depth)):
                self.writer.write(name, batch)
        if time.monotonic_ns() >= self._next_flush:
            self.writer.flush()
            self._next_flush = time.monotonic_ns() + FLUSH_PERIOD_NS

    def close(self) -> None:
        self(0)
        self.writer.close({f"lost.{name}": str(r.lost) for name, r in self.readers.items()}
                          | {f"records.{name}": str(r.cursor) for name, r in self.readers.items()}
                          | {"messages": str(self.writer.messages)})


def recorder(ctx: ProcessContext) -> Recorder:
    return Recorder(ctx)
