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


seconds = positive("seconds")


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
