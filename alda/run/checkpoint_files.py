"""Checkpoints that survive crashes: atomic writes (temporary file, fsync, rename), a
SHA-256 checksum beside each file, the previous good checkpoint kept until the new one
is complete, and a clear error for truncated or corrupted files."""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from alda.errors import AldaError
from alda.run.failpoints import failpoint

FORMAT = "alda-checkpoint-v1"
WRITTEN = "written.json"  # in checkpoints/: the checkpoints the run wrote, oldest first


def fsync_dir(path: Path) -> None:
    """Make a rename inside `path` durable."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path, data: bytes, fault: str | None = "checkpoint_write"
                       ) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        if fault is not None:
            failpoint(fault)
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_dir(path.parent)


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Write `state` to `path` atomically, with `path.sha256` holding its checksum. The
    checksum goes first: a process killed between the two leaves no checkpoint without
    its checksum (an orphan checksum, or one that does not match an older file of the
    same name, which is then refused as corrupted)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    torch.save({"format": FORMAT, **state}, buf)
    data = buf.getvalue()
    digest = hashlib.sha256(data).hexdigest()
    atomic_write_bytes(sidecar_of(path),
                       json.dumps({"sha256": digest, "bytes": len(data)}).encode(), None)
    atomic_write_bytes(path, data)
    return path


def sidecar_of(path: Path) -> Path:
    """`step_N.pt.sha256`, the checksum file beside a checkpoint."""
    return path.with_name(path.name + ".sha256")


def recorded_by_run(path: Path) -> bool:
    """Whether the run whose `checkpoints/` holds `path` recorded writing it
    (`written.json`): it then wrote its `.sha256` too."""
    try:
        names = json.loads((path.parent / WRITTEN).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(names, list) and path.name in names


REQUIRED_KEYS = ("step", "config")  # what `alda eval` and --resume read of every checkpoint


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load and verify a checkpoint; AldaError when missing, empty, truncated, corrupted,
    foreign, incomplete (no step or config) or holding non-finite weights."""
    path = Path(path)
    if not path.is_file():
        raise AldaError(f"checkpoint not found: {path}")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise AldaError(f"cannot read checkpoint {path}: {exc.strerror}") from None
    if not data:
        raise AldaError(f"checkpoint {path} is empty (0 bytes): its write never completed")
    sidecar = sidecar_of(path)
    verified = sidecar.is_file()
    if not verified and recorded_by_run(path):
        raise AldaError(f"checkpoint {path} is damaged: its checksum file {sidecar.name} is "
                        f"missing, and the run wrote one ({WRITTEN} records this "
                        "checkpoint), so the file cannot be verified")
    if verified:
        expected = _read_sidecar(sidecar)
        if len(data) != expected["bytes"]:
            raise AldaError(f"checkpoint {path} is truncated: {len(data)} bytes, "
                            f"expected {expected['bytes']}")
        if hashlib.sha256(data).hexdigest() != expected["sha256"]:
            raise AldaError(f"checkpoint {path} is corrupted: SHA-256 does not match "
                            f"{sidecar.name}")
    try:
        state = torch.load(io.BytesIO(data), map_location=map_location, weights_only=True)
    except Exception as exc:  # any unpickling failure means the file is not ours or is damaged
        raise AldaError(f"{path} is not a readable alda checkpoint ({type(exc).__name__}: "
                        f"{str(exc).splitlines()[0][:200]})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise AldaError(f"{path} is not an alda checkpoint (expected format {FORMAT})")
    missing = [k for k in REQUIRED_KEYS if k not in state]
    if missing:
        raise AldaError(f"checkpoint {path} is incomplete: it has no {' or '.join(missing)} "
                        f"(every alda checkpoint holds {', '.join(REQUIRED_KEYS)})")
    step = state["step"]
    if isinstance(step, bool) or not isinstance(step, int) or step < 0:
        raise AldaError(f"checkpoint {path} is damaged: its step is {step!r}, not a "
                        "step count (an integer >= 0)")
    if not isinstance(state["config"], dict):
        raise AldaError(f"checkpoint {path} is damaged: its config is a "
                        f"{type(state['config']).__name__}, not the run's config (a mapping)")
    bad = _non_finite(state)
    if bad is not None:
        raise AldaError(f"checkpoint {path} is damaged: {bad} holds non-finite values "
                        "(nan or inf)")
    if not verified:
        print(f"alda: warning: checkpoint {path} is not verified (no .sha256 beside it): "
              "a file alda wrote has one, a copy without it cannot be checked for damage",
              flush=True)
    return state


def _read_sidecar(sidecar: Path) -> dict[str, Any]:
    """The `.sha256` file's {"sha256": hex digest, "bytes": size}, or one AldaError."""
    try:
        expected = json.loads(sidecar.read_text())
    except (OSError, ValueError):
        expected = None
    if not (isinstance(expected, dict) and isinstance(expected.get("sha256"), str)
            and isinstance(expected.get("bytes"), int)
            and not isinstance(expected.get("bytes"), bool)):
        raise AldaError(f"checkpoint checksum file is corrupted: {sidecar} (expected JSON "
                        '{"sha256": HEX, "bytes": N})')
    return expected


def _non_finite(state: Any, where: str = "") -> str | None:
    """The first floating-point tensor (by its key path) with a nan or inf, or None."""
    if isinstance(state, torch.Tensor):
        if (state.is_floating_point() or state.is_complex()) and state.numel() and \
                not bool(torch.isfinite(state).all()):
            return where or "a tensor"
        return None
    if isinstance(state, dict):
        items = state.items()
    elif isinstance(state, (list, tuple)):
        items = enumerate(state)
    else:
        return None
    for key, value in items:
        found = _non_finite(value, f"{where}.{key}" if where else str(key))
        if found is not None:
            return found
    return None


CHECKPOINT_NAME = re.compile(r"step_\d{9}\.pt")


class CheckpointDir:
    """`run/checkpoints/step_000000123.pt` files, each with its `.sha256` and (when the
    replay is saved) its `.replay.json` manifest; keeps the newest `keep` good ones.
    Only files the run itself wrote, and recorded in `written.json`, are ever deleted: a
    checkpoint a user copied in beside them (`step_000000290_best.pt`) stays."""

    def __init__(self, directory: str | Path, keep: int = 2):
        self.dir = Path(directory)
        self.keep = max(1, keep)
        self.skipped: list[str] = []  # why latest_good passed over newer checkpoints

    def paths(self) -> list[Path]:
        """The run's checkpoints, by the names it writes, oldest first."""
        if not self.dir.is_dir():
            return []
        return sorted(p for p in self.dir.glob("step_*.pt") if CHECKPOINT_NAME.fullmatch(p.name))

    def written(self) -> list[str]:
        """Names this run recorded writing; a run directory from before the record
        existed counts every checkpoint named as the run names them."""
        try:
            names = json.loads((self.dir / WRITTEN).read_text())
            if isinstance(names, list) and all(isinstance(n, str) for n in names):
                return names
        except (OSError, ValueError):
            pass
        return [p.name for p in self.paths()]

    def save(self, step: int, state: dict[str, Any]) -> Path:
        self.move_aside_foreign(self.dir / f"step_{step:09d}.pt")
        path = save_checkpoint(self.dir / f"step_{step:09d}.pt", state)
        own = [n for n in self.written() if n != path.name] + [path.name]
        # Only once the new one is complete (and recorded) do older ones go.
        atomic_write_bytes(self.dir / WRITTEN, json.dumps(own).encode())
        existing = {p.name for p in self.paths()}
        gone = [n for n in own if n in existing][: -self.keep]
        for name in gone:
            old = self.dir / name
            old.unlink(missing_ok=True)
            for suffix in (".pt.sha256", ".replay.json"):
                old.with_name(old.stem + suffix).unlink(missing_ok=True)
            shutil.rmtree(old.with_suffix(".buffer"), ignore_errors=True)
        if gone:
            kept = [n for n in own if n not in gone]
            atomic_write_bytes(self.dir / WRITTEN, json.dumps(kept).encode())
        return path

    def move_aside_foreign(self, path: Path) -> Path | None:
        """A file at `path` that this run did not write (a checkpoint a user copied in
        under the run's own name) is renamed `step_N.foreign-STAMP.pt`, with its checksum,
        before the run writes its own there: nothing a user put in the folder is lost."""
        if not path.exists() or path.name in self.written():
            return None
        stamp = time.strftime("%Y%m%d-%H%M%S")
        aside = path.with_name(f"{path.stem}.foreign-{stamp}.pt")
        os.replace(path, aside)
        checksum = path.with_name(path.name + ".sha256")
        if checksum.exists():
            os.replace(checksum, aside.with_name(aside.name + ".sha256"))
        print(f"alda: {path} was not written by this run; moved it aside to {aside.name} "
              "before writing the run's own checkpoint there", flush=True)
        return aside

    def manifests(self) -> list[dict[str, Any]]:
        """The replay manifests of the kept checkpoints (the chunks still needed)."""
        out = []
        for path in self.dir.glob("step_*.replay.json") if self.dir.is_dir() else []:
            try:
                out.append(json.loads(path.read_text()))
            except (OSError, ValueError):
                continue
        return out

    def remove_temporary(self) -> None:
        """Delete what an interrupted write left: `*.tmp` files and directories, and a
        replay manifest whose checkpoint file was never written."""
        if not self.dir.is_dir():
            return
        for tmp in self.dir.glob("*.tmp"):
            if tmp.is_dir():
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                tmp.unlink(missing_ok=True)
        for manifest in self.dir.glob("step_*.replay.json"):
            if not manifest.with_name(manifest.name.replace(".replay.json", ".pt")).exists():
                manifest.unlink(missing_ok=True)

    def latest_good(self, map_location: str | torch.device = "cpu",
                    check: Callable[[Path, dict[str, Any]], Any] | None = None
                    ) -> tuple[Path, dict[str, Any]] | None:
        """Newest checkpoint that verifies (and passes `check`, which raises AldaError
        for a checkpoint whose other files are damaged); damaged newer ones are reported,
        listed in `skipped` and passed over."""
        self.skipped = []
        for path in reversed(self.paths()):
            try:
                state = load_checkpoint(path, map_location)
                if check is not None:
                    check(path, state)
                return path, state
            except AldaError as exc:
                self.skipped.append(f"{path.name}: {exc}")
                print(f"alda: warning: skipping {path.name}: {exc}", flush=True)
        return None
