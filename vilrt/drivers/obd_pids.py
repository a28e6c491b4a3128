"""SAE J1979 mode 01 PIDs used by vilrt: scalings shared by the ECU emulator (encode) and the
OBD logger (decode). Formulas as in brendan-w/python-OBD ``obd/decoders.py`` (A, B = data bytes):

| PID  | signal                         | decode                  | resolution |
|------|--------------------------------|-------------------------|------------|
| 0x0C | engine speed [rpm]             | (256A+B)/4              | 0.25 rpm   |
| 0x0D | vehicle speed [km/h]           | A                       | 1 km/h     |
| 0x10 | MAF [g/s]                      | (256A+B)/100            | 0.01 g/s   |
| 0x44 | commanded equivalence ratio    | (256A+B)*2/65536        | 3.05e-5    |
| 0x06 | STFT bank 1 [%]                | (A-128)*100/128         | 0.78 %     |
| 0x07 | LTFT bank 1 [%]                | (A-128)*100/128         | 0.78 %     |
| 0x00, 0x20, 0x40 | supported-PID bitmaps of the next 32 PIDs (4 bytes)             |

Encoding rounds to the nearest raw value and clamps to the raw range, so a decoded value is within
half a resolution step of the truth (or at the range limit).
"""

from __future__ import annotations

from typing import NamedTuple


class PidSpec(NamedTuple):
    name: str
    n_bytes: int
    scale: float  # physical = (raw - offset) * scale
    offset: int


PIDS: dict[int, PidSpec] = {
    0x0C: PidSpec("engine_rpm", 2, 0.25, 0),
    0x0D: PidSpec("speed_kmh", 1, 1.0, 0),
    0x10: PidSpec("maf_gps", 2, 0.01, 0),
    0x44: PidSpec("lambda_cmd", 2, 2.0 / 65536.0, 0),
    0x06: PidSpec("stft_pct", 1, 100.0 / 128.0, 128),
    0x07: PidSpec("ltft_pct", 1, 100.0 / 128.0, 128),
}
BITMAP_PIDS = (0x00, 0x20, 0x40, 0x60)


def encode_pid(pid: int, value: float) -> bytes:
    """Physical value -> data bytes (rounded, clamped). ``pid`` must be in :data:`PIDS`."""
    spec = PIDS[pid]
    raw_max = (1 << (8 * spec.n_bytes)) - 1
    if value != value:  # NaN: report the neutral raw value rather than garbage
        value = 0.0
    raw = min(raw_max, max(0, round(value / spec.scale) + spec.offset))
    return raw.to_bytes(spec.n_bytes, "big")


def decode_pid(pid: int, data: bytes | bytearray) -> float:
    """Data bytes -> physical value; raises ValueError on an unknown PID or wrong length."""
    spec = PIDS.get(pid)
    if spec is None or len(data) != spec.n_bytes:
        raise ValueError(f"PID 0x{pid:02X}: unexpected data {bytes(data).hex()}")
    return (int.from_bytes(data, "big") - spec.offset) * spec.scale


def encode_supported_bitmap(base: int, supported: set[int]) -> bytes:
    """Bitmap answer to PID ``base`` (0x00, 0x20, ...): bit 31 = PID base+1, ..., bit 0 = base+0x20."""
    bits = 0
    for pid in supported:
        if base < pid <= base + 0x20:
            bits |= 1 << (32 - (pid - base))
    return bits.to_bytes(4, "big")


def decode_supported_bitmap(base: int, data: bytes | bytearray) -> set[int]:
    if len(data) != 4:
        raise ValueError("supported-PID bitmap must be 4 bytes")
    bits = int.from_bytes(data, "big")
    return {base + k for k in range(1, 33) if bits & (1 << (32 - k))}
