"""`alda sweep SWEEP.yaml --out ROOT`: a grid of runs fanned out as Ray tasks.

A sweep file names the grid (tasks, agents, seeds and any config key), the settings every
run shares, the resources of one run and its budget (sweeps/README.md). Each grid point is
an ordinary run directory `ROOT/<name>`, exactly what `alda train --out` makes; the sweep's
own files live beside them: `ROOT/sweep.yaml` (the file it was started from), `ROOT/.leases`
and `ROOT/.logs/<name>.log` (each run's console output, all attempts).

Why Ray tasks and not Ray Tune trials: a run is one long function call that checkpoints
itself and resumes from its own directory; Tune's trial checkpointing, searchers and
schedulers would sit beside the trainer's and only the grid would be used. A task per
run keeps the run directory the one source of truth, and a local Ray instance (the
default) or a cluster (`--address`) run the same code.

Running the command again is safe: finished runs are skipped without being opened for
writing, unfinished ones resume from their checkpoints (`alda train --resume`), and a run
is only started by whoever holds its lease (`ROOT/.leases/<name>.json`: host, pid and a
heartbeat), so a run still alive elsewhere is never started twice while a dead one's
stale lease does not block it. A run that fails is retried up to `max_retries` times,
then reported with its last log lines while the others go on. A directory at a grid
point's path is adopted (skipped as done, resumed) only when its config.yaml is that grid
point's config, up to the keys a resume may change; one of another config (another seed, a
run placed there by hand) is reported as a mismatch and left untouched, and the sweep
exits non-zero.

Stopping a sweep: SIGTERM or SIGINT (Ctrl-C) to the driver asks every run it has in flight
to checkpoint at the end of its step (a file `ROOT/.leases/<name>.stop` that the run's task
watches), waits for them, starts nothing more and exits with 3, as a stopped `alda train`;
the same command resumes them. A second signal stops at once (runs resume from their last
periodic checkpoint). A signal to one run's own process stops only that run, and the
driver resumes it (a preempted worker).

On a cluster: a lost node's runs are resubmitted and resume elsewhere once their leases'
heartbeats are stale (alda/run/lease.py: 120 s, ALDA_LEASE_TIMEOUT_S); a second driver of the
same runs on one root is refused, naming the first (`ROOT/.leases/driver.<host>.<pid>.json`,
hold_root; drivers of disjoint --only parts share a root); a full disk under the root
stops the sweep with one line naming the filesystem (the runs keep their last whole
checkpoints) and the same command, once space is freed, finishes it.
"""

from __future__ import annotations

import contextlib
import difflib
import errno
import fnmatch
import hashlib
import itertools
import json
import math
import os
import re
import shlex
import shutil
import signal
import socket
import threading
import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from alda.agents import import_agent_modules
from alda.config import MAX_STEPS, dump_yaml, load_yaml, yaml_problem
from alda.errors import AldaError, quoted, shorten
from alda.run.directory import (
    COMMAND_ENV,
    RUN_LOCK,
    flatten,
    normalized_config,
    resume_overridable,
)
from alda.run.lease import Lease, LeaseWriteError, describe_holder

SWEEP_KEYS = ("name", "preset", "tasks", "agents", "seeds", "grid", "settings",
              "agent_settings", "resources", "budget", "max_retries", "imports")
RESOURCE_KEYS = ("cpus", "gpus")
BUDGET_KEYS = ("steps", "time_limit_min")


# ------------------------------------------------------------------------ the sweep file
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


def _shown(value: Any) -> str:
    """A value of the sweep file as one line, strings quoted: `"abc"`, `[1, 2]` (at most
    80 characters and its length: alda.errors.shorten)."""
    return shorten(json.dumps(value, default=str))


def _mapping(data: dict[str, Any], key: str, accepted: str) -> dict[Any, Any]:
    """Sweep key `key`, which must be a mapping (absent or null: an empty one)."""
    value = data.get(key)
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise AldaError(f"sweep key {key!r} must be a mapping ({accepted}), got {_shown(value)}")
    return value


def _number(value: Any, where: str, accepted: str, *, whole: bool = False,
            low: float = 0.0, strict: bool = False) -> Any:
    """`value` if it is a finite number (a whole one with `whole`) above `low` (or at it,
    unless `strict`); else an AldaError naming `where`, the value and `accepted`."""
    ok = isinstance(value, int) if whole else isinstance(value, (int, float))
    ok = ok and not isinstance(value, bool) and (isinstance(value, int) or math.isfinite(
        value)) and (value > low if strict else value >= low)  # isfinite(10**400) raises
    if not ok:
        raise AldaError(f"{where} must be {accepted}, got {_shown(value)}")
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
            "a list" if isinstance(data, list) else _shown(data)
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
                        f"(e.g. [mypkg.toy]), got {_shown(modules)}")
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
                            f"10**9, got {_shown(steps)}")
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
                    raise AldaError(f"sweep key {key!r} lists {_shown(value)}; each entry "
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
                        f"e.g. {{svea: {{agent.shift_pad: 2}}}}; got {_shown(per_agent)}")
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
                        f"to presets; got {_shown(preset)}")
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


def _canonical(value: Any) -> Any:
    """`value` with ints and floats alike (10 == 10.0), for comparing configs by text."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in value.items()}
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
        parts.append(f"{labels.get(key, key)} lists {_shown(va)} twice" if _shown(va) ==
                     _shown(vb) else f"{labels.get(key, key)} lists {_shown(va)} and "
                     f"{_shown(vb)}, one value once validated{where}")
    return AldaError(f"{'; '.join(parts) or 'two grid points are one config'}: grid points "
                     f"{a.name} and {b.name} would be two runs of one config; list each "
                     "value once")


def _validate_runs(runs: list[RunSpec],
                   points: list[dict[str, tuple[int, Any]]] | None = None,
                   labels: dict[str, str] | None = None) -> None:
    """Build each run's config as `execute_run` will (kept in `RunSpec.config`), check its
    task, and refuse two grid points of one config or of one directory name."""
    from alda.config import to_dict
    from alda.envs.dmc import parse_task
    from alda.run.loop import make_config

    points = points or [{} for _ in runs]
    tasks = set()
    seen: dict[str, int] = {}
    for i, r in enumerate(runs):
        try:
            cfg = make_config(r.preset, r.overrides)
        except AldaError as exc:
            raise AldaError(f"run {shorten(r.name)}: {exc}") from None
        r.config = _as_written(to_dict(cfg))
        tasks.add(cfg.env.task)
        key = json.dumps(_canonical(r.config), sort_keys=True)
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


def _as_written(config: dict[str, Any]) -> dict[str, Any]:
    """A config dict as config.yaml holds it (what reading the file back gives)."""
    return yaml.safe_load(dump_yaml(config))


# ------------------------------------------------------------------------ run directories
def run_state(run: Path) -> str:
    """done (summary.json written at its end), resumable (a checkpoint), aborted (a
    directory with no checkpoint yet) or new."""
    if (run / "summary.json").is_file():
        return "done"
    if list((run / "checkpoints").glob("step_*.pt")):
        return "resumable"
    if run.exists() and any(run.iterdir()):
        return "aborted"
    return "new"


def config_differences(recorded: dict[str, Any], expected: dict[str, Any]
                       ) -> list[tuple[str, Any, Any]]:
    """(key, recorded value, grid point's value) for each config key where a run's
    config.yaml differs from its grid point's config, leaving out the keys a resume may
    change (alda.run.directory.resume_overridable, what `alda train --resume` accepts:
    RESUME_OVERRIDABLE such as train.steps, train.threads and train.device, and the agent's
    learning rates). A key one side lacks has the value ABSENT there."""
    # Both in one layout with every default filled in: a run of an older layout (its speed
    # keys under agent, a removed key at its old value) is its grid point's run.
    try:
        recorded, expected = normalized_config(recorded), normalized_config(expected)
    except AldaError as exc:
        return [("config.yaml", str(exc), ABSENT)]
    have, want = flatten(recorded), flatten(expected)
    out = []
    for key in [*want, *(k for k in have if k not in want)]:
        if resume_overridable(key):
            continue
        a, b = have.get(key, ABSENT), want.get(key, ABSENT)
        if _canonical(a) != _canonical(b):
            out.append((key, a, b))
    return out


ABSENT = "(absent)"


def config_mismatch(run: Path, expected: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """Why the run directory at a grid point's path is not that grid point's run: the
    differences between its config.yaml and `expected` (the grid point's config as
    config.yaml holds it, RunSpec.config), or ("config.yaml", why, ABSENT) where a
    finished or checkpointed directory has no readable one. Empty when it may be adopted:
    its config matches, or it holds no run yet (new, or an attempt killed before its
    config.yaml, which is moved aside as before)."""
    state = run_state(run)
    if state == "new":
        return []
    try:
        recorded = load_yaml((run / "config.yaml").read_text(), str(run / "config.yaml"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError, AldaError) as exc:
        if state == "aborted":
            return []
        why = "missing" if isinstance(exc, FileNotFoundError) else \
            f"unreadable ({type(exc).__name__})"
        return [("config.yaml", why, ABSENT)]
    if not isinstance(recorded, dict):
        return [("config.yaml", f"not a mapping but {_shown(recorded)}", ABSENT)]
    # `note` is free text (a preset's explanation) that changes nothing a run computes: a
    # preset whose note was reworded still owns its unfinished runs.
    return [d for d in config_differences(recorded, expected) if d[0] != "note"]


def describe_mismatch(differences: list[tuple[str, Any, Any]], limit: int = 0) -> str:
    """`train.seed: 2 in the run, 1 in the sweep; ...` (the first `limit` keys, 0: all)."""
    shown = differences[:limit] if limit else differences
    text = "; ".join(f"config.yaml {a}" if k == "config.yaml" else
                     f"{k}: {_shown(a)} in the run, {_shown(b)} in the sweep"
                     for k, a, b in shown)
    return text + (f"; and {len(differences) - limit} more" if len(shown) < len(differences)
                   else "")


def check_root(root: Path, sweep: Sweep) -> None:
    """ROOT is a folder this process may create or write in, and holds this sweep's runs
    or nothing yet; a file, a path under a file and another sweep file's root are
    refused."""
    if root.is_symlink() and not root.exists():
        raise AldaError(f"--out {root} is a broken symbolic link; a sweep's root is a folder")
    if root.exists() and not root.is_dir():
        raise AldaError(f"--out {root} is a file, not a folder; a sweep's root is a folder "
                        "of its own (one run directory per grid point)")
    existing = root
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise AldaError(f"--out {root} lies under {existing}, which is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise AldaError(f"--out {root}: no permission to write in {existing}")
    saved = root / "sweep.yaml"
    if saved.is_file():
        if hashlib.sha256(saved.read_bytes()).hexdigest() != sweep.digest:
            changed = changed_keys(saved.read_text(errors="replace"), sweep.text)
            if changed:  # comments and layout may change; what the file says may not
                raise AldaError(f"{root} holds the runs of another sweep file ({saved} "
                                f"differs from this one in {shorten(', '.join(changed))}); use "
                                "another --out, or the sweep file it was started with")
        return
    if root.is_dir():
        names = {r.name for r in sweep.runs}
        foreign = [p.name for p in root.iterdir() if not p.name.startswith(".")
                   and p.name not in names and p.name != "report"]
        if foreign:
            raise AldaError(f"{root} already holds other files ({', '.join(sorted(foreign)[:3])}"
                            "); a sweep needs its own --out folder")


def changed_keys(saved: str, given: str) -> list[str]:
    """The top-level keys whose values differ between two sweep files' texts (["the whole
    file"] where the saved one does not parse to a mapping); [] where they say the same
    and differ only in comments or layout."""
    try:
        a = load_yaml(saved, "the sweep's saved sweep.yaml")
    except (yaml.YAMLError, AldaError):
        return ["the whole file"]
    b = load_yaml(given, "the sweep file")
    if not isinstance(a, dict) or not isinstance(b, dict):
        return [] if a == b else ["the whole file"]
    return sorted(str(k) for k in set(a) | set(b) if a.get(k) != b.get(k))


def check_resources(sweep: Sweep, nodes: list[dict[str, float]]) -> None:
    """Some node must offer one run's CPUs and GPUs."""
    if not any(n.get("CPU", 0) >= sweep.cpus and n.get("GPU", 0) >= sweep.gpus for n in nodes):
        have = ", ".join(f"{n.get('CPU', 0):g} CPUs/{n.get('GPU', 0):g} GPUs" for n in nodes)
        raise AldaError(f"no node can run one of this sweep's runs: each needs "
                        f"{sweep.cpus:g} CPUs and {sweep.gpus:g} GPUs; the nodes have {have} "
                        "(lower the sweep file's resources:, or give the --address of a "
                        "cluster that has them)")


def local_resources() -> list[dict[str, float]]:
    """What a local Ray instance started here would offer."""
    gpus = 0
    with contextlib.suppress(Exception):
        import torch

        gpus = torch.cuda.device_count() if torch.cuda.is_available() else 0
    return [{"CPU": float(os.cpu_count() or 1), "GPU": float(gpus)}]


# ------------------------------------------------------------------------- one run (task)
def stop_file(root: Path, name: str) -> Path:
    """The file by which a sweep's driver asks the run `name` to checkpoint and stop."""
    return root / ".leases" / f"{name}.stop"


@contextlib.contextmanager
def stops_when_asked(trainer: Any, path: Path, every_s: float = 1.0) -> Iterator[None]:
    """While inside: once `path` exists, the trainer stops at the end of its step with a
    checkpoint, as on SIGTERM. A thread, not a signal: a run that got the terminal's Ctrl-C
    as well as its driver's request must not take the two for the 'stop at once' pair."""
    done = threading.Event()

    def watch() -> None:
        while not done.wait(every_s):
            if path.exists():
                trainer.checkpoints.request_stop(
                    signal.SIGTERM, "the sweep's driver asked this run to stop")
                return

    watcher = threading.Thread(target=watch, name="alda-sweep-stop", daemon=True)
    watcher.start()
    try:
        yield
    finally:
        done.set()
        watcher.join()


def execute_run(root: str, spec: dict[str, Any]) -> dict[str, Any]:
    """Run one grid point to its end, in this process: a new run, or `--resume` of an
    unfinished one. Returns {"status": done | busy | stopped | mismatch | disk full},
    mismatch with "differences" (config_mismatch: the directory at the grid point's path
    holds a run of another config, left untouched), disk full with "error" (the root's
    disk is full: the driver stops the sweep); raises when training fails (the driver
    retries)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from alda.config import to_dict
    from alda.perf.runtime import tune_allocator
    from alda.run.loop import Trainer, make_config, resume_config

    tune_allocator()
    import_agent_modules(spec.get("imports", []))  # this worker may be on another node
    root_dir, name = Path(root), spec["name"]
    try:
        lease = Lease.acquire(root_dir / ".leases" / f"{name}.json")
    except LeaseWriteError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return {"status": "disk full", "error": str(exc)}
        raise
    if lease is None:
        return {"status": "busy"}
    if stop_file(root_dir, name).exists():  # queued when its driver was stopped
        lease.release()
        return {"status": "stopped"}
    run = root_dir / name
    held = Lease.holder(run / RUN_LOCK)
    if held is not None and (held.get("host"), held.get("pid")) != (socket.gethostname(),
                                                                   os.getpid()):
        # The run's own lock outlives its sweep lease by up to a heartbeat (a lost node's
        # process), or `alda train --resume` holds it: busy, not a failed attempt.
        lease.release()
        return {"status": "busy"}
    # meta.json's command: what this grid point is, not the Ray worker's own argv
    os.environ[COMMAND_ENV] = (f"alda sweep grid point {name} of {root_dir}: "
                               + shlex.join(["alda", "train", "--config", spec["preset"],
                                             "--out", str(run), *spec["overrides"]]))
    log = root_dir / ".logs" / f"{name}.log"
    logged = False
    try:
        log.parent.mkdir(parents=True, exist_ok=True)
        cfg = make_config(spec["preset"], spec["overrides"])
        differences = config_mismatch(run, _as_written(to_dict(cfg)))
        if differences:
            return {"status": "mismatch", "differences": differences}
        state = run_state(run)
        if state == "done":
            return {"status": "done"}
        with _RunLog(log) as out, contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(out):
            print(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {state} run on "
                  f"{socket.gethostname()} pid {os.getpid()}", flush=True)
            try:
                if state == "resumable":
                    trainer = Trainer(resume_config(run), run, resume=True)
                else:
                    if state == "aborted":  # killed before its first checkpoint: kept aside
                        aside = root_dir / ".aborted" / (
                            f"{name}-{time.strftime('%Y%m%d-%H%M%S')}")
                        aside.parent.mkdir(parents=True, exist_ok=True)
                        shutil.move(str(run), str(aside))
                        print(f"moved the unfinished attempt without a checkpoint to {aside}")
                    trainer = Trainer(cfg, run)
                with stops_when_asked(trainer, stop_file(root_dir, name)):
                    result = trainer.run()
            except Exception as exc:  # into the run's log, for the driver's report
                print(f"alda: error: {type(exc).__name__}: {exc}", flush=True)
                logged = True  # not again below
                raise
        return {"status": "stopped" if result.get("stopped") else "done"}
    except Exception as exc:
        full = disk_full_error(exc)
        if full is None:
            if not logged:  # the task failed before its run could say why
                with contextlib.suppress(Exception), _RunLog(log) as out:
                    out.write(f"*** {time.strftime('%Y-%m-%d %H:%M:%S')} the task on "
                              f"{socket.gethostname()} pid {os.getpid()} failed:\n"
                              + "".join(traceback.format_exception(
                                  type(exc), exc, exc.__traceback__)))
            raise
        return {"status": "disk full", "error": full}  # the driver stops the sweep
    finally:
        lease.release()


class _RunLog:
    """A run's console log (`ROOT/.logs/<run>.log`, appended to) that a full disk does not
    end: what cannot be written is dropped, so the run reaches its own writes, whose
    failure keeps its last checkpoint and says so (alda/run/checkpoints.py)."""

    def __init__(self, path: Path) -> None:
        self.file = open(path, "a", buffering=1)  # closed by __exit__

    def write(self, text: str) -> int:
        with contextlib.suppress(OSError):
            self.file.write(text)
        return len(text)

    def flush(self) -> None:
        with contextlib.suppress(OSError):
            self.file.flush()

    def __getattr__(self, attr: str) -> Any:  # isatty, fileno, encoding: the file's
        if attr == "file":  # not opened
            raise AttributeError(attr)
        return getattr(self.file, attr)

    def __enter__(self) -> _RunLog:
        return self

    def __exit__(self, *exc: object) -> None:
        with contextlib.suppress(OSError):
            self.file.close()


_DISK_FULL = re.compile(r"disk full|disk is full|not enough disk", re.IGNORECASE)


def disk_full_error(exc: BaseException | None) -> str | None:
    """The message of a full disk (or quota) that `exc`, or an error it arose from, is,
    or None: an OSError ENOSPC/EDQUOT, or alda's own one-line errors about the disk (a
    checkpoint or CSV row that could not be written, a run refused for want of space)."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return f"{exc.strerror or 'disk full'}: {exc.filename or exc}"
        if isinstance(exc, AldaError) and _DISK_FULL.search(str(exc)):
            return str(exc).strip().splitlines()[0]
        exc = exc.__cause__ or exc.__context__
    return None


def describe_disk(path: Path) -> str:
    """'the filesystem DEVICE (TYPE) mounted at MOUNT, F MB of T MB free' holding `path`."""
    where = Path(os.path.abspath(path))
    while not where.exists() and where != where.parent:
        where = where.parent
    mount = where
    while not os.path.ismount(mount) and mount != mount.parent:
        mount = mount.parent
    device = kind = "?"
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/mounts").read_text().splitlines():
            fields = line.split()
            if len(fields) > 2 and fields[1] == str(mount):
                device, kind = fields[0], fields[2]  # the last mount there is the one seen
    try:
        usage = shutil.disk_usage(where)
        space = f"{usage.free / 1e6:.1f} MB of {usage.total / 1e6:.1f} MB free"
    except OSError as exc:
        space = f"its free space unknown ({exc.strerror or exc})"
    name = device if device == kind else f"{device} ({kind})"
    return f"the filesystem {name} mounted at {mount}, {space}"


# ------------------------------------------------------------------------------ progress
def run_progress(run: Path) -> dict[str, Any]:
    """step, steps/s and the latest evaluation per suite, read from the run directory."""
    import csv

    out: dict[str, Any] = {}
    with contextlib.suppress(OSError, ValueError, KeyError, IndexError):
        with open(run / "train.csv", newline="") as f:
            last = list(csv.DictReader(f))[-1]
        out["step"] = int(float(last["step"]))
        out["steps_per_s"] = float(last["steps_per_s"])
    with contextlib.suppress(OSError, ValueError, KeyError):
        with open(run / "eval.csv", newline="") as f:
            evals = {}
            for r in csv.DictReader(f):
                if r["policy"] == "agent":
                    evals[r["suite"]] = float(r["return_mean"])
        out["eval"] = evals
    return out


def last_lines(path: Path, n: int = 10) -> list[str]:
    try:
        return path.read_text(errors="replace").splitlines()[-n:]
    except OSError:
        return []


@dataclass
class Status:
    # queued, running, waiting (alive elsewhere), done, failed, mismatch (the directory
    # at its path holds a run of another config: not counted, resumed or touched), or
    # stopped (the driver was asked to stop: checkpointed, or never started)
    state: str = "queued"
    attempts: int = 0
    error: str = ""
    differences: list[tuple[str, Any, Any]] = field(default_factory=list)


STATES = ("queued", "running", "waiting", "done", "failed", "mismatch", "stopped")


def progress_table(root: Path, sweep: Sweep, status: dict[str, Status]) -> str:
    counts = {s: sum(1 for x in status.values() if x.state == s) for s in STATES}
    lines = [f"sweep {sweep.name}: " + ", ".join(f"{v} {k}" for k, v in counts.items() if v),
             f"{'run':<44} {'state':<8} {'step':>7} {'steps/s':>8}  latest evaluation"]
    for spec in sweep.runs:
        st = status[spec.name]
        if st.state == "mismatch":  # another run's progress is not this grid point's
            lines.append(f"{spec.name[:44]:<44} {st.state:<8} {'-':>7} {'-':>8}  config "
                         f"differs: {describe_mismatch(st.differences, 3)}")
            continue
        p = run_progress(root / spec.name)
        evals = ", ".join(f"{k} {v:.1f}" for k, v in (p.get("eval") or {}).items())
        step = str(p["step"]) if "step" in p else "-"
        rate = f"{p['steps_per_s']:.2f}" if "steps_per_s" in p else "-"
        tries = f" (attempt {st.attempts})" if st.attempts > 1 else ""
        lines.append(f"{spec.name[:44]:<44} {st.state:<8} {step:>7} {rate:>8}  {evals}{tries}")
    return "\n".join(lines)


# -------------------------------------------------------------------------------- driver
def run_sweep(path: str | Path, root: str | Path, address: str | None = None,
              refresh_s: float = 30.0, report: bool = True,
              imports: list[str] | tuple[str, ...] = (),
              only: list[str] | tuple[str, ...] = ()) -> int:
    """Validate, then run every unfinished grid point on Ray (those `only` selects, see
    select_runs); 0 when all are done, 1 when some failed or could not be adopted (a run
    of another config at its path)."""
    sweep = preflight(path, root, address, refresh_s, imports, only)
    root = Path(root)
    try:
        import ray
    except ImportError:
        raise AldaError("alda sweep needs Ray: pip install 'ray>=2.9' (or the project's "
                        "'[sweep]' extra)") from None
    created = not root.exists()
    driver = hold_root(root, sweep)  # before Ray: a second driver is refused at once
    try:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
        try:
            if address is not None:
                check_resources(sweep, [n["Resources"] for n in ray.nodes()
                                        if n.get("Alive")])
            if not (root / "sweep.yaml").exists():
                (root / "sweep.yaml").write_text(sweep.text)
            return _drive(ray, root, sweep, refresh_s, report)
        finally:
            ray.shutdown()
    finally:
        driver.release()
        if created and [p.name for p in root.iterdir()] == [".leases"]:
            with contextlib.suppress(OSError):  # refused before anything started
                (root / ".leases").rmdir()
                root.rmdir()


class _DriverLease(Lease):
    """A sweep driver's lease on its root, `ROOT/.leases/driver.<host>.<pid>.json`: a
    lease (host, pid, heartbeat) that also lists the runs the driver was given."""

    runs: list[str] = []

    def _record(self) -> bytes:
        return json.dumps({**json.loads(super()._record()), "runs": self.runs}).encode()


def hold_root(root: Path, sweep: Sweep) -> Lease:
    """This driver's lease on `root`, or one AldaError naming the live driver that already
    runs some of the same runs there (host, pid, since). Drivers of disjoint runs (--only)
    share a root; a driver's lease whose process is gone (or, from another host, whose
    heartbeat stopped) is stale, removed here and taken over. Each driver writes its own
    lease before it looks at the others', so of two started at once at least one is
    refused; `release()` on exit."""
    leases = root / ".leases"
    names = [r.name for r in sweep.runs]
    mine = leases / f"driver.{socket.gethostname()}.{os.getpid()}.json"
    try:
        lease = type("_DriverLease", (_DriverLease,), {"runs": names}).acquire(
            mine, same_process=True)
    except LeaseWriteError as exc:
        raise AldaError(f"cannot start the sweep in {root}: {exc}") from None
    if lease is None:  # this very host and pid: only a pid reused between containers
        raise AldaError(f"cannot take {mine}: another process of this host and pid holds it")
    for other in sorted(leases.glob("driver.*.json")):
        if other == mine:
            continue
        held, damage = Lease.inspect(other)
        if held is None:
            if damage is None:  # stale: a driver killed before it could release it
                with contextlib.suppress(OSError):
                    other.unlink()
            continue  # damaged: one being written, whose driver then sees this one
        theirs = held.get("runs")
        shared = [n for n in names if not isinstance(theirs, list) or n in theirs]
        if shared:
            lease.release()
            raise AldaError(
                f"{root} is in use by another alda sweep driver ({describe_holder(held)}), "
                f"which runs {len(shared)} of these {len(names)} runs (first "
                f"{shared[0]}); wait for it to end, or stop it (SIGTERM checkpoints its "
                "runs) and run this command again; --only splits a sweep between drivers "
                "of disjoint runs")
    return lease


def preflight(path: str | Path, root: str | Path, address: str | None = None,
              refresh_s: float = 30.0, imports: list[str] | tuple[str, ...] = (),
              only: list[str] | tuple[str, ...] = ()) -> Sweep:
    """Everything `alda sweep` checks before Ray starts, and `alda sweep --check` checks
    too (so --check passes exactly where the sweep would start): --refresh, the sweep file
    and every run's config, --out, --only, and (on a local Ray instance: no `address`) that
    this machine has one run's CPUs and GPUs. Returns the selected sweep."""
    if isinstance(refresh_s, bool) or not isinstance(refresh_s, (int, float)) or \
            not math.isfinite(refresh_s) or refresh_s <= 0:
        raise AldaError(f"--refresh must be a number of seconds > 0, got {quoted(refresh_s)}")
    sweep = load_sweep(path, imports)
    root = Path(root)
    check_root(root, sweep)  # the whole file, so every part of a split sweep is one sweep
    sweep = select_runs(sweep, only)
    if address is None:
        check_resources(sweep, local_resources())
    return sweep


def _drive(ray: Any, root: Path, sweep: Sweep, refresh_s: float, report: bool) -> int:
    """Run the sweep's unfinished grid points as Ray tasks until each is done, failed or a
    mismatch, with a progress table every `refresh_s` seconds and whenever a run changes
    state; then the summary (and, with `report`, the report over the done runs). 0 when
    none failed or mismatched, else 1."""
    driver = _Driver(ray, root, sweep)
    driver.start()
    with driver.stopping_on_signals():
        driver.wait_all(refresh_s)
    driver.clear_done_leases()
    return driver.summary(report)


class _Driver:
    """The grid points' states, the tasks in flight (Ray future -> run name) and the runs
    to look at again later (name -> when: a lease held elsewhere)."""

    def __init__(self, ray: Any, root: Path, sweep: Sweep) -> None:
        self.ray, self.root, self.sweep = ray, root, sweep
        self.task = ray.remote(execute_run).options(num_cpus=sweep.cpus, num_gpus=sweep.gpus,
                                                    max_retries=0)
        self.status = {s.name: Status() for s in sweep.runs}
        self.specs = {s.name: s for s in sweep.runs}
        self.futures: dict[Any, str] = {}
        self.retry_at: dict[str, float] = {}
        self.stopping = False  # asked to stop: the runs in flight checkpoint, none starts
        self.full_disk = ""  # why the root's disk is full: the sweep stopped for it

    @contextlib.contextmanager
    def stopping_on_signals(self) -> Iterator[None]:
        """While inside: the first SIGTERM or SIGINT asks the runs to stop (`stop`), a
        second one stops at once (KeyboardInterrupt; Ray's shutdown ends the workers)."""
        from alda.run.checkpoints import handling_stop_signals

        def on_signal(signum: int, _frame: Any) -> None:
            if self.stopping:
                raise KeyboardInterrupt
            print(f"\nalda sweep: received {signal.Signals(signum).name}; asking the "
                  f"{len(self.futures)} runs in flight to checkpoint and stop (a second "
                  "signal stops at once)", flush=True)
            self.stop()

        with handling_stop_signals(on_signal):
            yield

    def stop(self) -> None:
        """Ask every run in flight to checkpoint and stop; start nothing more."""
        self.stopping = True
        for name in self.futures.values():
            path = stop_file(self.root, name)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(f"{socket.gethostname()} pid {os.getpid()} "
                                f"{time.strftime('%Y-%m-%d %H:%M:%S')}\n")
            except OSError:  # a full disk: an empty file is the same request
                with contextlib.suppress(OSError):
                    path.touch()
        self.retry_at.clear()  # runs held elsewhere: not this driver's to stop

    def disk_full(self, name: str, error: str) -> None:
        """The root's disk is full: one line naming it, then stop as on SIGTERM (the runs
        in flight checkpoint where they still can; a checkpoint that does not fit leaves
        the previous one). Nothing is retried: every run writes to that disk."""
        self.status[name].state, self.status[name].error = "stopped", error
        if not self.full_disk:
            self.full_disk = error
            why = re.split(r"\.\s+(?=[A-Z])", error)[0]  # not its advice for `alda train`
            print(f"\nalda sweep: the disk of {self.root} is full ({describe_disk(self.root)})"
                  f": run {name} stopped ({shorten(why, 300)}); the sweep stops and its "
                  "runs keep their last checkpoints. Free some space there, then run the "
                  "same command again", flush=True)
        self.stop()

    def submit(self, name: str) -> None:
        if self.stopping:
            self.status[name].state = "stopped"
            return
        with contextlib.suppress(FileNotFoundError):  # an earlier driver's stop request
            stop_file(self.root, name).unlink()
        self.status[name].attempts += 1
        self.status[name].state = "running"
        spec = self.specs[name]
        self.futures[self.task.remote(str(self.root), {
            "name": name, "preset": spec.preset, "overrides": spec.overrides,
            "imports": self.sweep.imports})] = name

    def skip_done(self, name: str) -> None:
        """Count a finished run as done; a stale lease left by a worker killed between the
        run's summary and its release goes (the run itself is not opened)."""
        self.status[name].state = "done"
        lease = self.root / ".leases" / f"{name}.json"
        if lease.exists() and Lease.holder(lease) is None:
            with contextlib.suppress(OSError):
                lease.unlink()

    def clear_done_leases(self) -> None:
        """At the end: the leases of done runs that were still live when they were
        skipped (a driver killed between a run's end and its lease's release leaves one
        whose heartbeat goes stale only later) and are stale now."""
        for name, st in self.status.items():
            if st.state == "done":
                self.skip_done(name)

    def adoptable(self, name: str) -> bool:
        """False (and the state mismatch) where ROOT/<name> holds a run of another config."""
        differences = config_mismatch(self.root / name, self.specs[name].config)
        if differences:
            self.status[name].state, self.status[name].differences = "mismatch", differences
        return not differences

    def start(self) -> None:
        """Submit every grid point that is neither done, a mismatch nor alive elsewhere."""
        for name in self.specs:
            if not self.adoptable(name):
                continue
            if run_state(self.root / name) == "done":
                self.skip_done(name)  # skipped: never opened for writing
            elif Lease.holder(self.root / ".leases" / f"{name}.json") is not None:
                self.status[name].state, self.retry_at[name] = "waiting", time.time()
            else:
                self.submit(name)

    def wait_all(self, refresh_s: float) -> None:
        """Handle each finished task and each run due for another look until none is left,
        printing the progress table as it goes."""
        print(progress_table(self.root, self.sweep, self.status), flush=True)
        last_print = time.time()
        while self.futures or self.retry_at:
            if self.futures:
                ready, _ = self.ray.wait(list(self.futures), num_returns=1,
                                         timeout=min(refresh_s, 5.0))
            else:  # only runs held elsewhere: ray.wait([]) returns at once, so sleep
                ready = []
                time.sleep(max(0.0, min(refresh_s, 5.0,
                                        min(self.retry_at.values()) - time.time())))
            changed = False
            for ref in ready:
                self.finished(ref)
                changed = True
            changed = self.look_again() or changed
            if changed or time.time() - last_print >= refresh_s:
                print(progress_table(self.root, self.sweep, self.status), flush=True)
                last_print = time.time()

    def finished(self, ref: Any) -> None:
        """A task's end: done, a mismatch, busy (look again later) or stopped (resume)."""
        name = self.futures.pop(ref)
        try:
            result = self.ray.get(ref)
        except Exception as exc:  # the task raised, or its worker died
            self.failed_attempt(name, exc)
            return
        finally:
            if self.stopping:
                with contextlib.suppress(FileNotFoundError):
                    stop_file(self.root, name).unlink()
        st = self.status[name]
        if result["status"] == "done":
            st.state = "done"
        elif result["status"] == "mismatch":  # placed there while it was queued
            st.state = "mismatch"
            st.differences = list(result["differences"])
        elif result["status"] == "disk full":
            st.attempts -= 1  # not the run's failure: a retry would fill the same disk
            self.disk_full(name, str(result.get("error", "disk full")))
        elif result["status"] == "busy":  # alive elsewhere: look again later
            st.state = "waiting"
            st.attempts -= 1
            if not self.stopping:
                self.retry_at[name] = time.time() + 10
        else:  # stopped: by this driver (submit keeps it stopped), or a signal to its
            self.submit(name)  # worker (a preemption): resume it

    def failed_attempt(self, name: str, exc: Exception) -> None:
        """Keep the error's last line; retry while attempts are left, else failed."""
        message = str(exc).strip().splitlines()
        self.status[name].error = message[-1] if message else type(exc).__name__
        full = next((line for line in message if _DISK_FULL.search(line)), None)
        if full is not None:  # a full disk the task could not say so itself
            self.disk_full(name, full.strip())
        elif self.stopping:  # no retry; its last checkpoint stays
            self.status[name].state = "stopped"
        elif self.status[name].attempts <= self.sweep.max_retries:
            left = self.sweep.max_retries - self.status[name].attempts
            print(f"run {name}: attempt {self.status[name].attempts} failed "
                  f"({type(exc).__name__}: {shorten(self.status[name].error, 200)}); "
                  f"resubmitted ({left} retries left after this one)", flush=True)
            self.submit(name)
        else:
            self.status[name].state = "failed"

    def look_again(self) -> bool:
        """Each waiting run whose time has come: done, a mismatch, submitted once its lease
        is free, or another wait; True when any was looked at."""
        changed = False
        for name, when in list(self.retry_at.items()):
            if time.time() >= when:
                del self.retry_at[name]
                if not self.adoptable(name):
                    pass
                elif run_state(self.root / name) == "done":
                    self.skip_done(name)
                elif Lease.holder(self.root / ".leases" / f"{name}.json") is None:
                    self.submit(name)
                else:
                    self.retry_at[name] = time.time() + 10
                changed = True
        return changed

    def summary(self, report: bool) -> int:
        """Print the failed runs with their last log lines, the mismatches, the report line
        and the counts; 0 when none failed or mismatched, else 1."""
        root, status = self.root, self.status
        failed = [n for n, s in status.items() if s.state == "failed"]
        for name in failed:
            print(f"\nrun {name} failed after {status[name].attempts} attempts: "
                  f"{status[name].error}\nlast lines of {root / '.logs' / (name + '.log')}:")
            print("\n".join("  " + line for line in last_lines(root / ".logs" / f"{name}.log")))
        mismatched = [n for n, s in status.items() if s.state == "mismatch"]
        for name in mismatched:
            print(f"\nrun {name} not adopted: {root / name} holds a run of another config "
                  f"({describe_mismatch(status[name].differences)}); it was not counted, "
                  "resumed or touched: move it out of the sweep's root to run this grid point "
                  "there")
        done = [root / n for n, s in status.items() if s.state == "done"]
        stopped = [n for n, s in status.items() if s.state in ("stopped", "queued", "waiting")]
        if self.stopping:
            print(f"\nstopped: {len(stopped)} runs not finished; their checkpoints stay and "
                  "the same command resumes them")
        reported = _sweep_report(root, done) if report and done else ""
        print(f"sweep {self.sweep.name}: {len(done)} done, {len(failed)} failed, "
              f"{len(mismatched)} mismatch" + (f", {len(stopped)} stopped" * self.stopping)
              + reported)
        if failed or mismatched or self.full_disk:
            return 1
        return 3 if self.stopping and stopped else 0


def _sweep_report(root: Path, done: list[Path]) -> str:
    """Write ROOT/report over the done runs and print where; returns what the summary line
    adds (how many runs the report holds, or that there is none)."""
    from alda.report.build import report as write_report

    try:
        result = write_report([str(p) for p in done], root / "report")
    except AldaError as exc:
        print(f"\nno report: {exc}")
        return ", no report"
    counted = int(result.get("runs", len(done)))  # the runs its tables hold
    left = f" ({len(done) - counted} of the {len(done)} done runs left out, see " \
        "report.md)" if counted < len(done) else ""
    print(f"report over {counted} run{'s' * (counted != 1)}{left}: "
          f"{root / 'report' / 'report.md'}")
    return f", {counted} in the report"
