"""Looking inside the learned representation (paper, section 5 and appendix), with
numbers where the paper has pictures: reconstructions, codebook usage, latent traversals;
disentanglement metrics (MIG, DCI, SAP: alda/analysis/disentanglement.py) of the latents against
the simulator's state; the association at work under visual shifts (the same trajectory
replayed in each shifted suite); latent trajectories beside the state over an episode; a
probe of how much of the state (velocities included) can be read from what the critic
sees; and the critic itself: its Q-values against the returns the policy obtained, and Q
over a sweep of actions.

Works on any registered agent with an encoder: each part runs where the agent has what it
reads, and is skipped with a line saying so otherwise.
- latents: `frame_latents(obs) -> (N, k, L)` continuous latents of the frame stack
  (`alda.agents.base.FrameLatents`);
- association: `latent_model()`, an `AssociativeLatent` (codebook usage, traversals,
  association; `LatentModel`);
- decoder: `decode_latents(z)` (reconstructions, traversals; `DecodesLatents`);
- critic: the SAC core's representation (`observation_embedding`), `critic_projection`
  and `critic`.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from alda.agents import AGENTS
from alda.agents.base import (
    Agent,
    DecodesLatents,
    FrameLatents,
    LatentModel,
    lacks,
    reset_episode,
)
from alda.agents.sac import SAC
from alda.analysis import figures
from alda.analysis.disentanglement import METRICS, evaluate, physical_factors
from alda.errors import AldaError
from alda.latent import AssociativeLatent
from alda.report.curves import pyplot


def has_latents(agent: Agent) -> bool:
    return isinstance(agent, FrameLatents)


def has_association(agent: Agent) -> bool:
    return isinstance(agent, LatentModel) and isinstance(agent.latent_model(),
                                                         AssociativeLatent)


def has_decoder(agent: Agent) -> bool:
    return isinstance(agent, DecodesLatents)


def has_critic(agent: Agent) -> bool:
    """The critic diagnostics read SAC's clipped double-Q critic."""
    return isinstance(agent, SAC)


def _require_latents(agent: Agent) -> None:
    if not has_latents(agent):
        with_latents = sorted(n for n, c in AGENTS.items() if issubclass(c, FrameLatents))
        raise AldaError(f"alda analyze reads an agent's latents, and "
                        f"{lacks(agent, FrameLatents)} (alda.agents.base.FrameLatents); "
                        f"agents with one: {', '.join(with_latents)}")


@torch.no_grad()
def latents_of(agent: Agent, stacks: np.ndarray) -> dict[str, np.ndarray]:
    """The latents of uint8 stacks (N, 3k, H, W), one encoder pass:
    - `z`: the newest frame's continuous latents (N, L) and `z_stack` the whole stack's,
      oldest first (N, k*L);
    - `z_d`, `z_d_stack`: what the agent's latent model makes of them (associated,
      quantised, rectified...), where it has one;
    - `codes`: the codebook entry each latent is associated with, for an association."""
    s = torch.as_tensor(stacks, device=agent.device)
    z_stack = torch.cat([agent.frame_latents(chunk) for chunk in s.split(128)])
    z = z_stack[:, -1]
    out = {"z": z.cpu().numpy(), "z_stack": z_stack.flatten(1).cpu().numpy()}
    if isinstance(agent, LatentModel):
        model = agent.latent_model()
        out["z_d"] = model(z).cpu().numpy()
        out["z_d_stack"] = model(z_stack).flatten(1).cpu().numpy()
        if isinstance(model, AssociativeLatent):
            out["codes"] = model.weights(z).argmax(-1).cpu().numpy()
    return out


def _sources(env: Any, info: dict[str, Any]) -> tuple[list[str], np.ndarray]:
    """The named simulator state of the current step (PixelDMC.state_variables), or the
    flattened observation in `info` with generic names for another environment."""
    named = getattr(getattr(env, "unwrapped", env), "state_variables", None)
    if callable(named):
        return named()
    state = np.asarray(info["state"], np.float64)
    return [f"state_{i}" for i in range(len(state))], state


@torch.no_grad()
def collect(agent: Agent, env: Any, frames: int, seed: int = 0) -> dict[str, Any]:
    """Run the mean policy; keep each observation, its latents, the simulator's state
    (named sources, `state_variables`) and its physics state (to replay the same
    trajectory under other visuals, `replay`)."""
    obs, info = env.reset(seed=seed)
    reset_episode(agent)
    stacks, states, physics, actions, rewards, episodes, ends, tails = ([] for _ in range(8))
    episode = 0
    names: list[str] = []
    while len(stacks) < frames:
        stacks.append(obs)
        names, state = _sources(env, info)
        states.append(state)
        physics.append(info.get("physics_state", np.zeros(0)))
        action = agent.act(obs, sample=False)
        obs, reward, term, trunc, info = env.step(action)
        actions.append(action)
        rewards.append(reward)
        episodes.append(episode)
        ends.append("terminated" if term else "truncated" if trunc else "")
        if term or trunc:
            tails.append(obs)  # the state after a time-limit end: its value bootstraps
            obs, info = env.reset()
            reset_episode(agent)
            episode += 1
    if not (term or trunc):
        tails.append(obs)  # the data ends mid-episode
    data: dict[str, Any] = {
        "images": np.stack(stacks)[:, -3:], "stacks": np.stack(stacks),
        "states": np.stack(states), "state_names": names, "physics": np.stack(physics),
        "actions": np.stack(actions).astype(np.float32),
        "rewards": np.asarray(rewards, np.float64),
        "episodes": np.asarray(episodes), "ends": np.asarray(ends),
        # (episodes, 3k, H, W): the observation after each episode's last step
        "tail_stacks": np.stack(tails)}
    if has_latents(agent):
        data.update(latents_of(agent, data["stacks"]))
    return data


def replay(env: Any, data: dict[str, Any], seed: int = 0) -> tuple[np.ndarray, float]:
    """The observations of `data`'s trajectory seen in another suite's environment.

    A suite changes only what the camera sees, and each environment draws its task's
    randomness apart from its scene's (PixelDMC._seed_all), so the same seed and the same
    actions give the same physics: each frame shows the state of the frame it pairs
    with. Returns the stacks (N, 3k, H, W) and the largest physics-state difference from
    `data`'s (0 when the pairing holds)."""
    obs, info = env.reset(seed=seed)
    stacks, gap = [], 0.0
    n = len(data["stacks"])
    for t in range(n):
        stacks.append(obs)
        ref = data["physics"][t]
        if len(ref):
            gap = max(gap, float(np.abs(np.asarray(info["physics_state"]) - ref).max()))
        if t == n - 1:
            break
        obs, _, term, trunc, info = env.step(data["actions"][t])
        if term or trunc:
            obs, info = env.reset()
    return np.stack(stacks), gap


def held_out_predictions(features: np.ndarray, states: np.ndarray, ridge: float = 1e-3,
                         groups: np.ndarray | None = None, train_fraction: float = 0.8
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The linear probe's held-out predictions of each state variable from `features`:
    (N, S) predictions and the (N,) mask of the samples that were predicted.

    With `groups` (each sample's episode) of at least two values: leave one episode out,
    each episode predicted by a ridge regression fitted on the others (every sample is
    predicted). Without them: fitted on the first `train_fraction` of the (time-ordered)
    samples, the rest predicted."""
    x = np.asarray(features, np.float64)
    y = np.asarray(states, np.float64)
    n = len(x)
    if groups is not None and len(np.unique(groups)) >= 2:
        g = np.asarray(groups)
        folds = [g == e for e in np.unique(g)]
    else:
        cut = int(n * train_fraction)
        if cut < 2 or n - cut < 2:
            raise ValueError(f"state_probe needs more samples than {n}")
        folds = [np.arange(n) >= cut]
    predicted = np.full_like(y, np.nan)
    for test in folds:
        predicted[test] = _ridge_fit(x[~test], y[~test], ridge)(x[test])
    return predicted, np.any(folds, axis=0)


def state_probe(features: np.ndarray, states: np.ndarray, ridge: float = 1e-3,
                groups: np.ndarray | None = None, train_fraction: float = 0.8) -> np.ndarray:
    """Held-out R^2 of a ridge regression from `features` (N, D) to each state variable.

    With `groups` (each sample's episode) of at least two values: leave one episode out.
    Each episode is predicted by a probe fitted on the others, and R^2 is taken over all
    these held-out predictions against the variance of all the states. Whole episodes are
    held out, so neighbouring frames do not leak; every episode is scored, so one unusual
    episode (one where the pole fell) is one of several, not the whole test set. It can
    still decide the score: its states lie outside what the others show, so its
    predictions are extrapolations, and it holds much of the variance (`error_shares`
    tells). Without groups: fitted on the first `train_fraction` of the (time-ordered)
    samples and scored on the rest. A linear probe: a state variable the critic's MLP
    could read only through a complicated function scores low."""
    return _held_out_r2(*held_out_predictions(features, states, ridge, groups,
                                              train_fraction), states)


def _held_out_r2(predicted: np.ndarray, scored: np.ndarray, states: np.ndarray) -> np.ndarray:
    y = np.asarray(states, np.float64)
    residual = ((predicted[scored] - y[scored]) ** 2).sum(0)
    total = ((y[scored] - y[scored].mean(0)) ** 2).sum(0)
    # A state that does not vary has no variance to explain: R^2 is undefined (NaN).
    constant = total <= 1e-12 * np.maximum(1.0, (y[scored] ** 2).sum(0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(constant, np.nan, 1.0 - residual / np.where(constant, 1.0, total))


def error_shares(predicted: np.ndarray, states: np.ndarray, groups: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Each group's share of the probe's held-out squared error, per state variable:
    the groups (G,) and their shares (G, S), each column summing to 1 over the predicted
    samples (NaN where the probe made no error at all). One episode with most of the error
    is what a low R^2 rests on."""
    y = np.asarray(states, np.float64)
    err = (np.asarray(predicted, np.float64) - y) ** 2
    err[np.isnan(err)] = 0.0  # samples the probe did not predict (a time split's fit)
    g = np.asarray(groups)
    names = np.unique(g)
    per = np.stack([err[g == e].sum(0) for e in names])
    total = per.sum(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return names, np.where(total > 0, per / np.where(total > 0, total, 1.0), np.nan)


def _ridge_fit(x: np.ndarray, y: np.ndarray,
               ridge: float) -> Callable[[np.ndarray], np.ndarray]:
    """Ridge regression on standardised features with an unshrunk intercept; returns the
    predictor. A feature (almost) constant where the probe is fitted is left out: it holds
    nothing to learn, and standardised by its near-zero spread it would turn any other
    value of it in the held-out frames (an associated latent that moves to another codebook
    entry only there) into an enormous prediction."""
    mu, sd = x.mean(0), x.std(0)
    live = sd > 1e-3 * max(float(sd.max()), 1e-12)
    mu, sd = mu[live], sd[live]

    def design(v: np.ndarray) -> np.ndarray:
        return np.concatenate([(v[:, live] - mu) / sd, np.ones((len(v), 1))], axis=1)

    fitted = design(x)
    reg = ridge * np.eye(fitted.shape[1])
    reg[-1, -1] = 0.0  # the intercept is not shrunk
    w = np.linalg.solve(fitted.T @ fitted + reg, fitted.T @ y)
    return lambda new: design(new) @ w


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
    return torch.cat([agent.critic_projection(agent.representation.observation_embedding(chunk))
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
    """The newest frames (N, 3, H, W) uint8 that (N, L) latents decode to."""
    z = torch.as_tensor(z_d, device=agent.device, dtype=torch.float32)
    return agent.decode_latents(z).cpu().numpy()


def analyze(agent: Agent, env: Any, out: str | Path, frames: int = 500, seed: int = 0,
            quiet: bool = False, shifted: dict[str, Any] | None = None,
            step: int | None = None) -> dict[str, Any]:
    """Write into `out` what applies to `agent`, collected with its mean policy in `env`
    and, for the metrics and the association, on the same trajectory replayed in each of
    the `shifted` suites' environments (name -> environment):

    - reconstructions.png, traversals.png (decoder); codebook_usage.png/.csv
      (association);
    - disentanglement.csv (MIG, DCI, SAP per suite and latent kind), importance.csv and
      importance.png (DCI latent-to-state importance), state_correlation.png/.csv,
      state_probe.csv and state_probe_episodes.csv, latent_trajectories.png;
    - association.csv/.png: how far the association moves the encoder's output, and how
      often the same state maps to the same codebook entries under other visuals;
    - q_values.png/.csv (critic).

    Returns summary numbers, the files written ("files") and the parts skipped with the
    reason ("skipped"). An agent without an encoder is an AldaError."""
    _require_latents(agent)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    suite = getattr(getattr(env, "unwrapped", env), "suite", "train")
    at = f"{agent.name}, checkpoint step {step}" if step is not None else agent.name
    data = collect(agent, env, frames, seed)
    names = data["state_names"]
    summary: dict[str, Any] = {"frames": len(data["images"]), "suite": suite}
    files: list[str] = []
    skipped: dict[str, str] = {}

    def skip(part: str, why: str) -> None:
        skipped[part] = why
        if not quiet:
            print(f"alda analyze: skipped {part}: {why}")

    # The latents the decoder and the critic read: after the agent's latent model where it
    # has one (associated, quantised...), else the encoder's output.
    read = "z_d" if "z_d" in data else "z"
    views = _suite_views(agent, data, suite, shifted or {}, seed, summary)
    if has_decoder(agent):
        files += _reconstructions(agent, data, read, f"{suite}, {at}", out, summary)
    else:
        skip("reconstructions", lacks(agent, DecodesLatents))
    if has_association(agent):
        files += _association_parts(agent, data, views, suite, at, out, summary)
    else:
        skip("codebook usage, traversals and association",
             f"{agent.name} has no associative latent")
    files += _state_correlation(data, read, f"{suite}, {at}", out, summary)
    summary["episode_returns"] = [
        round(float(data["rewards"][data["episodes"] == e].sum()), 1)
        for e in range(int(data["episodes"].max()) + 1)]
    files += _state_probe_part(data, out, summary)
    why_not = _why_no_metrics(data)
    if why_not:
        skip("disentanglement metrics", why_not)
    else:
        files += _disentanglement_parts(views, data["states"], names, data["episodes"], read,
                                        at, out, summary, seed)
    files += _trajectories(env, data, read, f"{suite}, {at}", out)
    summary["mean_abs_action"] = np.abs(data["actions"]).mean(0).round(3).tolist()
    if has_critic(agent):
        files += _critic_figures(agent, data, out, summary, f"{suite}, {at}")
    else:
        skip("critic diagnostics", f"{agent.name} has no SAC critic")
    summary["files"], summary["skipped"] = files, skipped
    return summary


def _suite_views(agent: Agent, data: dict[str, Any], suite: str, shifted: dict[str, Any],
                 seed: int, summary: dict[str, Any]) -> dict[str, dict[str, np.ndarray]]:
    """Suite -> the latents of `data`'s trajectory seen there: `suite`'s own, and each
    shifted suite's from the same trajectory replayed in its environment (with its
    images); adds the largest physics-state gap of the replays to `summary`."""
    views = {suite: {k: data[k] for k in ("z", "z_d", "codes") if k in data}}
    gaps = {}
    for name, shifted_env in shifted.items():
        stacks, gaps[name] = replay(shifted_env, data, seed)
        views[name] = latents_of(agent, stacks)
        views[name]["images"] = stacks[:, -3:]
    if gaps:
        # 0 when each shifted frame shows exactly the state of the frame it pairs with.
        summary["replay_max_physics_difference"] = max(gaps.values())
    return views


def _reconstructions(agent: Agent, data: dict[str, Any], read: str, title: str, out: Path,
                     summary: dict[str, Any]) -> list[str]:
    """reconstructions.png (8 frames beside what their latents decode to) and the PSNR of
    every frame's reconstruction (`psnr_db`)."""
    idx = np.linspace(0, len(data["images"]) - 1, 8).astype(int)
    decoded = decode(agent, data[read])  # once: the figure shows 8 of them
    figures.reconstructions(data["images"][idx], decoded[idx],
                            f"reconstructions: {title}", out / "reconstructions.png")
    mse = ((decoded.astype(np.float64) - data["images"]) / 255.0) ** 2
    summary["psnr_db"] = float(np.mean(-10 * np.log10(mse.reshape(len(mse), -1).mean(1)
                                                      + 1e-10)))
    return ["reconstructions.png"]


def _state_correlation(data: dict[str, Any], read: str, title: str, out: Path,
                       summary: dict[str, Any]) -> list[str]:
    """state_correlation.csv/.png: the Pearson correlation of each latent with each state
    variable; adds each latent's largest |correlation| and the encoder's output range."""
    names, s = data["state_names"], data["states"]
    zc, sc = data[read] - data[read].mean(0), s - s.mean(0)
    denom = np.outer(np.sqrt((zc**2).sum(0)), np.sqrt((sc**2).sum(0))) + 1e-12
    corr = (zc.T @ sc) / denom
    with open(out / "state_correlation.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["latent", *names])
        for j, row in enumerate(corr):
            w.writerow([j, *[f"{v:.4f}" for v in row]])
    figures.heatmap(np.abs(corr), out / "state_correlation.png",
                    f"|correlation| of latent and state: {title}", names, "latent",
                    "|Pearson correlation|", vmax=1.0)
    summary["max_abs_state_correlation_per_latent"] = np.abs(corr).max(1).round(3).tolist()
    summary["encoder_output_range"] = [float(data["z"].min()), float(data["z"].max())]
    return ["state_correlation.png", "state_correlation.csv"]


def _state_probe_part(data: dict[str, Any], out: Path, summary: dict[str, Any]) -> list[str]:
    """state_probe.csv: how much of the state a linear probe reads from what the critic
    sees, the (associated) latents of the whole stack, against the continuous ones before
    association (what the association keeps); state_probe_episodes.csv: each analysis
    episode's share of the probe's held-out error (beside its return, the summary's
    `episode_returns`), to tell a low R^2 that one unusual episode decides (a pole that
    fell only there) from one spread over all of them."""
    episodes = data["episodes"]
    kinds = [k for k in ("z_d_stack", "z_stack") if k in data]
    probe, shares = {}, {}
    for k in kinds:
        predicted, scored = held_out_predictions(data[k], data["states"], groups=episodes)
        probe[k] = _held_out_r2(predicted, scored, data["states"])
        shares[k] = error_shares(predicted, data["states"], episodes)
    with open(out / "state_probe.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["features", *data["state_names"]])
        for k, r2 in probe.items():
            w.writerow([k, *["n/a" if np.isnan(v) else f"{v:.4f}" for v in r2]])
    with open(out / "state_probe_episodes.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["features", "episode", "return", "frames",
                    *[f"{n} error share" for n in data["state_names"]]])
        for k, (names, share) in shares.items():
            for e, row in zip(names, share, strict=True):
                w.writerow([k, int(e), f"{summary['episode_returns'][int(e)]:.1f}",
                            int((episodes == e).sum()),
                            *["n/a" if np.isnan(v) else f"{v:.4f}" for v in row]])

    def shown(r2: np.ndarray) -> list[float | None]:  # undefined (constant state): null
        return [None if np.isnan(v) else round(float(v), 3) for v in r2]

    if "z_d_stack" in probe:
        summary["state_probe_r2_associated_stack"] = shown(probe["z_d_stack"])
    summary["state_probe_r2_continuous_stack"] = shown(probe["z_stack"])
    return ["state_probe.csv", "state_probe_episodes.csv"]


def _trajectories(env: Any, data: dict[str, Any], read: str, title: str,
                  out: Path) -> list[str]:
    """latent_trajectories.png: the latents beside the state over the first episode."""
    first = data["episodes"] == 0
    repeat = int(getattr(getattr(env, "unwrapped", env), "action_repeat", 1))
    figures.trajectories(data[read][first], data["states"][first], data["state_names"],
                         out / "latent_trajectories.png",
                         f"first episode, {first.sum()} agent steps: {title}", repeat)
    return ["latent_trajectories.png"]


MIN_METRIC_FRAMES = 50  # below this the held-out fifth of DCI has too few samples


def _why_no_metrics(data: dict[str, Any]) -> str:
    """Why the disentanglement metrics cannot be scored on `data` ("" when they can)."""
    frames = len(data["states"])
    if frames < MIN_METRIC_FRAMES:
        return (f"they need at least {MIN_METRIC_FRAMES} frames (got {frames}; alda analyze "
                "--frames)")
    if len(np.unique(data["episodes"])) < 2:
        return (f"DCI fits on some episodes and scores on others, and the {frames} frames "
                "are one episode; give alda analyze --frames more than one episode's agent "
                "steps")
    return ""


def _disentanglement_parts(views: dict[str, dict[str, np.ndarray]], states: np.ndarray,
                           names: list[str], episodes: np.ndarray, read: str, at: str,
                           out: Path, summary: dict[str, Any], seed: int) -> list[str]:
    """MIG, DCI and SAP of each suite's latents against the physical factors of the
    frames they show (one per degree of freedom, alda.analysis.disentanglement.physical_factors),
    for the encoder's output and, where there is one, the latent model's."""
    factor_names, factors = physical_factors(names, states, episodes)
    kinds = [("encoder_output", "z")] + ([("latent_model", "z_d")] if read == "z_d" else [])
    rows, per_suite = [], {}
    for suite, view in views.items():
        for kind, key in kinds:
            scores = evaluate(view[key], factors, episodes, factor_names, seed=seed)
            rows.append({"suite": suite, "latents": kind, **scores.row(),
                         "frames": scores.frames, "episodes": scores.episodes,
                         "dropped": " ".join(scores.dropped)})
            if key == read:
                per_suite[suite] = (scores.importance, scores.sources)
    with open(out / "disentanglement.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["suite", "latents", *METRICS, "frames", "episodes",
                                          "dropped"])
        w.writeheader()
        for r in rows:
            w.writerow({k: f"{v:.4f}" if isinstance(v, float) else v for k, v in r.items()})
    with open(out / "importance.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["suite", "latent", "state_variable", "importance"])
        for suite, (matrix, scored) in per_suite.items():
            for j in range(matrix.shape[0]):
                for i, name in enumerate(scored):
                    w.writerow([suite, j, name, f"{matrix[j, i]:.5f}"])
    figures.importance(per_suite, out / "importance.png",
                       f"DCI importance of each latent for each state variable ({at}); "
                       "the trajectory of the first panel, seen in each suite")
    summary["disentanglement"] = {f"{r['suite']}/{r['latents']}": {
        **{m: round(r[m], 3) for m in METRICS}, "frames": r["frames"],
        "episodes": r["episodes"]} for r in rows}
    summary["disentanglement_factors"] = list(factor_names)
    return ["disentanglement.csv", "importance.csv", "importance.png"]


def _association_parts(agent: Agent, data: dict[str, Any], views: dict[str, dict], suite: str,
                       at: str, out: Path, summary: dict[str, Any]) -> list[str]:
    """Codebook usage, traversals and the association at work in each suite."""
    files = []
    codebook = agent.latent_model().codebook.detach().float().cpu().numpy()
    n_lat, n_val = codebook.shape
    # Codebook usage: how often each memory wins, per latent.
    usage = np.stack([np.bincount(data["codes"][:, j], minlength=n_val)
                      for j in range(n_lat)]) / len(data["codes"])
    with open(out / "codebook_usage.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["latent"] + [f"value_{k}" for k in range(n_val)])
        for j in range(n_lat):
            w.writerow([j] + [f"{u:.4f}" for u in usage[j]])
    figures.heatmap(usage, out / "codebook_usage.png", f"codebook usage: {suite}, {at}",
                    [str(k) for k in range(n_val)], "latent", "fraction of frames",
                    xlabel="codebook entry (sorted by value)")
    files += ["codebook_usage.png", "codebook_usage.csv"]
    summary["active_latents"] = int((usage.max(1) < 0.99).sum())  # codes that vary
    summary["codes_used_per_latent"] = (usage > 0.01).sum(1).tolist()
    if has_decoder(agent):
        # Traversals: each row moves one latent through its codebook, the others fixed.
        base = data["z_d"][len(data["z_d"]) // 2]
        rows = []
        for j in range(n_lat):
            zs = np.repeat(base[None], n_val, 0)
            zs[:, j] = codebook[j]
            rows.append(decode(agent, zs))
        figures.traversals(rows, codebook, f"latent traversals: {suite}, {at}",
                           out / "traversals.png")
        files.append("traversals.png")

    # The association at work: the distance it moves each encoder output (onto the
    # codebook), and whether a state maps to the same entries under other visuals.
    with open(out / "association.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["suite", "mean_displacement", "median_displacement",
                    "p95_displacement", "mean_distance_to_nearest_entry",
                    "same_entry_as_" + suite])
        displacement, agreement = {}, {}
        for name, view in views.items():
            d = np.abs(view["z"] - view["z_d"])
            nearest = np.abs(view["z"][:, :, None] - codebook[None]).min(-1)
            same = float((view["codes"] == data["codes"]).mean())
            displacement[name] = d
            if name != suite:
                agreement[name] = same
            w.writerow([name, f"{d.mean():.4f}", f"{np.median(d):.4f}",
                        f"{np.percentile(d, 95):.4f}", f"{nearest.mean():.4f}",
                        f"{same:.4f}"])
            summary.setdefault("association", {})[name] = {
                "mean_displacement": round(float(d.mean()), 4),
                "same_entry_as_" + suite: round(same, 4)}
    figures.association(displacement, agreement, out / "association.png",
                        f"the association at work: {at}")
    return files + ["association.csv", "association.png"]


def _critic_figures(agent: Agent, data: dict[str, np.ndarray], out: Path,
                    summary: dict[str, Any], title: str) -> list[str]:
    """The critic: its values against the returns that followed, and over an action
    sweep (q_values.csv/png); adds its numbers to `summary`."""
    plt = pyplot()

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
    ax.set(xlabel="agent step", ylabel="value (discounted reward)",
           title="critic against returns")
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
    fig.suptitle(f"critic: {title}", fontsize=9)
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
