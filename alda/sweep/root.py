"""A sweep's root on disk against its sweep: the state of each grid point's run directory,
whether a directory at a grid point's path is that grid point's run, and whether ROOT may
hold this sweep at all.

A directory at a grid point's path is adopted (skipped as done, resumed) only when its
config.yaml is that grid point's config, up to the keys a resume may change; one of another
config (another seed, a run placed there by hand) is reported as a mismatch and left
untouched, and the sweep exits non-zero.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import yaml

from alda.config import load_yaml
from alda.errors import AldaError, shorten
from alda.run.directory import flatten, normalized_config, resume_overridable
from alda.sweep.spec import Sweep, canonical, shown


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
        if canonical(a) != canonical(b):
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
        return [("config.yaml", f"not a mapping but {shown(recorded)}", ABSENT)]
    # `note` is free text (a preset's explanation) that changes nothing a run computes: a
    # preset whose note was reworded still owns its unfinished runs.
    return [d for d in config_differences(recorded, expected) if d[0] != "note"]


def describe_mismatch(differences: list[tuple[str, Any, Any]], limit: int = 0) -> str:
    """`train.seed: 2 in the run, 1 in the sweep; ...` (the first `limit` keys, 0: all)."""
    listed = differences[:limit] if limit else differences
    text = "; ".join(f"config.yaml {a}" if k == "config.yaml" else
                     f"{k}: {shown(a)} in the run, {shown(b)} in the sweep"
                     for k, a, b in listed)
    return text + (f"; and {len(differences) - limit} more" if len(listed) < len(differences)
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
