"""Small 1-D lookup table with linear interpolation, clamped at the ends (plain floats, no numpy,
because the plant calls it a few times per 10 ms step and numpy scalar calls cost more)."""

from __future__ import annotations

from bisect import bisect_right


class Table1D:
    __slots__ = ("xs", "ys")

    def __init__(self, xs: tuple[float, ...], ys: tuple[float, ...]) -> None:
        if len(xs) != len(ys) or len(xs) < 2 or any(b <= a for a, b in zip(xs, xs[1:])):
            raise ValueError("table needs >= 2 strictly increasing breakpoints and as many values")
        self.xs = tuple(float(x) for x in xs)
        self.ys = tuple(float(y) for y in ys)

    def __call__(self, x: float) -> float:
        xs, ys = self.xs, self.ys
        if x <= xs[0]:
            return ys[0]
        if x >= xs[-1]:
            return ys[-1]
        k = bisect_right(xs, x) - 1
        frac = (x - xs[k]) / (xs[k + 1] - xs[k])
        return ys[k] + frac * (ys[k + 1] - ys[k])
