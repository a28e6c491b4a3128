"""Campaign files (`etc/campaigns/*.toml`) -> the run list.

    [campaign]                      # how every run goes (CampaignSettings)
    kind = "stack"                  # "stack": `vilrt start --fast` runs; "ring": the simulation server alone
    seeds = [1, 2]                  # repetitions: each combination of the axes once per seed
    seed_keys = ["sim_server.sumo.seed"]   # the keys that take the repetition's seed (required with 2+ seeds)
    duration_s = 950.0              # cap on a run's simulated seconds
    laps = 3                        # the scenario ends after this many ego laps (default: sim_server.toml)
    stall_s = 300.0                 # a stack run whose simulated time stands still this long (wall s) is killed

    [base]                          # the base experiment: any key of the one dotted namespace
    scenario = "us06"               # shorthands: scenario, vehicle, controller (-> experiment.*)
    controllers.mpc_u.q_a = 3000

    [axes]                          # a list of values per key; the product of the axes is the run list
    controller = ["wie", "mpc-u"]   # the paper's controller names are accepted
    vehicle = ["icev", "ev"]

Every run is checked before any starts, as `vilrt start` checks its config (runtime config,
every sub-config file with the run's overrides); an error names the campaign file and the key
(`axes.controllers.mpc_u.nope`), and `vilrt campaign` exits 2.
"""

from __future__ import annotations

import itertools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from vilrt.config import ConfigError, between, build, load_runtime, read_toml, sub_config_key
from vilrt.control.following_params import controller_kind

SHORTHANDS = {"scenario": "experiment.scenario", "vehicle": "experiment.vehicle", "controller": "experiment.controller"}
SECTIONS = ("campaign", "base", "axes")


@dataclass(frozen=True, slots=True)
class CampaignSettings:
    """The `[campaign]` table."""

    kind: Literal["stack", "ring"] = "stack"
    seeds: tuple[int, ...] = (0,)
    seed_keys: tuple[str, ...] = ()
    duration_s: float = between(1.0, 1e6, 3600.0)  # cap on each run's simulated seconds
    laps: int | None = between(1, 1000, None)  # None: each scenario's own (sim_server.toml)
    config: str = ""  # the runtime config, relative to the campaign file ("": the packaged etc/vilrt.toml)
    # wall seconds a stack run may go without its simulated time advancing before it is killed (and
    # retried once): a hang no process watchdog sees (fused: a body stuck in native code)
    stall_s: float = between(1.0, 86400.0, 300.0)


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: its settings (dotted key -> value) and how long it may go."""

    name: str
    settings: dict[str, Any]
    seed: int
    kind: str
    duration_s: float
    laps: int | None
    config: str | None  # runtime config path (None: the default)
    sources: dict[str, str] = field(default_factory=dict)  # dotted key -> where the campaign file sets it
    stall_s: float = 300.0  # stack runs: killed when their simulated time stands still this long (wall s)

    @property
    def overrides(self) -> tuple[str, ...]:
        return overrides_of(self.settings)


def overrides_of(settings: dict[str, Any]) -> tuple[str, ...]:
    """A run's `--set` overrides ("key=value", values in TOML syntax) from its settings."""
    return tuple(f"{k}={json.dumps(v)}" for k, v in settings.items())


def experiment_of(settings: dict[str, Any], config: str | None) -> tuple[str, str, str]:
    """(scenario, vehicle, controller) of a run, from its effective runtime config."""
    exp = load_runtime(config, overrides_of(settings)).experiment
    return exp.scenario, exp.vehicle, exp.controller


@dataclass(frozen=True)
class Plan:
    path: Path
    settings: CampaignSettings
    runs: tuple[RunSpec, ...]


def _flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested TOML tables -> dotted keys (a leaf is any value that is not a table)."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            out.update(_flatten(value, dotted))
        else:
            out[dotted] = value
    return out


def _normalise(key: str, value: Any) -> tuple[str, Any]:
    """Shorthand keys to their dotted names; the paper's controller names to the config's."""
    key = SHORTHANDS.get(key, key)
    if key == "experiment.controller" and isinstance(value, str):
        value = controller_kind(value)
    return key, value


def load_plan(path: Path | str) -> Plan:
    """The campaign file's run list, every run checked (ConfigError naming the file and key)."""
    path = Path(path)
    table = read_toml(path)
    for key in table:
        if key not in SECTIONS:
            raise ConfigError(path, key, "one of the tables " + ", ".join(SECTIONS), "an unknown key")
    settings = build(CampaignSettings, table.get("campaign", {}), file=path, prefix="campaign")
    _check_seeds(path, settings)
    config = str((path.parent / settings.config).resolve()) if settings.config else None
    base, sources = {}, {}
    for key, value in _flatten(table.get("base", {})).items():
        k, v = _normalise(key, value)
        base[k], sources[k] = v, f"base.{key}"
    axes: dict[str, list] = {}
    for key, values in _flatten(table.get("axes", {})).items():
        if not isinstance(values, list) or not values:
            raise ConfigError(path, f"axes.{key}", "a non-empty array of values", repr(values))
        k = _normalise(key, values[0])[0]
        axes[k], sources[k] = [_normalise(key, v)[1] for v in values], f"axes.{key}"
        if twice := _repeated(axes[k]):
            raise ConfigError(path, f"axes.{key}", "distinct values", f"{values!r} ({twice[0]!r} twice)")
    for i, key in enumerate(settings.seed_keys):
        sources[key] = f"campaign.seed_keys[{i}]"
    runs = []
    for combo in itertools.product(*axes.values()):
        for seed in settings.seeds:
            values = dict(base) | dict(zip(axes, combo)) | {k: seed for k in settings.seed_keys}
            label = "-".join(str(v) for v in combo) or "base"
            name = f"{label}-s{seed}" if len(settings.seeds) > 1 or settings.seed_keys else label
            runs.append(RunSpec(name, values, seed, settings.kind, settings.duration_s, settings.laps, config, sources,
                                settings.stall_s))
    names = [r.name for r in runs]
    if twice := _repeated(names):
        raise ConfigError(path, "axes", "axis values that name runs apart", f"two runs named {twice[0]!r}")
    for run in runs:
        check_run(path, run)
    return Plan(path, settings, tuple(runs))


def _repeated(values: list) -> list:
    """The values of `values` that occur again after their first place."""
    return [v for i, v in enumerate(values) if v in values[:i]]


def _check_seeds(path: Path, settings: CampaignSettings) -> None:
    """Seeds that give distinct runs: some, none twice, and keys to take them when there are several."""
    if not settings.seeds:
        raise ConfigError(path, "campaign.seeds", "a non-empty array of seeds", "[]")
    if twice := _repeated(list(settings.seeds)):
        raise ConfigError(path, "campaign.seeds", "distinct seeds", f"{list(settings.seeds)!r} ({twice[0]} twice)")
    if len(settings.seeds) > 1 and not settings.seed_keys:
        raise ConfigError(path, "campaign.seed_keys", "the keys that take each repetition's seed (e.g. "
                          '["sim_server.sumo.seed"]): without them every seed runs the same run', "none")


def check_run(path: Path, run: RunSpec) -> None:
    """Validate one run as its processes will load it; errors name the campaign key that set it."""
    saved = dict(os.environ)
    try:
        runtime = load_runtime(run.config, run.overrides)
        if run.kind == "stack":
            from vilrt.core.preflight import preflight

            preflight(runtime)
        else:
            from vilrt.campaign.ring_road import ring_setup

            ring_setup(runtime)
    except ConfigError as exc:
        raise _blame(path, run, exc) from None
    finally:
        os.environ.clear()
        os.environ.update(saved)


def _blame(path: Path, run: RunSpec, exc: ConfigError) -> ConfigError:
    """The error of a run's config, named by the campaign key that caused it (when one did): the
    key's file is the error's and the key is the error's key, inside it or a table on its way."""
    from vilrt.config import DEFAULT_CONFIG, find_config

    etc = load_runtime(run.config).etc_dir
    runtime_file = Path(run.config or DEFAULT_CONFIG).resolve()
    for key, source in run.sources.items():
        named = sub_config_key(etc, key)
        file, inner = (find_config(named[0], etc), named[1]) if named else (runtime_file, key)
        related = exc.key in (inner, key) or exc.key.startswith(inner + ".") or inner.startswith(exc.key + ".")
        if Path(exc.file).resolve() == file.resolve() and related:
            return ConfigError(path, source, exc.expected, f"{exc.found} (run {run.name}, {exc.file})")
    return ConfigError(path, f"run {run.name}", "a valid configuration", str(exc))
