"""A picture of one task under several suites: one row per suite, frames over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from alda.envs.suites import check_suite, make_env
from alda.errors import AldaError
from alda.report.curves import pyplot


def suite_frames(
    task: str,
    suites: list[str],
    seed: int = 0,
    frames: int = 4,
    size: int = 128,
    every: int = 15,
    colors: str | Path | None = None,
    videos: str | Path | None = None,
    intensity: float = 0.025,
) -> dict[str, list[np.ndarray]]:
    """For each suite, ``frames`` HxWx3 images: the reset frame, then one every ``every``
    agent steps. Every suite gets the same seed and the same random actions, so the rows
    show the same motion under different distractions."""
    for suite in suites:
        check_suite(suite)
    if frames < 1:
        raise AldaError(f"--frames must be >= 1 (got {frames})")
    out: dict[str, list[np.ndarray]] = {}
    for suite in suites:
        env = make_env(task, suite, seed=seed, image_size=size, frame_stack=1,
                       colors=colors, videos=videos, intensity=intensity)
        actions = np.random.default_rng(seed).uniform(-1, 1, (frames * every,) +
                                                      env.action_space.shape)
        obs, _ = env.reset(seed=seed)
        shots = [obs[-3:].transpose(1, 2, 0)]
        for i in range(1, frames * every):
            if len(shots) == frames:
                break
            obs, _, term, trunc, _ = env.step(actions[i])
            if i % every == 0:
                shots.append(obs[-3:].transpose(1, 2, 0))
            if term or trunc:
                obs, _ = env.reset()
        env.close()
        out[suite] = shots
    return out


def save_grid(images: dict[str, list[np.ndarray]], out: str | Path, title: str = "") -> Path:
    """Write the rows as a labelled PNG."""
    plt = pyplot()

    out = Path(out)
    if out.parent and not out.parent.exists():
        raise AldaError(f"output folder {str(out.parent)!r} does not exist")
    rows = list(images)
    cols = max(len(v) for v in images.values())
    fig, axes = plt.subplots(len(rows), cols, figsize=(1.6 * cols + 0.9, 1.6 * len(rows) + 0.3),
                             squeeze=False)
    for r, suite in enumerate(rows):
        for c in range(cols):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            for spine in ax.spines.values():
                spine.set_visible(False)
            if c < len(images[suite]):
                ax.imshow(images[suite][c], interpolation="nearest")
            if c == 0:
                ax.set_ylabel(suite, fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(pad=0.3, rect=(0, 0, 1, 0.97 if title else 1))
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
