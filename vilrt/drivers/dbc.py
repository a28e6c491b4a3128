"""Load the DBC files ``dbc/<name>.dbc`` of the run's config directory, else the packaged defaults
(``vilrt/etc/dbc/``, package data, so an installed vilrt finds them without a source tree), through
`vilrt.config.find_config` like every other config file.
"""

from __future__ import annotations

from functools import cache

import cantools

from vilrt.config import find_config


@cache
def load_dbc(name: str) -> cantools.database.can.Database:
    """Parse ``dbc/<name>.dbc`` (`find_config`) once per process (``name`` e.g. ``"actuators"``)."""
    text = find_config(f"dbc/{name}.dbc").read_text(encoding="utf-8")
    return cantools.database.load_string(text, database_format="dbc")
