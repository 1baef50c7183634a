"""Incremental, checksummed persistence of the replay buffer inside the run directory.

A checkpoint used to write the whole buffer again: at the paper's scale up to 12 GB each
time, growing with the run. Here frames and transitions are written once, in append-only
chunks under `run/replay/`, each chunk holding the positions collected since the previous
checkpoint; a checkpoint writes its one new chunk and a small manifest (which chunks make
the buffer, their SHA-256, the sampler state). Bytes per checkpoint stay flat.

Chunk k covers stream positions [start, end) with start = the previous chunk's end - 1:
the previous chunk's last position was the newest frame when it was written, and its
transition (action, reward, flags) only became known later, so the next chunk carries it
again and, applied after, corrects it. A buffer smaller than the run (wrap-around) needs no
rewrite: a chunk whose positions all fell out of the buffer is left out of the next
manifest and deleted once no kept checkpoint lists it.

Files are written to `*.tmp`, fsynced and renamed. Loading verifies every chunk's checksum
and raises `DamagedChunk` naming the first that does not match.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from alda.errors import AldaError
from alda.replay import ReplayBuffer
from alda.run.checkpoint_files import atomic_write_bytes, fsync_dir
from alda.run.failpoints import failpoint

FORMAT = "alda-replay-v1"
# What a chunk holds per position, in file order.
FIELDS = ("frames", "actions", "rewards", "not_done", "episode_step", "has_next")


class DamagedChunk(AldaError):
    """A replay chunk is missing, truncated or does not match its checksum."""


class _HashingWriter:
    """A write-only file that hashes what passes through (np.save writes sequentially)."""

    def __init__(self, f: Any):
        self.f, self.sha, self.bytes = f, hashlib.sha256(), 0

    def write(self, data: bytes) -> int:
        self.sha.update(data)
        self.bytes += len(data)
        return self.f.write(data)


class ReplayStore:
    """The chunk files of one run's replay buffer (`run/replay/`)."""

    def __init__(self, directory: str | Path):
        self.dir = Path(directory)
        self.chunks: list[dict[str, Any]] = []  # the chunks of the newest manifest

    # ---------------------------------------------------------------- writing
    def _write_chunk(self, replay: ReplayBuffer, start: int, end: int) -> dict[str, Any]:
        self.dir.mkdir(parents=True, exist_ok=True)
        name = f"chunk_{start:012d}_{end:012d}.npy"
        path, tmp = self.dir / name, self.dir / (name + ".tmp")
        slots = np.arange(start, end) % replay.capacity
        with open(tmp, "wb") as f:
            out = _HashingWriter(f)
            for field in FIELDS:
                np.save(out, getattr(replay, field)[slots], allow_pickle=False)
            f.flush()
            failpoint("replay_chunk_write")
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fsync_dir(self.dir)
        return {"file": name, "start": start, "end": end, "sha256": out.sha.hexdigest(),
                "bytes": out.bytes}

    def sync(self, replay: ReplayBuffer) -> dict[str, Any]:
        """Write what is new since the last call as one chunk; return the manifest of the
        buffer as it is now (positions still in it, chunks that hold them)."""
        oldest = replay.total - min(replay.total, replay.capacity)
        done = self.chunks[-1]["end"] if self.chunks else 0
        if replay.total > done:
            start = max(done - 1, oldest, 0)
            self.chunks.append(self._write_chunk(replay, start, replay.total))
        self.chunks = [c for c in self.chunks if c["end"] > oldest]
        return {"format": FORMAT, "total": replay.total, "capacity": replay.capacity,
                "frame_stack": replay.frame_stack, "frame_shape": list(replay.frame_shape),
                "action_dim": replay.action_dim, "rng": replay.rng.bit_generator.state,
                "chunks": [dict(c) for c in self.chunks]}

    def new_bytes(self, manifest: dict[str, Any], previous: dict[str, Any] | None) -> int:
        """Bytes of chunks in `manifest` that `previous` did not list (what a checkpoint
        wrote)."""
        seen = {c["file"] for c in (previous or {}).get("chunks", [])}
        return sum(c["bytes"] for c in manifest["chunks"] if c["file"] not in seen)

    # ---------------------------------------------------------------- reading
    def verify(self, manifest: dict[str, Any]) -> None:
        """Check that every chunk of `manifest` is present, complete and unchanged."""
        for c in manifest["chunks"]:
            self._read_chunk(c, parse=False)

    def _read_chunk(self, c: dict[str, Any], parse: bool = True) -> list[np.ndarray]:
        path = self.dir / c["file"]
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise DamagedChunk(f"replay chunk {path} cannot be read ({exc.strerror})") from None
        if len(data) != c["bytes"]:
            raise DamagedChunk(f"replay chunk {path} is truncated: {len(data)} bytes, "
                               f"expected {c['bytes']}")
        if hashlib.sha256(data).hexdigest() != c["sha256"]:
            raise DamagedChunk(f"replay chunk {path} is damaged: its SHA-256 does not match "
                               "the checkpoint's manifest")
        if not parse:
            return []
        f = io.BytesIO(data)
        return [np.load(f, allow_pickle=False) for _ in FIELDS]

    def load(self, manifest: dict[str, Any], replay: ReplayBuffer) -> None:
        """Fill `replay` with the buffer the manifest describes (chunks verified first)."""
        same_layout = (manifest["frame_stack"], tuple(manifest["frame_shape"]),
                       manifest["action_dim"]) == (replay.frame_stack, replay.frame_shape,
                                                   replay.action_dim)
        total = int(manifest["total"])
        oldest_saved = total - min(total, int(manifest["capacity"]))
        oldest = total - min(total, replay.capacity)
        if not same_layout or oldest < oldest_saved:
            raise AldaError(
                f"the replay buffer saved in {self.dir} does not fit this run's (capacity "
                f"{replay.capacity}, frame_stack {replay.frame_stack}, frame "
                f"{replay.frame_shape}, action_dim {replay.action_dim}; saved: capacity "
                f"{manifest['capacity']}, frame_stack {manifest['frame_stack']}, frame "
                f"{tuple(manifest['frame_shape'])}, action_dim {manifest['action_dim']}, "
                f"{total} frames)")
        self.verify(manifest)
        for c in manifest["chunks"]:  # in order: a later chunk corrects its first position
            arrays = self._read_chunk(c)
            pos = np.arange(c["start"], c["end"])
            keep = pos >= oldest
            for field, values in zip(FIELDS, arrays):
                getattr(replay, field)[pos[keep] % replay.capacity] = values[keep]
        replay.total = total
        replay.rng.bit_generator.state = manifest["rng"]
        self.chunks = [dict(c) for c in manifest["chunks"]]

    # ------------------------------------------------------------ housekeeping
    def collect_garbage(self, manifests: list[dict[str, Any]]) -> None:
        """Delete chunks no manifest lists and leftover temporary files."""
        if not self.dir.is_dir():
            return
        listed = {c["file"] for m in manifests for c in m["chunks"]} | {
            c["file"] for c in self.chunks}
        for path in self.dir.iterdir():
            if path.name.endswith(".tmp") or (path.name.startswith("chunk_")
                                              and path.name not in listed):
                path.unlink(missing_ok=True)


def write_manifest(path: Path, manifest: dict[str, Any]) -> str:
    """Write the manifest atomically; returns its SHA-256 (the checkpoint records it)."""
    data = json.dumps(manifest).encode()
    atomic_write_bytes(path, data)
    return hashlib.sha256(data).hexdigest()


def read_manifest(path: Path, sha256: str) -> dict[str, Any]:
    try:
        data = path.read_bytes()
    except OSError:
        raise DamagedChunk(f"replay manifest {path} is missing") from None
    if hashlib.sha256(data).hexdigest() != sha256:
        raise DamagedChunk(f"replay manifest {path} is damaged: its SHA-256 does not match "
                           "the checkpoint's")
    manifest = json.loads(data)
    if manifest.get("format") != FORMAT:
        raise DamagedChunk(f"{path} is not an alda replay manifest (expected {FORMAT})")
    return manifest
