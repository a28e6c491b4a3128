"""The one "value or -" formatter of the tables and panels (status, dashboard, report, soak)."""

from __future__ import annotations

import math
import numbers

DASH = "-"


def value_or_dash(value, spec: str, unit: str = "", dash: str = DASH) -> str:
    """`value` formatted with `spec` (and ` unit`), or `dash` when it is missing, NaN or infinite
    (an integer stays one, for specs like "d")."""
    if value is None or not math.isfinite(float(value)):
        return dash
    number = int(value) if isinstance(value, numbers.Integral) else float(value)
    return f"{number:{spec}}{' ' + unit if unit else ''}"
