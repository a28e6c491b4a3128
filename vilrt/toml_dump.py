"""Dump a (nested) parameter dataclass as TOML whose tables and keys map 1:1 onto its fields.

The one TOML writer of vilrt: tools/write_default_toml.py (etc/ defaults), tools/calibrate_energy.py
(energy config) and tools/calibrate_pedals.py (pedal maps) write their files with :func:`to_toml`;
reading back is the lead's ``vilrt.config`` loader. Sub-tables get their dataclass docstring as a
comment; integer fields named in ``HEX_FIELDS`` (CAN/OBD identifiers) are written in hex.
"""

from __future__ import annotations

import dataclasses

HEX_FIELDS = ("pids", "filter_ids", "filter_masks", "ecu_address_29bit")


def _value(v: object, hex_ints: bool = False) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, int):
        return f"0x{v:02X}" if hex_ints else str(v)
    if isinstance(v, tuple):
        return "[" + ", ".join(_value(x, hex_ints) for x in v) + "]"
    raise TypeError(f"unsupported TOML value {v!r}")


def _tables(obj: object, prefix: str, out: list[str]) -> None:
    scalars, nested = [], []
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        (nested if dataclasses.is_dataclass(v) else scalars).append((f.name, v))
    if scalars:
        name = type(obj).__name__
        doc = (type(obj).__doc__ or "").strip()
        out.append("")
        if prefix:
            out.append(f"# {name}" if doc.startswith(name + "(") else f"# {name}: " + " ".join(doc.split()))
            out.append(f"[{prefix}]")
        out.extend(f"{k} = {_value(v, k in HEX_FIELDS)}" for k, v in scalars)
    for k, v in nested:
        _tables(v, f"{prefix}.{k}" if prefix else k, out)


def to_toml(obj: object, header: list[str]) -> str:
    """TOML text of ``obj`` with ``header`` lines as leading comments."""
    out = [f"# {line}" for line in header]
    _tables(obj, "", out)
    return "\n".join(out).replace("\n\n\n", "\n\n") + "\n"
