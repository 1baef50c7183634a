"""Checkpoint cost against run length: the old full copy of the replay buffer at every
checkpoint against the incremental chunks (alda/run/replay_chunks.py), with the real ALDA
agent's training state, fsync included, on this machine's disk.

    .venv/bin/python scripts/bench_checkpoint.py --out docs/results/checkpoint_bench

The paper's settings (64x64 frames, buffer capacity 1e6, batch 128, a checkpoint every
50,000 steps) are scaled by 1/10 in time to fit this disk: a checkpoint every 5,000 steps,
100,000 steps in all. A second pair of rows uses a buffer of 30,000 (it wraps around).
Writes OUT/checkpoint_bench.csv, .json and .png.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import time
from pathlib import Path

import numpy as np

from alda.agents import make
from alda.perf.runtime import cpu_model
from alda.replay import ReplayBuffer
from alda.run.checkpoint_files import CheckpointDir
from alda.run.replay_chunks import ReplayStore, write_manifest

OBS = (9, 64, 64)
EPISODE = 500  # agent steps per episode (action repeat 2)


def dir_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def snapshot(path: Path) -> dict[Path, tuple[int, int]]:
    return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in path.rglob("*")
            if p.is_file()} if path.exists() else {}


def bench(method: str, capacity: int, steps: int, every: int, root: Path,
          agent_state: dict) -> list[dict]:
    run = root / f"{method}_{capacity}"
    shutil.rmtree(run, ignore_errors=True)
    replay = ReplayBuffer(capacity, (3, 64, 64), 6, 3, seed=0)
    store = ReplayStore(run / "replay")
    ckpts = CheckpointDir(run / "checkpoints", keep=2)
    rng = np.random.default_rng(0)
    pool = rng.integers(0, 256, (64, *OBS), dtype=np.uint8)
    action = np.zeros(6, np.float32)
    rows, step = [], 0
    while step < steps:
        for _ in range(every):
            if step % EPISODE == 0:
                replay.add_first(pool[step % 64])
            replay.add(action, 0.0, pool[(step + 1) % 64], False)
            step += 1
        before = snapshot(run)
        t0 = time.perf_counter()
        path = ckpts.dir / f"step_{step:09d}.pt"
        state = {"agent": agent_state, "step": step}
        if method == "full_copy":  # what every checkpoint did before
            replay.save_atomic(path.with_suffix(".buffer"))
        else:
            manifest = store.sync(replay)
            ckpts.dir.mkdir(parents=True, exist_ok=True)
            manifest_path = path.with_name(path.stem + ".replay.json")
            state["replay_manifest"] = {"file": manifest_path.name,
                                        "sha256": write_manifest(manifest_path, manifest)}
        ckpts.save(step, state)
        if method != "full_copy":
            store.collect_garbage(ckpts.manifests())
        seconds = time.perf_counter() - t0
        # Files this checkpoint created or rewrote.
        written = sum(size for p, (size, mtime) in snapshot(run).items()
                      if before.get(p, (None, None))[1] != mtime)
        rows.append({"method": method, "capacity": capacity, "step": step,
                     "write_s": round(seconds, 3), "bytes_written": written,
                     "disk_bytes": dir_bytes(run)})
        print(f"{method:12s} capacity {capacity:>9,} step {step:>7,}: {seconds:6.2f} s, "
              f"{written / 1e6:8.1f} MB written, {dir_bytes(run) / 1e6:8.1f} MB on disk",
              flush=True)
    shutil.rmtree(run, ignore_errors=True)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--scratch", default="/tmp/alda_checkpoint_bench",
                   help="where the runs are written (deleted after)")
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--every", type=int, default=5_000)
    args = p.parse_args()
    out, scratch = Path(args.out), Path(args.scratch)
    out.mkdir(parents=True, exist_ok=True)
    agent_state = make("alda", OBS, 6).train_state()
    rows = []
    for capacity in (1_000_000, 30_000):
        for method in ("full_copy", "incremental"):
            rows += bench(method, capacity, args.steps, args.every, scratch, agent_state)
    with open(out / "checkpoint_bench.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "checkpoint_bench.json").write_text(json.dumps(
        {"machine": cpu_model(), "steps": args.steps, "every": args.every,
         "frame": "3x64x64 uint8, frame stack 3", "rows": rows}, indent=2))
    plot(rows, out / "checkpoint_bench.png")


def plot(rows: list[dict], path: Path) -> None:
    from alda.report.curves import pyplot

    plt = pyplot()

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for (method, capacity), style in {("full_copy", 1_000_000): "C3-", ("incremental", 1_000_000):
                                      "C0-", ("full_copy", 30_000): "C3--",
                                      ("incremental", 30_000): "C0--"}.items():
        sel = [r for r in rows if r["method"] == method and r["capacity"] == capacity]
        label = f"{method.replace('_', ' ')}, buffer {capacity:,}"
        x = [r["step"] for r in sel]
        axes[0].plot(x, [r["write_s"] for r in sel], style, label=label)
        axes[1].plot(x, [r["bytes_written"] / 1e6 for r in sel], style, label=label)
    axes[0].set_ylabel("checkpoint write time (s)")
    axes[1].set_ylabel("MB written per checkpoint")
    for ax in axes:
        ax.set_xlabel("run length (agent steps)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Checkpoint cost: full replay copy vs incremental chunks (64x64, ALDA)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
