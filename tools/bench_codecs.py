#!/usr/bin/env python3
"""The per-cycle encoders, old path against new path in one run (read ratios: this machine is shared).

1. CAN: every message of the actuator and Leaf EV-CAN DBCs encoded and decoded with cantools
   (`encode(scaling=True, strict=False)`, `decode(decode_choices=False)`: the old path) and with
   its precompiled `FrameLayout` (the new one); the UBX messages of every INS epoch parsed by
   pyubx2 and on their precompiled `UbxLayout`.
2. Recorder: one simulated second of every topic of the bench stack's table at its nominal rate
   (random values, 5 % of the floats NaN) in the recorder's batches (one drain per 10 Hz cycle),
   JSON-encoded with the old per-record `json.dumps` of a dict and with the template encoder,
   and ROS 1-encoded (`vilrt.msgs.ros1`, the recorder's), then written to an in-memory MCAP (zstd
   chunks) with the Python `mcap` writer (the old path) or foxglove-sdk's Rust writer
   (`RecordingWriter`'s): records per CPU second for encoding alone and for encoding + MCAP, the
   file size per simulated hour, and reading back (`json.loads` against `Ros1Decoder`, and
   `read_messages` of the whole file); `load_run` of a minute of them through the finished file's
   summary index against the record-by-record scan.

Times are CPU time (time.process_time), median of `--repeats` batches.

    .venv/bin/python tools/bench_codecs.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import random
import sys
import tempfile
from pathlib import Path

import numpy as np
import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from mcap.writer import CompressionType, Writer
from pyubx2 import GET, VALCKSUM, UBXReader
from pyubx2.ubxhelpers import calc_checksum

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_vehicle_side import per_call_us  # noqa: E402  (median CPU us per call, as the vehicle-side bench)

from vilrt.config import load_runtime  # noqa: E402
from vilrt.drivers.dbc import load_dbc  # noqa: E402
from vilrt.drivers.frame_layout import FrameLayout  # noqa: E402
from vilrt.drivers.gnss.ubx import PRECOMPILED  # noqa: E402
from vilrt.drivers.gnss.ubx_layout import UbxLayout, fletcher_ok  # noqa: E402
from vilrt.analysis.recording import read_messages  # noqa: E402
from vilrt.formatting import doc_summary  # noqa: E402
from vilrt.msgs.ros1 import Ros1Decoder, Ros1Encoder, message_definition  # noqa: E402
from vilrt.msgs.schemas import RecordEncoder  # noqa: E402
from vilrt.core.stack import runtime_topics  # noqa: E402

RECORDER_HZ = 10


class DictJsonEncoder:
    """The recorder's encoder before the template one: a dict per record through `json.dumps`."""

    def __init__(self, dtype: np.dtype):
        self.names = dtype.names
        self._convert = []
        for name in self.names:
            field = dtype.fields[name][0]
            if field.shape:
                self._convert.append(self._floats if field.base.kind == "f" else (lambda v: v.tolist()))
            elif field.kind == "S":
                self._convert.append(lambda v: v.decode(errors="replace"))
            elif field.kind == "f":
                self._convert.append(lambda v: v if math.isfinite(v) else None)
            else:
                self._convert.append(None)

    @staticmethod
    def _floats(v: np.ndarray) -> list:
        return np.where(np.isfinite(v), v, None).tolist()

    def encode(self, records: np.ndarray) -> list[bytes]:
        return [json.dumps({n: (c(v) if c else v) for n, c, v in zip(self.names, self._convert, values)},
                           separators=(",", ":"), allow_nan=False).encode() for values in records.tolist()]


def can_rows(repeats: int) -> None:
    print(f"\n{'CAN message':<18}{'cantools enc us':>16}{'layout enc us':>15}{'x':>6}"
          f"{'cantools dec us':>17}{'layout dec us':>15}{'x':>6}")
    rng = random.Random(0)
    for dbc in ("actuators", "leaf_evcan"):
        for msg in load_dbc(dbc).messages:
            layout = FrameLayout(msg)
            values = {s.name: rng.randrange(1 << (s.length - 1)) * s.scale + s.offset for s in msg.signals}
            data = bytes(layout.encode(values))
            old_e = per_call_us(lambda: msg.encode(values, scaling=True, strict=False), 5000, repeats)
            new_e = per_call_us(lambda: layout.encode(values), 5000, repeats)
            old_d = per_call_us(lambda: msg.decode(data, decode_choices=False, scaling=True), 5000, repeats)
            new_d = per_call_us(lambda: layout.decode(data), 5000, repeats)
            print(f"{msg.name:<18}{old_e:>16.2f}{new_e:>15.2f}{old_e / new_e:>6.1f}{old_d:>17.2f}{new_d:>15.2f}"
                  f"{old_d / new_d:>6.1f}")


def ubx_rows(repeats: int) -> None:
    print(f"\n{'UBX message':<18}{'pyubx2 us':>12}{'layout us':>12}{'x':>6}   (checksum + parse of a whole frame)")
    rng = random.Random(0)
    for identity in PRECOMPILED:
        layout = UbxLayout(identity)
        body = bytes((layout.msg_class, layout.msg_id)) + layout.length.to_bytes(2, "little") + rng.randbytes(layout.length)
        frame = b"\xb5\x62" + body + calc_checksum(body)
        old = per_call_us(lambda: UBXReader.parse(frame, validate=VALCKSUM, msgmode=GET), 1000, repeats)
        new = per_call_us(lambda: fletcher_ok(frame) and layout.parse(frame[6:-2]), 1000, repeats)
        print(f"{identity:<18}{old:>12.1f}{new:>12.1f}{old / new:>6.1f}")


def one_second_of_topics(rng: np.random.Generator) -> list[tuple[str, np.ndarray]]:
    """(topic, batch) per recorder cycle of one simulated second, in the recorder's drain order."""
    specs = runtime_topics(load_runtime())
    batches = []
    for cycle in range(RECORDER_HZ):
        for name, spec in specs.items():
            n = int(spec.rate_hz * (cycle + 1) / RECORDER_HZ) - int(spec.rate_hz * cycle / RECORDER_HZ)
            if n == 0:
                continue
            recs = np.zeros(n, spec.dtype)
            for field in spec.dtype.names:
                base = spec.dtype.fields[field][0].base
                shape = recs[field].shape
                if base.kind == "f":
                    v = rng.normal(size=shape) * 100.0
                    v[rng.random(size=shape) < 0.05] = np.nan
                    recs[field] = v
                elif base.kind in "iu":
                    recs[field] = rng.integers(0, 1000, size=shape)
                elif base.kind == "S":
                    recs[field] = b"rtk fixed"
            recs["t_ns"] = (cycle * 100 + np.arange(n)) * 1_000_000
            batches.append((name, recs))
    return batches


def write_mcap(batches, encoders) -> int:
    """Encode and write the batches to an in-memory MCAP like `RecordingWriter`; its size."""
    buf = io.BytesIO()
    writer = Writer(buf, compression=CompressionType.ZSTD, chunk_size=256 * 1024)
    writer.start(profile="vilrt", library="bench")
    channels = {name: writer.register_channel(name, "json", writer.register_schema(name, "jsonschema", b"{}"))
                for name in encoders}
    seq = 0
    for name, recs in batches:
        for t_ns, data in zip(recs["t_ns"].tolist(), encoders[name].encode(recs)):
            seq += 1
            writer.add_message(channels[name], log_time=t_ns, data=data, publish_time=t_ns, sequence=seq)
    writer.finish()
    return buf.tell()


def write_mcap_sdk(batches, encoders, schemas=None) -> int:
    """Encode and write the batches to an in-memory MCAP with foxglove-sdk, as `RecordingWriter`
    (`schemas`: topic -> ROS 1 definition; without: JSON); its size."""
    return len(mcap_sdk_bytes(batches, encoders, schemas))


def mcap_sdk_bytes(batches, encoders, schemas=None) -> bytes:
    buf = io.BytesIO()
    context = foxglove.Context()
    writer = foxglove.open_mcap(buf, context=context, writer_options=MCAPWriteOptions(
        compression=MCAPCompression.Zstd, chunk_size=256 * 1024, profile="vilrt"))

    def channel(name):
        schema = (foxglove.Schema(name=name, encoding="ros1msg", data=schemas[name].encode()) if schemas
                  else foxglove.Schema(name=name, encoding="jsonschema", data=b"{}"))
        return foxglove.Channel(name, schema=schema, message_encoding="ros1" if schemas else "json", context=context).log
    channels = {name: channel(name) for name in encoders}
    for name, recs in batches:
        log = channels[name]
        for t_ns, data in zip(recs["t_ns"].tolist(), encoders[name].encode(recs)):
            log(data, log_time=t_ns)
    writer.close()
    return buf.getvalue()


def recorder_rows(repeats: int) -> None:
    batches = one_second_of_topics(np.random.default_rng(0))
    records = sum(len(b) for _, b in batches)
    specs = runtime_topics(load_runtime())
    dtypes = {name: recs.dtype for name, recs in batches}
    definitions = {name: message_definition(specs[name]) for name in dtypes}
    ros1_write = lambda b, e: write_mcap_sdk(b, e, definitions)  # noqa: E731
    paths = {"old (dict + json.dumps)": ({n: DictJsonEncoder(d) for n, d in dtypes.items()}, write_mcap),
             "template, mcap (py)": ({n: RecordEncoder(d) for n, d in dtypes.items()}, write_mcap),
             "template, foxglove-sdk": ({n: RecordEncoder(d) for n, d in dtypes.items()}, write_mcap_sdk),
             "ROS 1, foxglove-sdk": ({n: Ros1Encoder(d) for n, d in dtypes.items()}, ros1_write)}
    old_bytes = [e.encode(r) for e, r in ((paths["old (dict + json.dumps)"][0][n], r) for n, r in batches)]
    new_bytes = [e.encode(r) for e, r in ((paths["template, foxglove-sdk"][0][n], r) for n, r in batches)]
    assert old_bytes == new_bytes, "the encoders disagree"
    print(f"\nrecorder: one simulated second of the bench stack's topics = {records} records in "
          f"{len(batches)} batches (10 Hz drains)")
    print(f"{'encoder':<26}{'encode rec/s':>14}{'us/rec':>8}{'+ MCAP rec/s':>14}{'us/rec':>8}{'MB / sim h':>12}")
    base = None
    for label, (encoders, write) in paths.items():
        enc = per_call_us(lambda: [encoders[n].encode(r) for n, r in batches], 1, repeats) / records
        full = per_call_us(lambda: write(batches, encoders), 1, repeats) / records
        size_mb_h = write(batches, encoders) * 3600 / 1e6
        base = base or (enc, full)
        print(f"{label:<26}{1e6 / enc:>14.0f}{enc:>8.2f}{1e6 / full:>14.0f}{full:>8.2f}{size_mb_h:>12.0f}"
              f"   (x{base[0] / enc:.1f} encode, x{base[1] / full:.1f} with MCAP)")
    decode_rows(batches, records, definitions, paths, repeats)
    report_load_rows(batches, definitions, paths["ROS 1, foxglove-sdk"][0], repeats)


def decode_rows(batches, records, definitions, paths, repeats: int) -> None:
    """Reading the same records back: the message decoders alone, and `read_messages` of the file."""
    json_msgs = [m for e, (n, r) in ((paths["template, foxglove-sdk"][0][n], (n, r)) for n, r in batches)
                 for m in e.encode(r)]
    decoders = {n: Ros1Decoder(d).decode for n, d in definitions.items()}
    ros1_msgs = [(decoders[n], m) for n, r in batches for m in paths["ROS 1, foxglove-sdk"][0][n].encode(r)]
    assert [json.loads(m) for m in json_msgs] == [d(m) for d, m in ros1_msgs], "the decoders disagree"
    files = {"template JSON": mcap_sdk_bytes(batches, paths["template, foxglove-sdk"][0]),
             "ROS 1": mcap_sdk_bytes(batches, paths["ROS 1, foxglove-sdk"][0], definitions)}
    print(f"\n{'reading back':<26}{'decode rec/s':>14}{'us/rec':>8}{'read_messages rec/s':>21}{'us/rec':>8}")
    decode = {"template JSON": lambda: [json.loads(m) for m in json_msgs],
              "ROS 1": lambda: [d(m) for d, m in ros1_msgs]}
    with tempfile.TemporaryDirectory() as tmp:
        for label, data in files.items():
            path = Path(tmp) / "r.mcap"
            path.write_bytes(data)
            dec = per_call_us(decode[label], 1, repeats) / records
            read = per_call_us(lambda: sum(1 for _ in read_messages(path)), 1, repeats) / records
            print(f"{label:<26}{1e6 / dec:>14.0f}{dec:>8.2f}{1e6 / read:>21.0f}{read:>8.2f}")


def report_load_rows(batches, definitions, encoders, repeats: int, seconds: int = 60) -> None:
    """`load_run` (the report's and the campaign's scoring) of `seconds` simulated seconds: a finished
    file read through its summary index (only the report's topics) against the record-by-record
    scan, which a file cut short gets (the same bytes without their last one)."""
    from vilrt.analysis.report import load_run

    longer = []
    for k in range(seconds):
        for name, recs in batches:
            shifted = recs.copy()
            shifted["t_ns"] += k * 1_000_000_000
            longer.append((name, shifted))
    data = mcap_sdk_bytes(longer, encoders, definitions)
    print(f"\nload_run of {seconds} simulated s ({sum(len(r) for _, r in longer)} records, {len(data) / 1e6:.1f} MB)")
    print(f"{'path':<26}{'ms per load':>12}")
    with tempfile.TemporaryDirectory() as tmp:
        full, cut = Path(tmp) / "full.mcap", Path(tmp) / "cut.mcap"
        full.write_bytes(data)
        cut.write_bytes(data[:-1])
        scan = per_call_us(lambda: load_run(cut), 1, repeats) / 1e3
        indexed = per_call_us(lambda: load_run(full), 1, repeats) / 1e3
    print(f"{'scan (old)':<26}{scan:>12.0f}")
    print(f"{'summary index':<26}{indexed:>12.0f}   (x{scan / indexed:.1f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--repeats", type=int, default=5, help="timed batches per row; the median is shown (default %(default)s)")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs (CPU time, median of {args.repeats})")
    can_rows(args.repeats)
    ubx_rows(args.repeats)
    recorder_rows(args.repeats)


if __name__ == "__main__":
    main()
