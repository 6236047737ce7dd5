"""What a sweep is: a grid of config settings x seeds, parsed and checked before anything is written.

``--grid agent.learning_rate=[1e-4,5e-4]`` (repeatable: the settings are the product of all grids),
``--seeds 0-4`` (or ``0,3,7`` or ``2``), and an optional ``sweep:`` section in the config file with
the same fields (command-line values win)::

    sweep:
      grid: {agent.learning_rate: [1.0e-4, 5.0e-4]}
      seeds: 0-2
      scheduler: asha          # none | asha | median
      cpus_per_trial: 1
      metric: mean_return      # or another number of metrics.json, e.g. in_zone_fraction

Every trial's config is resolved here (the task's training config with the setting's and the seed's
overrides), so a grid key the schema does not know, or a value it refuses, stops the sweep with one
line before any folder exists.
"""

from __future__ import annotations

import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from pixelpilot.config import RunConfig, config_from_dict, load_config, validate_section
from pixelpilot.config.loader import parse_yaml
from pixelpilot.config.schema import MAX_SEED
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import read_text
from pixelpilot.tasks.registry import TaskOptions, get_task
from pixelpilot.tasks.runner import load_task

MAX_TRIALS = 10_000
SCHEDULERS = ("none", "asha", "median")


class SweepSection(BaseModel):
    """The config file's ``sweep:`` section (read by ``pixelpilot sweep`` only; trials never see it)."""

    model_config = ConfigDict(extra="forbid")
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    seeds: str | int | list[int] | None = None
    scheduler: Literal["none", "asha", "median"] | None = None
    cpus_per_trial: float | None = Field(None, gt=0)
    address: str | None = None
    metric: str | None = None      # the table's number from each run's metrics.json (default mean_return)


def parse_seeds(text: str | int | list, flag: str = "--seeds") -> list[int]:
    """'0-4' -> [0..4], '0,3,7' -> [0, 3, 7], '2' -> [2] (also an int or a list from YAML)."""
    fix = f"{flag} takes a range like 0-4, a list like 0,3,7 or one seed like 2 (whole numbers 0 to {MAX_SEED:,})"
    if isinstance(text, bool):
        raise PixelpilotError(f"{flag} {text!r}: {fix}")
    if isinstance(text, int):
        items: list = [text]
    elif isinstance(text, list):
        items = text
    else:
        s = str(text).strip()
        m = re.fullmatch(r"(\d+)\s*-\s*(\d+)", s)
        if m:
            lo, hi = int(m.group(1)), int(m.group(2))
            if lo > hi or hi - lo >= MAX_TRIALS:
                raise PixelpilotError(f"{flag} {s}: the range must go up (low-high) and hold at most "
                                      f"{MAX_TRIALS:,} seeds; {fix}")
            items = list(range(lo, hi + 1))
        elif re.fullmatch(r"\d+(\s*,\s*\d+)*", s):
            items = [int(x) for x in s.split(",")]
        else:
            raise PixelpilotError(f"{flag} {s!r}: {fix}")
    if not items or any(isinstance(x, bool) or not isinstance(x, int) or not 0 <= x <= MAX_SEED for x in items):
        raise PixelpilotError(f"{flag} {text!r}: {fix}")
    if len(set(items)) != len(items):
        raise PixelpilotError(f"{flag} {text!r}: a seed is listed twice; list each seed once")
    return list(items)


def parse_grid(items: list[str]) -> dict[str, list[Any]]:
    """['agent.learning_rate=[1e-4,5e-4]', ...] -> {key: [values]} (values are YAML, as in --set)."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key or not re.fullmatch(r"[A-Za-z_][\w.]*", key):
            raise PixelpilotError(f"--grid {item!r}: write KEY=[V1,V2,...], e.g. --grid agent.learning_rate=[1e-4,5e-4]")
        try:
            values = parse_yaml(text, source=f"--grid {key}")
        except PixelpilotError:
            values = None
        if not isinstance(values, list) or not values:
            raise PixelpilotError(f"--grid {item!r}: the values must be a non-empty YAML list, e.g. "
                                  f"--grid {key}=[1e-4,5e-4]")
        if key in grid:
            raise PixelpilotError(f"--grid {key} is given twice; give each key once with all its values")
        grid[key] = values
    return grid


def _yaml_value(v: Any) -> str:
    return json.dumps(v)  # JSON is YAML: --set key=<json> round-trips numbers, strings, lists


def setting_name(index: int, setting: dict[str, Any]) -> str:
    """A folder name for a setting: '00_agent.learning_rate=0.0001' (unsafe characters replaced)."""
    body = ",".join(f"{k}={v}" for k, v in setting.items()) or "base"
    return f"{index:02d}_" + re.sub(r"[^A-Za-z0-9._=,+-]", "_", body)[:100]


@dataclass
class SweepOptions:
    """What ``pixelpilot sweep`` was asked (its flags; the config's ``sweep:`` section fills the rest)."""

    out: Path
    config: Path | None = None
    task: str | None = None
    grid: list[str] = field(default_factory=list)       # --grid KEY=[V1,V2] items
    seeds: str | None = None
    overrides: list[str] = field(default_factory=list)  # --set for every trial
    scheduler: str | None = None
    address: str | None = None
    cpus_per_trial: float | None = None
    quiet: bool = False
    metric: str | None = None


@dataclass
class Trial:
    setting: int
    seed: int
    folder: str          # relative to the sweep's out: trials/<setting>/seed_<n>
    config: dict         # the resolved RunConfig (JSON): what the trial trains
    settings: dict | None = None  # a task's validated task: section (JSON); None: a plain config


@dataclass
class SweepPlan:
    source: str                         # the config file or the task
    task: str | None
    grid: dict[str, list[Any]]
    seeds: list[int]
    settings: list[dict[str, Any]]
    names: list[str]
    trials: list[Trial] = field(default_factory=list)

    def to_json(self) -> dict:
        return {"source": self.source, "task": self.task, "grid": self.grid, "seeds": self.seeds,
                "settings": self.settings, "names": self.names,
                "trials": [t.__dict__ for t in self.trials]}


def read_sweep_section(config: Path | None) -> SweepSection:
    """The ``sweep:`` section of a config file (empty if none)."""
    if config is None or not Path(config).is_file():
        return SweepSection()
    data = _read_yaml(config)
    section = data.get("sweep") if isinstance(data, dict) else None
    return validate_section(SweepSection, section or {}, prefix="sweep", source=str(config))


def _read_yaml(config: Path) -> Any:
    """The config file's YAML, read as load_config reads it (UTF-8, size-checked, one-line errors)."""
    if not Path(config).is_file():
        load_config(config)  # raises its one-line "not found" / "is a folder"
    return parse_yaml(read_text(config, "config file", "save it as UTF-8 YAML"), source=str(config))


def _base_without_sweep(config: Path) -> dict:
    data = _read_yaml(config)
    return {k: v for k, v in data.items() if k != "sweep"} if isinstance(data, dict) else data


def resolve_config(config: Path | None, task: str | None, overrides: list[str],
                   quiet: bool) -> tuple[RunConfig, dict | None]:
    """One setting's RunConfig and task settings: the task's training config and its validated ``task:``
    section, or the config file as ``pixelpilot train`` reads it (no settings)."""
    if task is not None:
        run = load_task(get_task(task), TaskOptions(out=Path("."), config=_strip_sweep(config), overrides=overrides,
                                                    quiet=quiet))
        return run.train_cfg, run.settings.model_dump(mode="json")
    if config is None:
        raise PixelpilotError("pixelpilot sweep needs --config FILE (a run config) or --task NAME")
    base = _base_without_sweep(config)
    if isinstance(base, dict) and base.get("task"):
        raise PixelpilotError(f"{config}: the task: section ({', '.join(map(str, base['task']))}) is read by a task; "
                              "pass --task NAME to sweep the task's training, or remove the section")
    return load_config(None, overrides, base=base if isinstance(base, dict) else {}), None


_STRIPPED: dict[str, Path] = {}


def _strip_sweep(config: Path | None) -> Path | None:
    """Tasks load their config by path: a file with a sweep: section is handed over without it."""
    if config is None:
        return None
    data = _read_yaml(config)
    if not (isinstance(data, dict) and "sweep" in data):
        return Path(config)
    import atexit
    import shutil
    import tempfile

    key = str(Path(config).resolve())
    if key not in _STRIPPED:  # the copy lives for the process (tasks read it once, here), then goes
        folder = tempfile.mkdtemp(prefix="pixelpilot-sweep-")
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        tmp = Path(folder) / Path(config).name
        tmp.write_text(json.dumps({k: v for k, v in data.items() if k != "sweep"}))
        _STRIPPED[key] = tmp
    return _STRIPPED[key]


def plan_sweep(config: Path | None, task: str | None, grid: dict[str, list[Any]], seeds: list[int],
               overrides: list[str], quiet: bool = True) -> SweepPlan:
    if config is not None:
        _read_yaml(config)  # a missing or unreadable file is named once, before any setting
    if "train.seed" in grid:  # each trial's seed is set from the seed list: a grid over it would be overwritten
        raise PixelpilotError("--grid train.seed: a sweep's seeds come from --seeds (or sweep.seeds); drop "
                              "train.seed from the grid and pass its values as --seeds")
    keys = list(grid)
    settings = [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]
    if len(settings) * len(seeds) > MAX_TRIALS:
        raise PixelpilotError(f"{len(settings)} settings x {len(seeds)} seeds = {len(settings) * len(seeds):,} trials; "
                              f"a sweep runs at most {MAX_TRIALS:,}: shorten the grid or the seed list")
    names = [setting_name(i, s) for i, s in enumerate(settings)]
    plan = SweepPlan(source=str(config) if config else f"task {task}", task=task, grid=grid, seeds=seeds,
                     settings=settings, names=names)
    for i, setting in enumerate(settings):
        over = list(overrides) + [f"{k}={_yaml_value(v)}" for k, v in setting.items()]
        try:
            cfg, task_settings = resolve_config(config, task, over, quiet)
        except PixelpilotError as exc:
            raise PixelpilotError(f"--grid setting {names[i]}: {exc}") from None
        for seed in seeds:
            data = cfg.model_dump(mode="json")
            data["train"]["seed"] = seed
            data = config_from_dict(data, source=plan.source).model_dump(mode="json")
            plan.trials.append(Trial(i, seed, f"trials/{names[i]}/seed_{seed}", data, task_settings))
    return plan


__all__ = ["SCHEDULERS", "SweepOptions", "SweepPlan", "SweepSection", "Trial", "parse_grid", "parse_seeds", "plan_sweep",
           "read_sweep_section", "setting_name"]
