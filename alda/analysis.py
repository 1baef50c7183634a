"""Looking inside the learned representation (paper, section 5 and appendix):
reconstructions, codebook usage per latent, latent traversals, the correlation of each
latent with the simulator's proprioceptive state, and a probe of how much of that state
(velocities included) can be read from what the critic sees: the associated latents of
the whole frame stack."""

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
    stacks, states = [], []
    while len(stacks) < frames:
        stacks.append(obs)
        states.append(info["state"])
        obs, _, term, trunc, info = env.step(agent.act(obs, sample=False))
        if term or trunc:
            obs, info = env.reset()
    # One encoder pass over the stacks; the newest frame's latents are the last row.
    s = torch.as_tensor(np.stack(stacks), device=agent.device)
    z_stack = torch.cat([agent.encode_stack(chunk, compiled=False) for chunk in s.split(128)])
    z = z_stack[:, -1]
    z_d = agent.latent(z)
    return {"images": s[:, -3:].cpu().numpy(), "z": z.cpu().numpy(), "z_d": z_d.cpu().numpy(),
            "codes": agent.latent.weights(z).argmax(-1).cpu().numpy(),
            "states": np.stack(states),
            # (N, k*L): the stack's continuous latents and their association, oldest first
            "z_stack": z_stack.flatten(1).cpu().numpy(),
            "z_d_stack": agent.latent(z_stack).flatten(1).cpu().numpy()}


def state_probe(features: np.ndarray, states: np.ndarray, ridge: float = 1e-3,
                train_fraction: float = 0.8) -> np.ndarray:
    """Held-out R^2 of a ridge regression from `features` (N, D) to each state variable.

    Fitted on the first `train_fraction` of the (time-ordered) samples and scored on the
    rest, so neighbouring frames do not leak between the two. A linear probe: a state
    variable the critic's MLP could read only through a complicated function scores low."""
    n = len(features)
    cut = int(n * train_fraction)
    if cut < 2 or n - cut < 2:
        raise ValueError(f"state_probe needs more samples than {n}")
    x = np.asarray(features, np.float64)
    y = np.asarray(states, np.float64)
    mu, sd = x[:cut].mean(0), x[:cut].std(0) + 1e-8
    x = np.concatenate([(x - mu) / sd, np.ones((n, 1))], axis=1)
    reg = ridge * np.eye(x.shape[1])
    reg[-1, -1] = 0.0  # the intercept is not shrunk
    w = np.linalg.solve(x[:cut].T @ x[:cut] + reg, x[:cut].T @ y[:cut])
    residual = ((x[cut:] @ w - y[cut:]) ** 2).sum(0)
    total = ((y[cut:] - y[cut:].mean(0)) ** 2).sum(0) + 1e-12
    return 1.0 - residual / total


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
    """Write reconstructions.png, traversals.png, codebook_usage.png/.csv,
    state_correlation.png/.csv and state_probe.csv into `out`; return summary numbers."""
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

    # What the critic sees: the associated latents of the whole stack, against the
    # continuous ones before association (what the association keeps).
    probe = {name: state_probe(data[name], s) for name in ("z_d_stack", "z_stack")}
    with open(out / "state_probe.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["features"] + [f"state_{i}" for i in range(s.shape[1])])
        for name, r2 in probe.items():
            w.writerow([name] + [f"{v:.4f}" for v in r2])

    active = int((usage.max(1) < 0.99).sum())  # latents whose code varies at all
    return {"frames": len(z), "psnr_db": psnr, "active_latents": active,
            "codes_used_per_latent": (usage > 0.01).sum(1).tolist(),
            "max_abs_state_correlation_per_latent": np.abs(corr).max(1).round(3).tolist(),
            "encoder_output_range": [float(data["z"].min()), float(data["z"].max())],
            "state_probe_r2_associated_stack": probe["z_d_stack"].round(3).tolist(),
            "state_probe_r2_continuous_stack": probe["z_stack"].round(3).tolist()}
