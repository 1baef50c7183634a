"""Learning curves as PNG, written beside the CSVs."""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path
from typing import Any


def pyplot() -> Any:
    """matplotlib.pyplot on the file-only Agg backend (no display needed): every figure
    alda writes is drawn through this."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _read(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_curves(run_dir: str | Path, out: str | Path | None = None, title: str = "") -> Path:
    """Evaluation return per suite (mean +- std over episodes) and the training metrics
    that show learning: episode return, critic loss, reconstruction PSNR, alpha."""
    plt = pyplot()

    run_dir = Path(run_dir)
    out = Path(out) if out else run_dir / "curves.png"
    evals, train = _read(run_dir / "eval.csv"), _read(run_dir / "train.csv")
    fig, axes = plt.subplots(1, 4, figsize=(18, 4))
    by_suite: dict[str, list[tuple[float, float, float]]] = defaultdict(list)
    random_policy: dict[str, float] = {}
    for r in evals:
        if r.get("policy", "agent") == "random":
            random_policy[r["suite"]] = float(r["return_mean"])
            continue
        by_suite[r["suite"]].append((float(r["step"]), float(r["return_mean"]),
                                     float(r["return_std"])))
    ax = axes[0]
    for value in random_policy.values():
        ax.axhline(value, color="grey", linestyle="--", label="random policy")
    for suite, pts in by_suite.items():
        pts.sort()
        x, m, s = zip(*pts)
        ax.plot(x, m, marker="o", label=suite)
        ax.fill_between(x, [a - b for a, b in zip(m, s)], [a + b for a, b in zip(m, s)],
                        alpha=0.2)
    ax.set(title="evaluation return (mean action)", xlabel="agent step", ylabel="return")
    if by_suite:
        ax.legend()

    def series(key: str) -> tuple[list[float], list[float]]:
        xs, ys = [], []
        for r in train:
            if r.get(key) not in (None, ""):
                xs.append(float(r["step"]))
                ys.append(float(r[key]))
        return xs, ys

    for ax, (key, label, unit) in zip(axes[1:], [
            ("episode_return", "training episode return", "return (sampled actions)"),
            ("critic_loss", "critic loss", "mean squared TD error"),
            ("psnr", "reconstruction PSNR", "PSNR (dB)")]):
        x, y = series(key)
        ax.plot(x, y)
        ax.set(title=label, xlabel="agent step", ylabel=unit)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def step_clock(run_dir: str | Path) -> list[tuple[int, float]]:
    """(agent step, training wall-clock seconds) from train.csv's log rows, in step order."""
    rows = _read(Path(run_dir) / "train.csv")
    return sorted((int(float(r["step"])), float(r["elapsed_s"])) for r in rows
                  if r.get("elapsed_s") not in (None, ""))


def eval_points(run_dir: str | Path, suite: str = "train") -> list[tuple[int, float, float]]:
    """(agent step, wall-clock seconds, mean return) of the agent's evaluations on `suite`.

    The wall-clock is the eval row's own `elapsed_s` when it has one, else interpolated
    from train.csv's (step, elapsed_s) log (runs from before eval rows carried it); it
    counts training time across resumes, not the time a run was stopped."""
    import numpy as np

    run_dir = Path(run_dir)
    clock = step_clock(run_dir)
    steps, secs = zip(*clock) if clock else ((), ())
    points = []
    for r in _read(run_dir / "eval.csv"):
        if r["suite"] != suite or r.get("policy", "agent") != "agent":
            continue
        step = int(float(r["step"]))
        if r.get("elapsed_s") not in (None, ""):
            elapsed = float(r["elapsed_s"])
        else:
            elapsed = float(np.interp(step, [0.0, *steps], [0.0, *secs]))
        points.append((step, elapsed, float(r["return_mean"])))
    return sorted(points)


def seconds_to_step(clock: list[tuple[int, float]], step: int) -> float | None:
    """Training wall-clock at which a run with this `step_clock` passed agent step `step`
    (interpolated between log rows), or None when it never got there: the pace of runs
    that learn alike."""
    import numpy as np

    if not clock or clock[-1][0] < step:
        return None
    steps, secs = zip(*clock)
    return float(np.interp(step, [0, *steps], [0.0, *secs]))


def time_to_level(points: list[tuple[int, float, float]], level: float
                  ) -> tuple[int, float] | None:
    """(step, seconds) of the first evaluation whose return reaches `level`, or None."""
    for step, elapsed, ret in points:
        if ret >= level:
            return step, elapsed
    return None


def plot_comparison(runs: dict[str, str | Path], out: str | Path, suite: str = "train",
                    title: str = "") -> Path:
    """One suite's evaluation return for several runs, against agent steps and against
    training wall-clock (minutes): how much sooner a faster configuration gets there."""
    plt = pyplot()

    fig, axes = plt.subplots(1, 3, figsize=(18, 4))
    for label, run_dir in runs.items():
        clock = step_clock(run_dir)
        if clock:
            axes[2].plot([c[1] / 60 for c in clock], [c[0] for c in clock], label=label)
        pts = eval_points(run_dir, suite)
        if not pts:
            continue
        steps, secs, rets = zip(*pts)
        axes[0].plot(steps, rets, marker="o", label=label)
        axes[1].plot([s / 60 for s in secs], rets, marker="o", label=label)
    axes[0].set(title=f"evaluation return on {suite}", xlabel="agent step", ylabel="return")
    axes[1].set(title=f"evaluation return on {suite}", xlabel="training wall-clock (min)",
                ylabel="return")
    axes[2].set(title="pace (evaluations included)", xlabel="training wall-clock (min)",
                ylabel="agent step")
    for ax in axes:
        ax.legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
