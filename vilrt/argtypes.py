"""Argument types of vilrt's command lines (argparse ``type=``): each turns the text into the value
or refuses it with a one-line usage error (exit 2) that says what it expected.

    p.add_argument("--duration", type=seconds)
    p.add_argument("--count", type=whole(1, "records"))
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def positive(what: str) -> Callable[[str], float]:
    """A finite number > 0 of `what` (e.g. "seconds")."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"expected {what} > 0, got {text!r}")
        return value

    parse.__name__ = what
    return parse


UNITS = {"h": 3600.0, "m": 60.0, "s": 1.0}


def seconds(text: str) -> float:
    """A finite duration > 0 in seconds, bare or with a unit: 90, 600s, 30m, 1h."""
    t = text.strip().lower()
    scale = UNITS.get(t[-1:])
    try:
        value = float(t[:-1] if scale else t) * (scale or 1.0)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected seconds > 0 (90, 600s, 30m, 1h), got {text!r}")
    return value


def whole(lo: int, what: str, hi: int | None = None) -> Callable[[str], int]:
    """A whole number of `what` >= `lo` (and <= `hi` when given)."""
    bounds = f">= {lo}" if hi is None else f"{lo}..{hi}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"expected a whole number {bounds} ({what}), got {text!r}")
        return value

    parse.__name__ = what
    return parse


port = whole(0, "port", 65535)
