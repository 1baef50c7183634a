"""A run directory: created without overwriting anything, its resolved config and
metadata written once, the disk it needs checked before the run starts, and its config
read back (with the few keys that may change) to resume it."""

from __future__ import annotations

import json
import platform
import shutil
import socket
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from alda import __version__
from alda.config import Config, build_dataclass, parse_overrides, set_dotted, to_dict
from alda.errors import AldaError
from alda.runtime import cpu_model

# Keys that may change when a run is resumed: they extend or re-schedule the run without
# changing what has been computed so far.
RESUME_OVERRIDABLE = ("train.steps", "train.eval_every", "train.shifted_eval_every",
                      "train.suite_eval_every", "train.eval_episodes",
                      "train.eval_workers", "train.eval_video", "train.checkpoint_every",
                      "train.keep_checkpoints", "train.log_every", "train.device",
                      "train.threads", "train.time_limit_min",
                      # the precision "auto" chose where the run started, on another machine
                      "agent.precision")


def versions() -> dict[str, str]:
    out = {"alda": __version__, "python": platform.python_version(), "torch": torch.__version__,
           "numpy": np.__version__}
    for dist in ("mujoco", "dm_control", "gymnasium", "av"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "missing"
    return out


def prepare_run_dir(run_dir: Path, force: bool) -> None:
    """Never overwrite a run: an existing non-empty directory is an error, or with
    --force it is moved aside (renamed), not deleted."""
    if run_dir.exists() and any(run_dir.iterdir()):
        if not force:
            raise AldaError(f"run directory {run_dir} already exists; use --resume {run_dir} "
                            "to continue it, --force to move it aside, or another --out")
        aside = run_dir.with_name(f"{run_dir.name}.old-{time.strftime('%Y%m%d-%H%M%S')}")
        run_dir.rename(aside)
        print(f"alda: moved existing {run_dir} to {aside}")
    run_dir.mkdir(parents=True, exist_ok=True)


def require_run_dir(run_dir: Path) -> None:
    if not (run_dir / "config.yaml").is_file():
        raise AldaError(f"cannot resume: {run_dir} is not a run directory (no config.yaml)")


def write_metadata(run_dir: Path, cfg: Config, device: torch.device,
                   extra: dict[str, Any] | None = None) -> None:
    """config.yaml (resolved) and meta.json (command, versions, seed, machine)."""
    (run_dir / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    meta = {"command": " ".join(sys.argv), "seed": cfg.train.seed, "versions": versions(),
            "host": socket.gethostname(), "cpu": cpu_model(),
            "cores": torch.get_num_threads(), "device": str(device),
            "cuda": torch.cuda.get_device_name() if device.type == "cuda" else None,
            **(extra or {}), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    (run_dir / "meta.json").write_text(json.dumps(meta, indent=2))


def check_disk(run_dir: Path, replay_bytes: int, model_bytes: int, keep_checkpoints: int,
               save_buffer: bool, interval_bytes: int = 0) -> None:
    """Refuse to start a run whose checkpoints would not fit on the disk. The replay is
    on disk once (its chunks are shared by the checkpoints, alda/replay_store.py), plus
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


def config_from_run(run_dir: Path, overrides: list[str] | None = None,
                    validate: Any = None) -> Config:
    """The run's own config, with `overrides` restricted to RESUME_OVERRIDABLE (e.g.
    `train.steps=20000` to extend a finished run); the new config is saved, the old one
    kept beside it. `validate(cfg)` checks the changed config."""
    data = yaml.safe_load((run_dir / "config.yaml").read_text())
    if overrides:
        for key, value in parse_overrides(overrides, []):
            if key not in RESUME_OVERRIDABLE:
                raise AldaError(f"{key} cannot change on --resume (it would change the run "
                                f"so far); allowed: {', '.join(RESUME_OVERRIDABLE)}")
            set_dotted(data, key, value)
    cfg = build_dataclass(Config, data)
    if overrides:
        if validate is not None:
            validate(cfg)
        old = run_dir / "config.yaml"
        stamp = time.strftime("%Y%m%d-%H%M%S")
        old.rename(run_dir / f"config.before-resume-{stamp}.yaml")
        old.write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    return cfg
