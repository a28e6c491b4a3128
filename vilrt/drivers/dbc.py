"""Load the DBC files shipped inside the package (``vilrt/data/dbc/``, also reachable as ``etc/dbc``).

The DBCs are package data, so an installed vilrt finds them without a source tree; ``etc/dbc`` in
the repository is a symlink to the same directory so there is exactly one copy.
"""

from __future__ import annotations

from functools import cache
from importlib import resources

import cantools


@cache
def load_dbc(name: str) -> cantools.database.can.Database:
    """Parse ``vilrt/data/dbc/<name>.dbc`` once per process (``name`` e.g. ``"actuators"``)."""
    text = resources.files("vilrt").joinpath("data", "dbc", f"{name}.dbc").read_text(encoding="utf-8")
    return cantools.database.load_string(text, database_format="dbc")
