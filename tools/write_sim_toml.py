"""Write etc/sim_server.toml and etc/simlink.toml from the dataclass defaults in vilrt/sim/params.py
(keeps the TOML files 1:1 with the dataclasses; tests/test_sim_config.py checks they agree).

    PYTHONPATH=. python tools/write_sim_toml.py
"""

from __future__ import annotations

from dataclasses import fields, is_dataclass
from pathlib import Path

from vilrt.sim.params import SimLinkParams, SimServerParams

ETC = Path(__file__).resolve().parents[1] / "etc"
FILES = {
    "sim_server.toml": (SimServerParams, "vilrt sim-server"),
    "simlink.toml": (SimLinkParams, "simlink client"),
}


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    return repr(v)


def _emit(obj, prefix: str, out: list[str]) -> None:
    nested = []
    if prefix:
        out.append(f"\n[{prefix}]")
    for f in fields(obj):
        v = getattr(obj, f.name)
        if is_dataclass(v):
            nested.append((f.name, v))
        else:
            out.append(f"{f.name} = {_value(v)}")
    for name, v in nested:
        _emit(v, f"{prefix}.{name}" if prefix else name, out)


def render(cls, title: str) -> str:
    out = [f"# {title}: {cls.__name__} (vilrt/sim/params.py); defaults are the paper's values, see the dataclass docs"]
    _emit(cls(), "", out)
    return "\n".join(out) + "\n"


def main() -> None:
    for name, (cls, title) in FILES.items():
        (ETC / name).write_text(render(cls, title))


if __name__ == "__main__":
    main()
