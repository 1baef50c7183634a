"""The figures of `alda analyze`, each readable without the code: every panel says what
it shows (suite, checkpoint step), every axis its quantity, every colour scale its bar."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from alda.report.curves import pyplot


def _hwc(image: np.ndarray) -> np.ndarray:
    return image.transpose(1, 2, 0)  # (3, H, W) -> (H, W, 3)


def reconstructions(images: np.ndarray, decoded: np.ndarray, title: str, path: Path) -> None:
    """Originals over their decodings, (N, 3, H, W) uint8 each."""
    plt = pyplot()
    n = len(images)
    fig, axes = plt.subplots(2, n, figsize=(1.3 * n, 3.0), squeeze=False)
    for i in range(n):
        for row, batch in enumerate((images, decoded)):
            ax = axes[row, i]
            ax.imshow(_hwc(batch[i]))
            ax.set_xticks([])
            ax.set_yticks([])
    axes[0, 0].set_ylabel("observed")
    axes[1, 0].set_ylabel("decoded")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def traversals(rows: list[np.ndarray], codebook: np.ndarray, title: str, path: Path) -> None:
    """Row j: latent j set to each of its codebook values (columns, value above each
    tile), the other latents held at one observation's associated values."""
    plt = pyplot()
    n_lat, n_val = codebook.shape
    fig, axes = plt.subplots(n_lat, n_val, figsize=(0.85 * n_val + 0.6, 0.95 * n_lat + 0.6),
                             squeeze=False)
    for j in range(n_lat):
        for k in range(n_val):
            ax = axes[j, k]
            ax.imshow(_hwc(rows[j][k]))
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{codebook[j, k]:+.2f}", fontsize=6, pad=2)
        axes[j, 0].set_ylabel(f"latent {j}", fontsize=7)
    fig.suptitle(f"{title}\nrow: latent traversed; column: its codebook value (above tile)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def heatmap(matrix: np.ndarray, path: Path, title: str, xlabels: list[str], ylabel: str,
            colorbar: str, vmin: float = 0.0, vmax: float | None = None,
            xlabel: str = "") -> None:
    """One matrix, rows labelled 0..R-1 under `ylabel`, columns by `xlabels`."""
    plt = pyplot()
    rows, cols = matrix.shape
    fig, ax = plt.subplots(figsize=(max(5.0, 0.35 * cols + 3), max(3.5, 0.3 * rows + 1.5)))
    im = ax.imshow(matrix, cmap="viridis", vmin=vmin, vmax=vmax, aspect="auto")
    ax.set_xticks(range(cols))
    ax.set_xticklabels(xlabels, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(rows))
    ax.set(ylabel=ylabel, xlabel=xlabel, title=title)
    fig.colorbar(im, ax=ax, label=colorbar)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def importance(per_suite: dict[str, tuple[np.ndarray, list[str]]], path: Path,
               title: str) -> None:
    """DCI importance of each latent (rows) for each state variable (columns), a panel
    per suite; each column sums to 1."""
    plt = pyplot()
    n = len(per_suite)
    cols = max(len(names) for _, names in per_suite.values())
    lat = max(m.shape[0] for m, _ in per_suite.values())
    fig, axes = plt.subplots(1, n, figsize=(n * max(4.0, 0.3 * cols + 2.5),
                                            max(3.5, 0.3 * lat + 2)), squeeze=False)
    for ax, (suite, (matrix, names)) in zip(axes[0], per_suite.items()):
        share = matrix / np.maximum(matrix.sum(0, keepdims=True), 1e-12)
        im = ax.imshow(share, cmap="viridis", vmin=0, vmax=1, aspect="auto")
        ax.set_xticks(range(len(names)))
        ax.set_xticklabels(names, rotation=60, ha="right", fontsize=7)
        ax.set_yticks(range(matrix.shape[0]))
        ax.set(ylabel="latent", title=suite)
        fig.colorbar(im, ax=ax, label="share of the state variable's importance")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def association(displacement: dict[str, np.ndarray], agreement: dict[str, float],
                path: Path, title: str) -> None:
    """How far the associative step moves each continuous latent onto the codebook,
    |z - z_d|, per suite (left), and how often a shifted suite's frame is associated with
    the same codebook entry as the training-suite frame of the same state (right)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [2, 1]})
    ax = axes[0]
    top = max(float(np.percentile(d, 99.5)) for d in displacement.values()) or 1.0
    bins = np.linspace(0, top, 50)
    for suite, d in displacement.items():
        ax.hist(np.clip(d.ravel(), 0, top), bins=bins, histtype="step", density=True,
                label=f"{suite} (median {np.median(d):.3f})")
    ax.set(xlabel="|z - z_d| per latent (latent units)", ylabel="density (log scale)",
           yscale="log", title="distance moved by the association")
    ax.legend(fontsize=8)
    ax = axes[1]
    names = list(agreement)
    ax.bar(range(len(names)), [100 * agreement[n] for n in names], color="tab:green")
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, fontsize=8)
    ax.set(ylim=(0, 100), ylabel="latents on the same codebook entry (%)",
           title="same state, other visuals")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def trajectories(latents: np.ndarray, states: np.ndarray, names: list[str], path: Path,
                 title: str, action_repeat: int = 1) -> None:
    """One episode: every latent (left) and every state variable (right) over time, each
    standardised and drawn on its own line."""
    plt = pyplot()
    t = np.arange(len(latents)) * action_repeat
    height = max(4.0, 0.28 * max(latents.shape[1], states.shape[1]) + 1.5)
    fig, axes = plt.subplots(1, 2, figsize=(12, height), sharex=True)
    for ax, values, labels, what in ((axes[0], latents, [f"latent {j}" for j in
                                                         range(latents.shape[1])], "latents"),
                                     (axes[1], states, names, "state variables")):
        sd = values.std(0)
        z = (values - values.mean(0)) / np.where(sd > 1e-9, sd, 1.0)
        for i in range(values.shape[1]):
            ax.plot(t, 0.3 * np.clip(z[:, i], -1.6, 1.6) - i, lw=1)
        ax.set_yticks(-np.arange(values.shape[1]))
        ax.set_yticklabels(labels, fontsize=7)
        ax.set(xlabel="simulator step", title=f"{what} (each standardised)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
