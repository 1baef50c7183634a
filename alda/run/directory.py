"""A run directory: created without overwriting anything, its resolved config and
metadata written once, the disk it needs checked before the run starts, and its config
read back (with the few keys that may change) to resume it."""

from __future__ import annotations

import errno
import json
import os
import platform
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from alda import __version__
from alda.agents import config_classes
from alda.config import (
    Config,
    build_dataclass,
    dump_yaml,
    load_yaml,
    parse_overrides,
    set_dotted,
    to_dict,
)
from alda.errors import AldaError, resume_command, shorten
from alda.perf.runtime import cpu_model
from alda.run.lease import Lease, LeaseWriteError, describe_holder

# Keys that may change when a run is resumed: they extend or re-schedule the run without
# changing what has been computed so far.
RESUME_OVERRIDABLE = ("train.steps", "train.eval_every", "train.shifted_eval_every",
                      "train.suite_eval_every", "train.eval_episodes",
                      "train.eval_workers", "train.eval_video", "train.checkpoint_every",
                      "train.keep_checkpoints", "train.log_every", "train.device",
                      "train.threads", "train.time_limit_min",
                      # the precision "auto" chose where the run started, on another
                      # machine, and compilation (speed only, the same mathematics)
                      "speed.precision", "speed.compile")


def versions() -> dict[str, str]:
    out = {"alda": __version__, "python": platform.python_version(), "torch": torch.__version__,
           "numpy": np.__version__}
    for dist in ("mujoco", "dm_control", "gymnasium", "av"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "missing"
    return out


def code_version() -> dict[str, Any]:
    """The git commit of the alda code this process runs, and whether its tracked files
    differ from that commit (a run's results belong to a commit, not a version number);
    {"commit": None, ...} with the reason where the code is not in a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], check=True,
                                capture_output=True, text=True, timeout=10).stdout.strip()
        status = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                 "--untracked-files=no"], check=True, capture_output=True,
                                text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError) as exc:
        why = "git not found" if isinstance(exc, FileNotFoundError) else \
            "not in a git checkout (an installed package)"
        return {"commit": None, "dirty": None, "why": why}
    return {"commit": commit, "dirty": bool(status.strip())}


# What started this process, where sys.argv does not say it (a sweep's Ray worker).
COMMAND_ENV = "ALDA_COMMAND"


def command_line() -> str:
    return os.environ.get(COMMAND_ENV) or " ".join(sys.argv)


RUN_LOCK = "run.lock"


def lock_run_dir(run_dir: Path) -> Lease:
    """Hold `RUN/run.lock` for this process: one live process per run directory (two
    `alda train --out X` at once, or `--resume X` while X trains, would interleave their
    rows in one train.csv). Refused with one line naming the holder; a lock whose process
    is gone (or, from another host, whose heartbeat stopped) is stale and taken over, and
    so is a damaged one (with a line saying so). A read-only or full filesystem is one
    AldaError naming the directory."""
    try:
        lease = Lease.acquire(run_dir / RUN_LOCK, same_process=True)
    except LeaseWriteError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            how = "free some space and run the command again"
        else:
            how = ("a run writes its lock, logs and checkpoints in its directory: give "
                   "an --out in a writable place, or copy the run there and --resume it")
        raise AldaError(f"cannot use run directory {run_dir}: {exc.why} (writing "
                        f"{exc.path.name}); {how}") from None
    if lease is None:
        raise AldaError(in_use(run_dir, Lease.holder(run_dir / RUN_LOCK) or {}))
    return lease


def in_use(run_dir: Path, held: dict[str, Any]) -> str:
    return (f"run directory {run_dir} is in use by another alda process "
            f"({describe_holder(held)}); wait for it to end, or stop it (SIGTERM "
            f"checkpoints it) and then {resume_command(run_dir)}")


def prepare_run_dir(run_dir: Path, force: bool) -> None:
    """Never overwrite a run: an existing non-empty directory is an error, or with
    --force it is moved aside (renamed), not deleted; a directory another live process
    holds is never moved."""
    if run_dir.is_file() or any(p.is_file() for p in run_dir.parents):
        blocker = run_dir if run_dir.is_file() else next(p for p in run_dir.parents
                                                         if p.is_file())
        raise AldaError(f"--out {run_dir}: {blocker} is a file, not a directory; give a "
                        "directory path for the run")
    held = Lease.holder(run_dir / RUN_LOCK)
    if held is not None:
        raise AldaError(in_use(run_dir, held))
    try:
        if run_dir.exists() and any(run_dir.iterdir()):
            if not force:
                raise AldaError(f"run directory {run_dir} already exists; use "
                                f"{resume_command(run_dir)} to continue it, --force to "
                                "move it aside, or another --out")
            # RUN.old-STAMP, or RUN.old-STAMP-2, -3, ... where that name is taken.
            stamp = f"{run_dir.name}.old-{time.strftime('%Y%m%d-%H%M%S')}"
            aside, n = run_dir.with_name(stamp), 1
            while aside.exists() or aside.is_symlink():
                n += 1
                aside = run_dir.with_name(f"{stamp}-{n}")
            run_dir.rename(aside)
            print(f"alda: moved existing {run_dir} to {aside}")
        run_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=run_dir):  # can the run write here at all?
            pass
    except OSError as exc:
        raise AldaError(f"--out {run_dir}: cannot write the run directory "
                        f"({exc.strerror or exc}); give an --out in a writable place") from None


def require_run_dir(run_dir: Path) -> None:
    if not (run_dir / "config.yaml").is_file():
        raise AldaError(f"cannot resume: {run_dir} is not a run directory (no config.yaml)")


def write_metadata(run_dir: Path, cfg: Config, device: torch.device,
                   extra: dict[str, Any] | None = None) -> None:
    """config.yaml (resolved) and meta.json (command, code commit, versions, seed,
    machine)."""
    meta = {"command": command_line(), "code": code_version(), "seed": cfg.train.seed,
            "versions": versions(),
            "host": socket.gethostname(), "cpu": cpu_model(),
            "cores": torch.get_num_threads(), "device": str(device),
            "cuda": torch.cuda.get_device_name() if device.type == "cuda" else None,
            **(extra or {}), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    for name, text in (("config.yaml", dump_yaml(to_dict(cfg))),
                       ("meta.json", json.dumps(meta, indent=2))):
        try:
            (run_dir / name).write_text(text)
        except OSError as exc:
            if exc.errno in (errno.ENOSPC, errno.EDQUOT):
                why = "the disk is full; free some space or give an --out on another disk"
            else:
                why = f"{exc.strerror or exc}; give an --out in a writable place"
            raise AldaError(f"cannot write {run_dir / name}: {why}") from None


def read_metadata(run_dir: Path) -> dict[str, Any]:
    """The run's meta.json ({} when it is missing or unreadable)."""
    try:
        meta = json.loads((run_dir / "meta.json").read_text())
    except (OSError, ValueError):
        return {}
    return meta if isinstance(meta, dict) else {}


def check_disk(run_dir: Path, replay_bytes: int, model_bytes: int, keep_checkpoints: int,
               save_buffer: bool, interval_bytes: int = 0) -> None:
    """Refuse to start a run whose checkpoints would not fit on the disk. The replay is
    on disk once (its chunks are shared by the checkpoints, alda/run/replay_chunks.py), plus
    what the kept checkpoints still list of positions a full buffer has overwritten: up
    to one checkpoint interval (`interval_bytes`) each."""
    copies = keep_checkpoints + 1  # a new one is written before old ones go
    replay = replay_bytes + keep_checkpoints * interval_bytes if save_buffer else 0
    need = copies * model_bytes + replay
    free = shutil.disk_usage(run_dir).free
    if need > free:
        raise AldaError(
            f"not enough disk for this run in {run_dir}: planned {need / 1e9:.2f} GB "
            f"({copies} checkpoints x model {model_bytes / 1e9:.2f} GB + replay "
            f"{replay / 1e9:.2f} GB), free {free / 1e9:.2f} GB; lower "
            "train.buffer_capacity or keep_checkpoints, or set train.save_buffer=false")


def resume_overridable(key: str) -> bool:
    """Whether `key` may change on --resume: RESUME_OVERRIDABLE, and every agent learning
    rate (`agent.*_lr`: the divergence message recommends a lower one)."""
    return key in RESUME_OVERRIDABLE or (key.startswith("agent.") and key.endswith("_lr"))


def read_run_config(run_dir: Path) -> dict[str, Any]:
    """The run's config.yaml as a mapping, or one AldaError saying what is wrong with it."""
    path = run_dir / "config.yaml"
    try:
        text = path.read_text()
    except OSError as exc:
        raise AldaError(f"cannot read {path}: {exc.strerror}") from None
    try:
        data = load_yaml(text, str(path))
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0]
        raise AldaError(f"{path} is not valid YAML ({first}); it is the run's resolved "
                        "config, restore it (a copy is in each checkpoint)") from None
    if not isinstance(data, dict):
        kind = "empty" if data is None else f"a {type(data).__name__}"
        raise AldaError(f"{path} is {kind}, not the run's config (a mapping of sections); "
                        "restore it (a copy is in each checkpoint)")
    return data


def config_from_run(run_dir: Path, overrides: list[str] | None = None,
                    validate: Any = None) -> Config:
    """The run's own config, with `overrides` restricted to `resume_overridable` keys
    (e.g. `train.steps=20000` to extend a finished run). Nothing is written here: the
    Trainer checks the result against the checkpoint and then records it
    (`record_resume`). `validate(cfg)` checks the changed config."""
    data = Config.upgrade(read_run_config(run_dir))  # an older layout: speed under agent
    if overrides:
        for key, value in parse_overrides(overrides, []):
            if not resume_overridable(key):
                raise AldaError(f"{shorten(key)} cannot change on --resume (it would change "
                                "the run "
                                f"so far); allowed: {', '.join(RESUME_OVERRIDABLE)} and "
                                "any agent learning rate (agent.*_lr)")
            set_dotted(data, key, value)
    cfg = build_dataclass(Config, data)
    if validate is not None:
        validate(cfg)
    return cfg


def flatten(config: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"train.steps": 100, ...} of a nested config mapping."""
    out: dict[str, Any] = {}
    for key, value in config.items():
        full = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict) and key in ("env", "train", "speed", "agent"):
            out.update(flatten(value, full))
        else:
            out[full] = value
    return out


def normalized_config(data: dict[str, Any]) -> dict[str, Any]:
    """A recorded config with every default filled in (the agent's too), so configs
    written by older versions compare equal where they mean the same run."""
    cfg = build_dataclass(Config, data)
    cls = config_classes().get(cfg.agent_name)
    if cls is not None:
        cfg.agent = to_dict(build_dataclass(cls, cfg.agent, prefix="agent"))
    return to_dict(cfg)


def changed_keys(old: dict[str, Any], new: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
    """{key: (old, new)} where two flattened configs differ."""
    a, b = flatten(old), flatten(new)
    return {k: (a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)}


def record_resume(run_dir: Path, cfg: Config, step: int) -> dict[str, tuple[Any, Any]]:
    """Save a config that --resume changed (the old config.yaml kept beside it as
    config.before-resume-STAMP.yaml) and add the change to meta.json's `resumes`; returns
    the changed keys (nothing is written when there are none). Both configs are compared
    normalised, so that an older layout of the same settings is no change."""
    changes = changed_keys(normalized_config(read_run_config(run_dir)),
                           normalized_config(to_dict(cfg)))
    if not changes:
        return {}
    stamp = time.strftime("%Y%m%d-%H%M%S")
    old = run_dir / "config.yaml"
    old.rename(run_dir / f"config.before-resume-{stamp}.yaml")
    old.write_text(dump_yaml(to_dict(cfg)))
    meta = read_metadata(run_dir)
    meta.setdefault("resumes", []).append({
        "at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "step": step,
        "command": command_line(), "code": code_version(),
        "changed": {k: {"before": a, "after": b} for k, (a, b) in changes.items()}})
    (run_dir / "meta.json").write_text(json.dumps(meta, indent=2))
    return changes
