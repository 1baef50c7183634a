"""Learning curves as PNG, written beside the CSVs."""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path


def _read(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_curves(run_dir: str | Path, out: str | Path | None = None, title: str = "") -> Path:
    """Evaluation return per suite (mean +- std over episodes) and the training metrics
    that show learning: episode return, critic loss, reconstruction PSNR, alpha."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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

    for ax, (key, label) in zip(axes[1:], [("episode_return", "training episode return"),
                                           ("critic_loss", "critic loss"),
                                           ("psnr", "reconstruction PSNR (dB)")]):
        x, y = series(key)
        ax.plot(x, y)
        ax.set(title=label, xlabel="agent step")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
