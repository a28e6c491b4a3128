"""`campaign.json` in the campaign's `--out` directory: every run's config (settings, key), status,
attempts with their logs, metrics (per lap and total) and paths. Written after every finished
run (atomically), read back to resume: a run whose key is unchanged and that finished with its
result still on disk is skipped.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path

from vilrt.config import ConfigError

FILE = "campaign.json"


class Results:
    """The runs of one `--out` directory, by run name."""

    def __init__(self, out: Path, campaign: Path):
        self.path = out / FILE
        self._lock = threading.Lock()
        self.campaign = str(campaign)
        self.runs: dict[str, dict] = load_results(out) if self.path.is_file() else {}

    def finished(self, name: str, key: str) -> bool:
        """True when run `name` already finished with this effective config and its result exists."""
        e = self.runs.get(name)
        return bool(e and e["key"] == key and e["status"] == "done" and e["result"] and Path(e["result"]).exists())

    def record(self, entry: dict) -> None:
        with self._lock:
            self.runs[entry["name"]] = entry
            tmp = self.path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps({"campaign": self.campaign, "runs": self.runs}, indent=1))
            os.replace(tmp, self.path)


def load_results(out: Path) -> dict[str, dict]:
    """The runs of a finished campaign directory (for `vilrt campaign --report`)."""
    path = out / FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no campaign results here")
    try:
        runs = json.loads(path.read_text())["runs"]
        if not isinstance(runs, dict):
            raise TypeError("runs is not a table")
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(path, "runs", "a campaign.json written by vilrt campaign", f"{type(exc).__name__}: {exc}") from None
    return runs
