"""`campaign.json` in the campaign's `--out` directory: every run's config (settings, key), status,
attempts with their logs, metrics (per lap and total) and paths, and the run names of the plan
the directory was last run with (``plan``). Written when a campaign starts and after every
finished run (atomically), read back to resume: a run whose key is unchanged and that finished
with its result still on disk is skipped. Runs of earlier plans stay (a later plan may have them
again) but are not reported. Paths inside `--out` (results, attempt logs) are stored relative to
it, so a moved or copied directory resumes and reports as it was.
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

    def __init__(self, out: Path, campaign: Path, plan: list[str]):
        self.path = out / FILE
        self._lock = threading.Lock()
        self.campaign = str(campaign)
        self.plan = plan
        self.runs: dict[str, dict] = load_results(out) if self.path.is_file() else {}
        self._write()

    def finished(self, name: str, key: str) -> bool:
        """True when run `name` already finished with this effective config and its result exists."""
        e = self.runs.get(name)
        return bool(e and e["key"] == key and e["status"] == "done" and e["result"] and Path(e["result"]).exists())

    def record(self, entry: dict) -> None:
        with self._lock:
            self.runs[entry["name"]] = entry
            self._write()

    def current(self) -> list[dict]:
        """The recorded runs of the plan, in its order."""
        return [self.runs[name] for name in self.plan if name in self.runs]

    def _write(self) -> None:
        tmp = self.path.with_suffix(".json.tmp")
        out = self.path.parent
        runs = {name: _paths(e, lambda p: _relative(p, out)) for name, e in self.runs.items()}
        tmp.write_text(json.dumps({"campaign": self.campaign, "plan": self.plan, "runs": runs}, indent=1))
        os.replace(tmp, self.path)


def _relative(path: str, out: Path) -> str:
    """`path` relative to `out` when it lies inside it, else as it is."""
    try:
        return str(Path(path).relative_to(out))
    except ValueError:
        return path


def _paths(entry: dict, convert) -> dict:
    """`entry` with its result and attempt-log paths passed through `convert`."""
    return dict(entry, result=entry["result"] and convert(entry["result"]),
                attempts=[dict(a, log=convert(a["log"])) if a.get("log") else a for a in entry.get("attempts", [])])


def _read(out: Path) -> dict:
    path = out / FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no campaign results here")
    try:
        table = json.loads(path.read_text())
        if not isinstance(table["runs"], dict):
            raise TypeError("runs is not a table")
        table["runs"] = {name: _paths(e, lambda p: str(out / p)) for name, e in table["runs"].items()}
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ConfigError(path, "runs", "a campaign.json written by vilrt campaign", f"{type(exc).__name__}: {exc}") from None
    return table


def load_results(out: Path) -> dict[str, dict]:
    """Every run recorded in a campaign directory, of its last plan and of earlier ones."""
    return _read(out)["runs"]


def plan_results(out: Path) -> tuple[list[dict], int]:
    """The recorded runs of the plan the directory was last run with (every run when campaign.json
    names no plan), and how many runs of earlier plans were left out (for `vilrt campaign --report`)."""
    table = _read(out)
    runs = table["runs"]
    plan = table.get("plan", list(runs))
    return [runs[name] for name in plan if name in runs], len(set(runs) - set(plan))
