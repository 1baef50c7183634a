"""The sweep file: reading and validating a sweep YAML and expanding its grid into named
runs (RunSpec), each with the config its run will have.

A sweep file names the grid (tasks, agents, seeds and any config key), the settings every
run shares, the resources of one run and its budget (sweeps/README.md). Each grid point is
an ordinary run directory `ROOT/<name>`, exactly what `alda train --out` makes; the sweep's
own files live beside them: `ROOT/sweep.yaml` (the file it was started from), `ROOT/.leases`
and `ROOT/.logs/<name>.log` (each run's console output, all attempts).
"""

from __future__ import annotations

import difflib
import fnmatch
import hashlib
import itertools
import json
import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from alda.agents import import_agent_modules
from alda.config import MAX_STEPS, dump_yaml, load_yaml, to_dict, yaml_problem
from alda.envs.dmc import parse_task
from alda.errors import AldaError, quoted, shorten
from alda.run.directory import flatten
from alda.run.loop import make_config

SWEEP_KEYS = ("name", "preset", "tasks", "agents", "seeds", "grid", "settings",
              "agent_settings", "resources", "budget", "max_retries", "imports")
RESOURCE_KEYS = ("cpus", "gpus")
BUDGET_KEYS = ("steps", "time_limit_min")


@dataclass
class RunSpec:
    """One grid point: its directory name, the config overrides that make it and (once
    validated) the resolved config they make, as its run's config.yaml holds it."""

    name: str
    preset: str
    overrides: list[str]
    config: dict[str, Any] = field(default_factory=dict, repr=False)


@dataclass
class Sweep:
    name: str
    runs: list[RunSpec]
    cpus: float
    gpus: float
    max_retries: int
    text: str  # the sweep file as written (kept in ROOT/sweep.yaml)
    digest: str = ""
    # Modules that register agents of other packages: imported by the driver and by every
    # Ray worker before it builds a run (`imports:` in the file, or --import).
    imports: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.digest = hashlib.sha256(self.text.encode()).hexdigest()


def _unknown(kind: str, key: Any, accepted: tuple[str, ...] | list[str]) -> AldaError:
    close = difflib.get_close_matches(str(key), accepted, n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    return AldaError(f"unknown {kind} {quoted(str(key))}{hint}; accepted: "
                     f"{', '.join(accepted)}")


def shown(value: Any) -> str:
    """A value of the sweep file as one line, strings quoted: `"abc"`, `[1, 2]` (at most
    80 characters and its length: alda.errors.shorten)."""
    return shorten(json.dumps(value, default=str))


def _mapping(data: dict[str, Any], key: str, accepted: str) -> dict[Any, Any]:
    """Sweep key `key`, which must be a mapping (absent or null: an empty one)."""
    value = data.get(key)
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise AldaError(f"sweep key {key!r} must be a mapping ({accepted}), got {shown(value)}")
    return value


def _number(value: Any, where: str, accepted: str, *, whole: bool = False,
            low: float = 0.0, strict: bool = False) -> Any:
    """`value` if it is a finite number (a whole one with `whole`) above `low` (or at it,
    unless `strict`); else an AldaError naming `where`, the value and `accepted`."""
    ok = isinstance(value, int) if whole else isinstance(value, (int, float))
    ok = ok and not isinstance(value, bool) and (isinstance(value, int) or math.isfinite(
        value)) and (value > low if strict else value >= low)  # isfinite(10**400) raises
    if not ok:
        raise AldaError(f"{where} must be {accepted}, got {shown(value)}")
    return value


def _as_list(value: Any, key: str) -> list[Any]:
    values = value if isinstance(value, list) else [value]
    if not values:
        raise AldaError(f"sweep key {quoted(key)} is an empty list")
    return values


def _value_text(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip() \
        if isinstance(value, (list, dict)) else str(value)


def _expand(value: Any, where: str) -> Any:
    """$NAME and ${NAME} in a string value come from the environment (a dataset's path
    differs from one cluster to the next); an unset one is an error."""
    if not isinstance(value, str):
        return value
    expanded = os.path.expandvars(value)
    left = re.search(r"\$\{?([A-Za-z_][A-Za-z0-9_]*)", expanded)
    if left:
        raise AldaError(f"{where} uses the environment variable {shorten(left.group(1))}, "
                        "which is not set")
    return expanded


def _run_name(point: dict[str, Any], short: dict[str, str]) -> str:
    parts = []
    for key, value in point.items():
        text = _value_text(value)
        parts.append(text if key in ("env.task", "agent_name") else
                     f"seed{text}" if key == "train.seed" else f"{short[key]}={text}")
    return re.sub(r"[^A-Za-z0-9_.=+-]", "_", "__".join(parts))


def load_sweep(path: str | Path, imports: list[str] | tuple[str, ...] = ()) -> Sweep:
    """Read and validate a sweep file: every key and value, every run's config, every
    task and agent, and that no two grid points make one config. Raises one AldaError
    naming the first problem (the key, its value and what is accepted); nothing is
    started."""
    path = Path(path)
    text, data = _read_sweep_file(path)
    modules = _import_modules(data, imports)  # before the agents' names and settings
    cpus, gpus, budget, max_retries = _resources_and_budget(data)
    axes, labels = _axes(data)
    shared, per_agent = _shared_overrides(data, budget, axes)
    preset = _preset(data, axes)
    runs, points = _grid_runs(axes, shared, per_agent, preset, threads=max(1, int(cpus)))
    _validate_runs(runs, points, labels)
    return Sweep(str(data.get("name", path.stem)), runs, cpus, gpus, max_retries, text,
                 imports=modules)


def select_runs(sweep: Sweep, patterns: list[str] | tuple[str, ...]) -> Sweep:
    """The sweep cut down to the grid points whose names match one of `patterns` (shell
    globs, e.g. `*__alda__*`), in the file's order: a long sweep split between machines or
    sessions, each running its part into the same root. No patterns: the whole sweep. A
    pattern that matches no run is one error listing the run names."""
    if not patterns:
        return sweep
    names = [r.name for r in sweep.runs]
    for pattern in patterns:
        if not fnmatch.filter(names, pattern):
            raise AldaError(f"--only {quoted(pattern)} matches none of the sweep's {len(names)} "
                            f"runs; accepted: shell globs over the run names "
                            f"({', '.join(names)})")
    kept = [r for r in sweep.runs if any(fnmatch.fnmatchcase(r.name, p) for p in patterns)]
    return replace(sweep, runs=kept)


def _read_sweep_file(path: Path) -> tuple[str, dict[Any, Any]]:
    """The sweep file's text and its mapping, whose keys are all SWEEP_KEYS."""
    if not path.is_file():
        raise AldaError(f"sweep file not found: {path}")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise AldaError(f"cannot read the sweep file {path}: {exc}") from None
    try:
        data = load_yaml(text, str(path))
    except yaml.YAMLError as exc:
        raise AldaError(f"{path} is not valid YAML: {yaml_problem(exc)}") from None
    if not isinstance(data, dict):
        got = "an empty file" if data is None else \
            "a list" if isinstance(data, list) else shown(data)
        raise AldaError(f"{path}: a sweep file is a mapping of {', '.join(SWEEP_KEYS)}; "
                        f"got {got}")
    for key in data:
        if key not in SWEEP_KEYS:
            raise _unknown("sweep key", key, SWEEP_KEYS)
    return text, data


def _import_modules(data: dict[Any, Any], imports: list[str] | tuple[str, ...]) -> list[str]:
    """Import the file's `imports:` and `imports` (--import), once each and in that order,
    so that the agents they register can be checked; returns them."""
    modules = data.get("imports") or []
    if not isinstance(modules, list) or not all(isinstance(m, str) for m in modules):
        raise AldaError("sweep key 'imports' is a list of module names that register agents "
                        f"(e.g. [mypkg.toy]), got {shown(modules)}")
    modules = list(dict.fromkeys([*modules, *imports]))
    import_agent_modules(modules)
    return modules


def _resources_and_budget(data: dict[Any, Any]) -> tuple[float, float, dict[Any, Any], int]:
    """One run's CPUs and GPUs, its budget (`budget:` as written, checked) and
    max_retries."""
    resources = _mapping(data, "resources", "cpus and gpus of one run, e.g. {cpus: 2, "
                                            "gpus: 0.5}")
    budget = _mapping(data, "budget", "steps and time_limit_min of one run, e.g. "
                                      "{steps: 100000}")
    for key in resources:
        if key not in RESOURCE_KEYS:
            raise _unknown("resource", key, RESOURCE_KEYS)
    for key in budget:
        if key not in BUDGET_KEYS:
            raise _unknown("budget key", key, BUDGET_KEYS)
    cpus = float(_number(resources.get("cpus", 1), "resources.cpus", "a number > 0",
                         strict=True))
    gpus = float(_number(resources.get("gpus", 0), "resources.gpus",
                         "a number >= 0 (a fraction only below 1)"))
    if gpus > 1 and gpus != int(gpus):
        raise AldaError(f"resources.gpus must be a number >= 0 (a fraction only below 1), "
                        f"got {gpus:g}")
    if "steps" in budget:
        steps = _number(budget["steps"], "budget.steps", "a whole number of agent steps "
                        "from 1 to 10**9", whole=True, low=1)
        if steps > MAX_STEPS:
            raise AldaError("budget.steps must be a whole number of agent steps from 1 to "
                            f"10**9, got {shown(steps)}")
    if "time_limit_min" in budget:
        _number(budget["time_limit_min"], "budget.time_limit_min",
                "a number of minutes >= 0 (0: no limit)")
    max_retries = _number(data.get("max_retries", 2), "max_retries",
                          "a whole number >= 0", whole=True)
    return cpus, gpus, budget, max_retries


def _axes(data: dict[Any, Any]) -> tuple[dict[str, list[Any]], dict[str, str]]:
    """The grid's axes (config key -> its values: tasks, agents, seeds, then `grid:`) and
    the sweep key that lists each axis's values, for messages."""
    axes: dict[str, list[Any]] = {}
    labels: dict[str, str] = {}
    for key, config_key in (("tasks", "env.task"), ("agents", "agent_name"),
                            ("seeds", "train.seed")):
        if key in data:
            axes[config_key], labels[config_key] = _as_list(data[key], key), key
            for value in axes[config_key]:
                if isinstance(value, (list, dict)) or value is None:
                    raise AldaError(f"sweep key {key!r} lists {shown(value)}; each entry "
                                    f"is one {key[:-1]} (a name or number)")
    grid = _mapping(data, "grid", "config keys to lists of values, e.g. "
                                  "{agent.beta: [1, 10]}")
    for key, values in grid.items():
        axes[str(key)] = _as_list(values, f"grid.{key}")
        labels[str(key)] = f"grid.{key}"
    return axes, labels


def _shared_overrides(data: dict[Any, Any], budget: dict[Any, Any],
                      axes: dict[str, list[Any]]) -> tuple[list[str], dict[Any, Any]]:
    """The overrides every run shares (`settings:`, then the budget) and `agent_settings:`
    (agent -> its own settings), checked to name only the sweep's agents."""
    settings = _mapping(data, "settings", "config keys to values, e.g. "
                                          "{train.batch_size: 128}")
    shared = [f"{k}={_value_text(_expand(v, f'settings.{k}'))}" for k, v in settings.items()]
    shared += [f"train.{k}={v}" for k, v in budget.items()]
    per_agent = data.get("agent_settings") or {}
    if not isinstance(per_agent, dict) or not all(isinstance(v, dict)
                                                  for v in per_agent.values()):
        raise AldaError("sweep key 'agent_settings' maps agent names to config settings, "
                        f"e.g. {{svea: {{agent.shift_pad: 2}}}}; got {shown(per_agent)}")
    for agent in per_agent:
        if str(agent) not in [str(a) for a in axes.get("agent_name", [])]:
            raise AldaError(f"agent_settings names {quoted(agent)}, which is not among the "
                            "sweep's agents")
    return shared, per_agent


def _preset(data: dict[Any, Any], axes: dict[str, list[Any]]) -> str | dict[Any, Any]:
    """`preset:`: one preset name or file, or a mapping that names one for every agent of
    the sweep (each agent's own preset: its agent-specific settings)."""
    preset = data.get("preset", "cpu")
    if not isinstance(preset, (str, dict)):
        raise AldaError("sweep key 'preset' is a preset name or file, or a mapping of agents "
                        f"to presets; got {shown(preset)}")
    if isinstance(preset, dict):
        agents = [str(a) for a in axes.get("agent_name", [])]
        missing = [a for a in agents if a not in preset]
        if not agents or missing:
            raise AldaError("preset maps agents to presets, so every agent of the sweep "
                            f"needs one; missing: {', '.join(missing) or 'an agents list'}")
    return preset


def _grid_runs(axes: dict[str, list[Any]], shared: list[str], per_agent: dict[Any, Any],
               preset: str | dict[Any, Any], threads: int
               ) -> tuple[list[RunSpec], list[dict[str, tuple[int, Any]]]]:
    """A RunSpec per point of the grid (the product of the axes, in their order), and per
    point the (position, value) it took from each axis (for _validate_runs' messages)."""
    short = {k: k.rsplit(".", 1)[-1] for k in axes}
    if len(set(short.values())) < len(short):  # two keys end alike: name them in full
        short = {k: k for k in axes}
    runs, points = [], []
    for picks in itertools.product(*(list(enumerate(v)) for v in axes.values())):
        point = {k: value for k, (_, value) in zip(axes, picks)}
        own = per_agent.get(point.get("agent_name"), {})
        overrides = shared + [f"{k}={_value_text(_expand(v, f'agent_settings.{k}'))}"
                              for k, v in own.items()]
        overrides += [f"{k}={_value_text(v)}" for k, v in point.items()] + [
            f"train.threads={threads}"]
        chosen = _point_preset(preset, point)
        runs.append(RunSpec(_run_name(point, short) or "run", chosen, overrides))
        points.append({k: pick for k, pick in zip(axes, picks)})
    return runs, points


def _point_preset(preset: str | dict[Any, Any], point: dict[str, Any]) -> str:
    """The preset of one grid point: the sweep's, or its agent's (per task, where the
    agent's is a mapping of tasks to presets)."""
    chosen = preset[str(point["agent_name"])] if isinstance(preset, dict) else preset
    if isinstance(chosen, dict):  # the agent's preset per task
        task = str(point.get("env.task"))
        if task not in chosen:
            raise AldaError(f"preset of {shorten(str(point['agent_name']))} names no preset "
                            f"for task {shorten(task)}; it has "
                            f"{shorten(', '.join(map(str, chosen)), 200)}")
        chosen = chosen[task]
    return str(chosen)


def canonical(value: Any) -> Any:
    """`value` with ints and floats alike (10 == 10.0), for comparing configs by text."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    if isinstance(value, dict):
        return {str(k): canonical(v) for k, v in value.items()}
    return str(value)


def _same_config(a: RunSpec, b: RunSpec, pa: dict[str, tuple[int, Any]],
                 pb: dict[str, tuple[int, Any]], labels: dict[str, str]) -> AldaError:
    """The error for two grid points whose validated configs are equal; `pa` and `pb` map
    each axis to the (position, value) each point took from its list."""
    flat = flatten(a.config)
    parts = []
    for key in (k for k in pa if pa[k][0] != pb[k][0]):
        (_, va), (_, vb) = pa[key], pb[key]
        found = [k for k in flat if k == key or k.endswith("." + key)]
        where = f" ({found[0]}={_value_text(flat[found[0]])})" if len(found) == 1 else ""
        parts.append(f"{labels.get(key, key)} lists {shown(va)} twice" if shown(va) ==
                     shown(vb) else f"{labels.get(key, key)} lists {shown(va)} and "
                     f"{shown(vb)}, one value once validated{where}")
    return AldaError(f"{'; '.join(parts) or 'two grid points are one config'}: grid points "
                     f"{a.name} and {b.name} would be two runs of one config; list each "
                     "value once")


def _validate_runs(runs: list[RunSpec],
                   points: list[dict[str, tuple[int, Any]]] | None = None,
                   labels: dict[str, str] | None = None) -> None:
    """Build each run's config as `execute_run` will (kept in `RunSpec.config`), check its
    task, and refuse two grid points of one config or of one directory name."""
    points = points or [{} for _ in runs]
    tasks = set()
    seen: dict[str, int] = {}
    for i, r in enumerate(runs):
        try:
            cfg = make_config(r.preset, r.overrides)
        except AldaError as exc:
            raise AldaError(f"run {shorten(r.name)}: {exc}") from None
        r.config = as_written(to_dict(cfg))
        tasks.add(cfg.env.task)
        key = json.dumps(canonical(r.config), sort_keys=True)
        if key in seen:
            j = seen[key]
            raise _same_config(runs[j], r, points[j], points[i], labels or {})
        seen[key] = i
    names = [r.name for r in runs]
    if len(set(names)) < len(names):
        raise AldaError("two grid points would share a run directory name: "
                        f"{sorted(n for n in set(names) if names.count(n) > 1)[0]}")
    for task in sorted(tasks):
        parse_task(task)


def as_written(config: dict[str, Any]) -> dict[str, Any]:
    """A config dict as config.yaml holds it (what reading the file back gives)."""
    return yaml.safe_load(dump_yaml(config))
