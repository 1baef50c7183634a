"""Looking inside the learned representation (paper, section 5 and appendix):
reconstructions, codebook usage per latent, latent traversals, the correlation of each
latent with the simulator's proprioceptive state, a probe of how much of that state
(velocities included) can be read from what the critic sees: the associated latents of
the whole frame stack, and the critic itself: its Q-values against the returns the
policy actually obtained, and Q over a sweep of actions (does it tell actions apart?).

Works on any registered agent: each part runs where the agent has what it reads, and is
skipped with a line saying so otherwise.
- latents: `encode_stack(obs) -> (N, k, L)` continuous latents of the frame stack;
- association: `latent`, an `AssociativeLatent` (codebook usage, traversals);
- decoder: `decoder(z) -> logits` (reconstructions, traversals);
- critic: the SAC core's `embed_observation`, `critic_projection` and `critic`.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np
import torch

from alda.agents.base import Agent
from alda.latent import AssociativeLatent


def has_latents(agent: Agent) -> bool:
    return callable(getattr(agent, "encode_stack", None))


def has_association(agent: Agent) -> bool:
    return isinstance(getattr(agent, "latent", None), AssociativeLatent)


def has_decoder(agent: Agent) -> bool:
    return isinstance(getattr(agent, "decoder", None), torch.nn.Module)


def has_critic(agent: Agent) -> bool:
    return all(hasattr(agent, a) for a in ("embed_observation", "critic_projection", "critic"))


@torch.no_grad()
def collect(agent: Agent, env: Any, frames: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Run the mean policy; keep each newest frame, its continuous and associated
    latents, and the proprioceptive state from `info`."""
    obs, info = env.reset(seed=seed)
    stacks, states, actions, rewards, episodes, ends, tails = [], [], [], [], [], [], []
    episode = 0
    while len(stacks) < frames:
        stacks.append(obs)
        states.append(info["state"])
        action = agent.act(obs, sample=False)
        obs, reward, term, trunc, info = env.step(action)
        actions.append(action)
        rewards.append(reward)
        episodes.append(episode)
        ends.append("terminated" if term else "truncated" if trunc else "")
        if term or trunc:
            tails.append(obs)  # the state after a time-limit end: its value bootstraps
            obs, info = env.reset()
            episode += 1
    if not (term or trunc):
        tails.append(obs)  # the data ends mid-episode
    s = torch.as_tensor(np.stack(stacks), device=agent.device)
    data = {"images": s[:, -3:].cpu().numpy(), "stacks": np.stack(stacks),
            "states": np.stack(states),
            "actions": np.stack(actions).astype(np.float32),
            "rewards": np.asarray(rewards, np.float64),
            "episodes": np.asarray(episodes), "ends": np.asarray(ends),
            # (episodes, 3k, H, W): the observation after each episode's last step
            "tail_stacks": np.stack(tails)}
    if has_latents(agent):
        # One encoder pass over the stacks; the newest frame's latents are the last row.
        z_stack = torch.cat([agent.encode_stack(chunk, compiled=False)
                             for chunk in s.split(128)])
        z = z_stack[:, -1]
        data["z"] = z.cpu().numpy()
        # (N, k*L): the stack's continuous latents (and their association), oldest first
        data["z_stack"] = z_stack.flatten(1).cpu().numpy()
        if isinstance(getattr(agent, "latent", None), torch.nn.Module):
            # What the latent model makes of them (associated, quantised, rectified...)
            data["z_d"] = agent.latent(z).cpu().numpy()
            data["z_d_stack"] = agent.latent(z_stack).flatten(1).cpu().numpy()
        if has_association(agent):
            data["codes"] = agent.latent.weights(z).argmax(-1).cpu().numpy()
    return data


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


def discounted_returns(rewards: np.ndarray, episodes: np.ndarray, ends: np.ndarray,
                       discount: float, tail_values: np.ndarray) -> np.ndarray:
    """G_t = sum_i discount^(i-t) r_i to the end of t's episode in the data, plus
    discount^(T-t) * tail value where the episode did not terminate (a time-limit end or
    the data's end bootstraps, as the TD target does). `tail_values[e]` is episode e's."""
    g = np.zeros(len(rewards))
    for t in range(len(rewards) - 1, -1, -1):
        last = t == len(rewards) - 1 or episodes[t + 1] != episodes[t]
        if last:
            nxt = 0.0 if ends[t] == "terminated" else tail_values[episodes[t]]
        else:
            nxt = g[t + 1]
        g[t] = rewards[t] + discount * nxt
    return g


@torch.no_grad()
def embeddings(agent: Agent, stacks: np.ndarray) -> torch.Tensor:
    """The critic head's input for uint8 stacks, (N, E), encoded once."""
    x = torch.as_tensor(stacks, device=agent.device)
    return torch.cat([agent.critic_projection(agent.embed_observation(chunk))
                      for chunk in x.split(128)])


@torch.no_grad()
def q_values(agent: Agent, e: torch.Tensor, actions: torch.Tensor) -> np.ndarray:
    """min(Q1, Q2) of the critic for (N, E) projected embeddings and (N, A) actions."""
    q1, q2 = agent.critic(e, actions)
    return torch.min(q1, q2).squeeze(-1).cpu().numpy()


@torch.no_grad()
def critic_diagnostics(agent: Agent, data: dict[str, np.ndarray], grid: int = 21
                       ) -> dict[str, np.ndarray]:
    """What the critic says along the collected trajectory.

    - `q`: Q(s_t, a_t) of the actions taken (the mean policy's); `returns`: the
      discounted return that followed (bootstrapped at a time-limit end with the
      critic's own value of the last state, so a calibrated critic matches it).
    - `sweep`: Q(s_t, a) with action dimension `dim` swept over `grid` values in
      [-1, 1] and the others at the policy's action, (A, N, grid)."""
    e = embeddings(agent, data["stacks"])
    actions = torch.as_tensor(data["actions"], device=agent.device)
    q = q_values(agent, e, actions)
    # Each episode's tail value: Q of the state after its last step, at the policy's action
    # (a terminated episode has none; discounted_returns ignores it then).
    tail_actions = torch.as_tensor(agent.act(data["tail_stacks"], sample=False),
                                   device=agent.device)
    tails = q_values(agent, embeddings(agent, data["tail_stacks"]), tail_actions)
    returns = discounted_returns(data["rewards"], data["episodes"], data["ends"],
                                 agent.config.discount, tails)
    values = torch.linspace(-1, 1, grid, device=agent.device)
    sweep = np.zeros((actions.shape[1], len(actions), grid))
    for dim in range(actions.shape[1]):
        for j, v in enumerate(values):
            a = actions.clone()
            a[:, dim] = v
            sweep[dim, :, j] = q_values(agent, e, a)
    return {"q": q, "returns": returns, "sweep": sweep, "grid": values.cpu().numpy()}


@torch.no_grad()
def decode(agent: Agent, z_d: np.ndarray) -> np.ndarray:
    logits = agent.decoder(torch.as_tensor(z_d, device=agent.device, dtype=torch.float32))
    logits = logits[:, -3:]  # a decoder of whole stacks (alda_framestack): the newest frame
    return (torch.sigmoid(logits) * 255).round().byte().cpu().numpy()


def _grid(rows: list[np.ndarray]) -> np.ndarray:
    """rows of (N, 3, H, W) uint8 -> one (H*R, W*N, 3) image."""
    return np.concatenate([np.concatenate(list(r.transpose(0, 2, 3, 1)), axis=1)
                           for r in rows], axis=0)


def analyze(agent: Agent, env: Any, out: str | Path, frames: int = 500,
            seed: int = 0, quiet: bool = False) -> dict[str, Any]:
    """Write into `out` what applies to `agent`: reconstructions.png, traversals.png,
    codebook_usage.png/.csv, state_correlation.png/.csv, state_probe.csv and
    q_values.png/.csv. Returns summary numbers, the files written ("files") and the parts
    skipped with the reason ("skipped")."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = collect(agent, env, frames, seed)
    summary: dict[str, Any] = {"frames": len(data["images"])}
    files: list[str] = []
    skipped: dict[str, str] = {}

    def skip(part: str, why: str) -> None:
        skipped[part] = why
        if not quiet:
            print(f"alda analyze: skipped {part}: {why}")

    latents = has_latents(agent)
    # The latents the decoder and the critic read: associated where there is an
    # association, else the continuous ones.
    z_read = data.get("z_d", data.get("z"))

    if latents and has_decoder(agent):
        # Reconstructions: originals over their decodings.
        idx = np.linspace(0, len(data["images"]) - 1, 8).astype(int)
        recon = decode(agent, z_read[idx])
        plt.imsave(out / "reconstructions.png", _grid([data["images"][idx], recon]))
        files.append("reconstructions.png")
        mse = ((decode(agent, z_read).astype(np.float64) - data["images"]) / 255.0) ** 2
        summary["psnr_db"] = float(np.mean(-10 * np.log10(mse.reshape(len(mse), -1).mean(1)
                                                          + 1e-10)))
    else:
        skip("reconstructions", f"{agent.name} has no decoder" if latents
             else f"{agent.name} has no latents (encode_stack)")

    if has_association(agent):
        n_lat, n_val = agent.latent.codebook.shape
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
        files += ["codebook_usage.png", "codebook_usage.csv"]
        summary["active_latents"] = int((usage.max(1) < 0.99).sum())  # codes that vary
        summary["codes_used_per_latent"] = (usage > 0.01).sum(1).tolist()
        if has_decoder(agent):
            # Traversals: each row moves one latent through its codebook, others fixed.
            base = data["z_d"][len(data["z_d"]) // 2]
            codebook = agent.latent.codebook.detach().cpu().numpy()
            rows = []
            for j in range(n_lat):
                zs = np.repeat(base[None], n_val, 0)
                zs[:, j] = codebook[j]
                rows.append(decode(agent, zs))
            plt.imsave(out / "traversals.png", _grid(rows))
            files.append("traversals.png")
    else:
        skip("codebook usage and traversals", f"{agent.name} has no associative latent")

    s = data["states"]
    if latents:
        # Correlation of each latent with each proprioceptive state variable.
        zc, sc = z_read - z_read.mean(0), s - s.mean(0)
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
        files += ["state_correlation.png", "state_correlation.csv"]
        summary["max_abs_state_correlation_per_latent"] = np.abs(corr).max(1).round(3).tolist()
        summary["encoder_output_range"] = [float(data["z"].min()), float(data["z"].max())]

        # What the critic sees: the (associated) latents of the whole stack, against the
        # continuous ones before association (what the association keeps).
        names = [n for n in ("z_d_stack", "z_stack") if n in data]
        probe = {name: state_probe(data[name], s) for name in names}
        with open(out / "state_probe.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["features"] + [f"state_{i}" for i in range(s.shape[1])])
            for name, r2 in probe.items():
                w.writerow([name] + [f"{v:.4f}" for v in r2])
        files.append("state_probe.csv")
        if "z_d_stack" in probe:
            summary["state_probe_r2_associated_stack"] = probe["z_d_stack"].round(3).tolist()
        summary["state_probe_r2_continuous_stack"] = probe["z_stack"].round(3).tolist()
    else:
        skip("state correlation and probe", f"{agent.name} has no latents (encode_stack)")

    summary["episode_returns"] = [
        round(float(data["rewards"][data["episodes"] == e].sum()), 1)
        for e in range(int(data["episodes"].max()) + 1)]
    summary["mean_abs_action"] = np.abs(data["actions"]).mean(0).round(3).tolist()
    if has_critic(agent):
        files += _critic_figures(agent, data, out, summary)
    else:
        skip("critic diagnostics", f"{agent.name} has no SAC critic")
    summary["files"], summary["skipped"] = files, skipped
    return summary


def _critic_figures(agent: Agent, data: dict[str, np.ndarray], out: Path,
                    summary: dict[str, Any]) -> list[str]:
    """The critic: its values against the returns that followed, and over an action
    sweep (q_values.csv/png); adds its numbers to `summary`."""
    import matplotlib.pyplot as plt

    critic = critic_diagnostics(agent, data)
    q, ret, sweep, grid = critic["q"], critic["returns"], critic["sweep"], critic["grid"]
    n_act = data["actions"].shape[1]
    with open(out / "q_values.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "episode", *[f"action_{i}" for i in range(n_act)], "reward", "q",
                    "discounted_return", *[f"argmax_q_action_{i}" for i in range(n_act)],
                    *[f"q_spread_{i}" for i in range(n_act)]])
        for t in range(len(q)):
            w.writerow([t, int(data["episodes"][t]),
                        *[f"{a:.4f}" for a in data["actions"][t]],
                        f"{data['rewards'][t]:.4f}", f"{q[t]:.4f}", f"{ret[t]:.4f}",
                        *[f"{grid[sweep[d, t].argmax()]:.2f}" for d in range(n_act)],
                        *[f"{np.ptp(sweep[d, t]):.4f}" for d in range(n_act)]])
    fig, axes = plt.subplots(1, 1 + n_act, figsize=(5 * (1 + n_act), 4), squeeze=False)
    ax = axes[0, 0]
    ax.plot(q, label="Q(s, a) of the action taken")
    ax.plot(ret, label="discounted return that followed")
    ax.set(xlabel="agent step", ylabel="value", title="critic against returns")
    ax.legend(fontsize=8)
    for d in range(n_act):
        ax = axes[0, 1 + d]
        # Per state, Q relative to its best action: where the critic puts its preference.
        rel = sweep[d] - sweep[d].max(1, keepdims=True)
        im = ax.imshow(rel.T, aspect="auto", origin="lower", cmap="viridis",
                       extent=(0, len(q), -1, 1))
        ax.plot(np.arange(len(q)) + 0.5, data["actions"][:, d], "r.", ms=2,
                label="policy's action")
        ax.set(xlabel="agent step", ylabel=f"action {d}",
               title=f"Q(s, a) - max_a Q, action {d} swept")
        ax.legend(fontsize=8, loc="upper right")
        fig.colorbar(im, ax=ax)
    fig.tight_layout()
    fig.savefig(out / "q_values.png", dpi=100)
    plt.close(fig)
    summary.update({
        "mean_q": round(float(q.mean()), 3), "mean_return": round(float(ret.mean()), 3),
        "q_return_correlation": round(float(np.corrcoef(q, ret)[0, 1]), 3)
        if q.std() > 0 and ret.std() > 0 else float("nan"),
        # How much Q varies over the action sweep, per state (mean over states).
        "q_spread_over_actions": [round(float(np.ptp(sweep[d], axis=1).mean()), 4)
                                  for d in range(n_act)]})
    return ["q_values.png", "q_values.csv"]
