"""Looking inside the learned representation (paper, section 5 and appendix):
reconstructions, codebook usage per latent, latent traversals, and the correlation of
each latent with the simulator's proprioceptive state."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np
import torch

from alda.agents.sac_alda import SACALDA


@torch.no_grad()
def collect(agent: SACALDA, env: Any, frames: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Run the mean policy; keep each newest frame, its continuous and associated
    latents, and the proprioceptive state from `info`."""
    obs, info = env.reset(seed=seed)
    images, states = [], []
    while len(images) < frames:
        images.append(obs[-3:])
        states.append(info["state"])
        obs, _, term, trunc, info = env.step(agent.act(obs, sample=False))
        if term or trunc:
            obs, info = env.reset()
    x = torch.as_tensor(np.stack(images), device=agent.device)
    z = torch.cat([agent._encode(agent.encoder, chunk) for chunk in x.split(256)])
    z_d = agent.latent(z)
    return {"images": np.stack(images), "z": z.cpu().numpy(), "z_d": z_d.cpu().numpy(),
            "codes": agent.latent.weights(z).argmax(-1).cpu().numpy(),
            "states": np.stack(states)}


@torch.no_grad()
def decode(agent: SACALDA, z_d: np.ndarray) -> np.ndarray:
    logits = agent.decoder(torch.as_tensor(z_d, device=agent.device, dtype=torch.float32))
    return (torch.sigmoid(logits) * 255).round().byte().cpu().numpy()


def _grid(rows: list[np.ndarray]) -> np.ndarray:
    """rows of (N, 3, H, W) uint8 -> one (H*R, W*N, 3) image."""
    return np.concatenate([np.concatenate(list(r.transpose(0, 2, 3, 1)), axis=1)
                           for r in rows], axis=0)


def analyze(agent: SACALDA, env: Any, out: str | Path, frames: int = 500,
            seed: int = 0) -> dict[str, Any]:
    """Write reconstructions.png, traversals.png, codebook_usage.png/.csv and
    state_correlation.png/.csv into `out`; return summary numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = collect(agent, env, frames, seed)
    n_lat, n_val = agent.latent.codebook.shape

    # Reconstructions: originals over their decodings.
    idx = np.linspace(0, len(data["images"]) - 1, 8).astype(int)
    recon = decode(agent, data["z_d"][idx])
    plt.imsave(out / "reconstructions.png", _grid([data["images"][idx], recon]))
    mse = ((decode(agent, data["z_d"]).astype(np.float64) - data["images"]) / 255.0) ** 2
    psnr = float(np.mean(-10 * np.log10(mse.reshape(len(mse), -1).mean(1) + 1e-10)))

    # Codebook usage: how often each memory wins, per latent.
    usage = np.stack([np.bincount(data["codes"][:, j], minlength=n_val)
                      for j in range(n_lat)]) / len(data["codes"])
    with open(out / "codebook_usage.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["latent"] + [f"value_{k}" for k in range(n_val)])
        for j in range(n_lat):
            w.writerow([j] + [f"{u:.4f}" for u in usage[j]])
    fig, ax = plt.subplots(figsize=(6, 5))
    im = ax.imshow(usage, cmap="viridis", vmin=0)
    ax.set(xlabel="codebook value index", ylabel="latent", title="codebook usage")
    fig.colorbar(im)
    fig.savefig(out / "codebook_usage.png", dpi=100)
    plt.close(fig)

    # Traversals: each row moves one latent through its codebook, others held fixed.
    base = data["z_d"][idx[len(idx) // 2]]
    codebook = agent.latent.codebook.detach().cpu().numpy()
    rows = []
    for j in range(n_lat):
        zs = np.repeat(base[None], n_val, 0)
        zs[:, j] = codebook[j]
        rows.append(decode(agent, zs))
    plt.imsave(out / "traversals.png", _grid(rows))

    # Correlation of each associated latent with each proprioceptive state variable.
    z, s = data["z_d"], data["states"]
    zc, sc = z - z.mean(0), s - s.mean(0)
    denom = np.outer(np.sqrt((zc**2).sum(0)), np.sqrt((sc**2).sum(0))) + 1e-12
    corr = (zc.T @ sc) / denom
    np.savetxt(out / "state_correlation.csv", corr, delimiter=",", fmt="%.4f")
    fig, ax = plt.subplots(figsize=(8, 5))
    im = ax.imshow(np.abs(corr), cmap="magma", vmin=0, vmax=1, aspect="auto")
    ax.set(xlabel="proprioceptive state variable", ylabel="latent",
           title="|correlation| latent vs state")
    fig.colorbar(im)
    fig.savefig(out / "state_correlation.png", dpi=100)
    plt.close(fig)

    active = int((usage.max(1) < 0.99).sum())  # latents whose code varies at all
    return {"frames": len(z), "psnr_db": psnr, "active_latents": active,
            "codes_used_per_latent": (usage > 0.01).sum(1).tolist(),
            "max_abs_state_correlation_per_latent": np.abs(corr).max(1).round(3).tolist(),
            "encoder_output_range": [float(data["z"].min()), float(data["z"].max())]}
