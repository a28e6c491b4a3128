"""Text formatters shared across vilrt: the one "value or -" formatter of the tables and panels
(status, dashboard, report, soak), and the one way a program's help takes its description from its
module docstring (the tools, `vilrt sim-server`)."""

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


def doc_summary(doc: str | None) -> str:
    """The first paragraph of a docstring on one line (its lines joined): the description a
    program's `--help` shows, a whole sentence rather than its first line cut off."""
    return " ".join((doc or "").strip().split("\n\n")[0].split())


def table_console():
    """A rich Console for tables: the terminal's width on a terminal, a wide fixed width when the
    output is a file or a pipe (rich's 80 columns would wrap every name, one word per line)."""
    from rich.console import Console

    console = Console()
    return console if console.is_terminal else Console(width=200)
