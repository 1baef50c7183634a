"""Agent steps per second for each suite, measured side by side with ``train``.

Suites are timed in interleaved rounds (train, color_easy, ..., train, color_easy, ...) so
that load from other processes on the machine hits all of them alike. Resets are counted
where episodes end, as in training and evaluation. Construction is not timed.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from alda.envs.suites import SUITES, check_suite, make_env
from alda.perf.runtime import cpu_model


def bench(
    task: str = "walker-walk",
    suites: tuple[str, ...] | list[str] = SUITES,
    steps: int = 500,
    rounds: int = 5,
    image_size: int = 64,
    seed: int = 0,
    colors: str | Path | None = None,
    videos: str | Path | None = None,
    intensity: float = 0.025,
) -> dict:
    """Time ``steps`` agent steps per suite (in ``rounds`` interleaved chunks)."""
    suites = list(suites)
    if "train" not in suites:
        suites.insert(0, "train")
    for suite in suites:
        check_suite(suite)
    envs, sources = {}, {}
    for suite in suites:
        env = make_env(task, suite, seed=seed, image_size=image_size, colors=colors,
                       videos=videos, intensity=intensity)
        env.reset(seed=seed)
        envs[suite] = env
        sources[suite] = "; ".join(d.describe() for d in env.distractions) or "plain task"
    rng = np.random.default_rng(seed)
    elapsed = dict.fromkeys(suites, 0.0)
    done = dict.fromkeys(suites, 0)
    resets = dict.fromkeys(suites, 0)
    per_round = max(1, steps // rounds)
    for r in range(rounds):
        chunk = per_round if r < rounds - 1 else steps - per_round * (rounds - 1)
        for suite in suites:
            env = envs[suite]
            actions = rng.uniform(-1, 1, (chunk,) + env.action_space.shape).astype(np.float32)
            start = time.perf_counter()
            for a in actions:
                _, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    env.reset()
                    resets[suite] += 1
            elapsed[suite] += time.perf_counter() - start
            done[suite] += chunk
    train_ms = 1000 * elapsed["train"] / done["train"]
    results = {}
    for suite in suites:
        ms = 1000 * elapsed[suite] / done[suite]
        results[suite] = {
            "steps": done[suite],
            "resets": resets[suite],
            "steps_per_s": done[suite] / elapsed[suite],
            "ms_per_step": ms,
            "vs_train": ms / train_ms,
            "source": sources[suite],
        }
    for env in envs.values():
        env.close()
    return {
        "task": task,
        "image_size": image_size,
        "intensity": intensity,
        "action_repeat": envs["train"].action_repeat,
        "machine": {
            "cpu": cpu_model(),
            "cores": os.cpu_count(),
            "mujoco_gl": os.environ.get("MUJOCO_GL", ""),
        },
        "suites": results,
    }


def format_table(report: dict) -> str:
    lines = [
        f"{report['task']} at {report['image_size']}px, action repeat "
        f"{report['action_repeat']}; {report['machine']['cpu']}, {report['machine']['cores']} "
        f"cores, MUJOCO_GL={report['machine']['mujoco_gl']}",
        f"{'suite':<16}{'steps/s':>9}{'ms/step':>9}{'x train':>9}  source",
    ]
    for suite, row in report["suites"].items():
        lines.append(
            f"{suite:<16}{row['steps_per_s']:>9.1f}{row['ms_per_step']:>9.1f}"
            f"{row['vs_train']:>9.2f}  {row['source']}"
        )
    return "\n".join(lines)
