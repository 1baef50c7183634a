"""Control experiment: the SAC core of every agent here on cartpole-balance from true states.

The same SAC core (alda/agents/sac.py: actor, critic, per-head projections, initialisation,
soft TD target, optimisers, temperature, taus and update schedule) as SAC+ALDA, with the
pixel path (encoder, association, history encoder) replaced by one Linear layer over the
5 state numbers, trained by the critic as the history encoder is. Batch 128, action repeat
4, 1000 random seed steps, one update per step. It tells whether a slow pixel run is slow
because of SAC's value propagation (then this is slow too) or because of what the critic
can read from the latents.

    MUJOCO_GL=egl .venv/bin/python scripts/state_sac_control.py --steps 8000
"""

from __future__ import annotations

import argparse
import copy
import time
from dataclasses import dataclass

import numpy as np
import torch

# scripts/ is on sys.path when this runs as a script: the state environment is the RePo
# control's (the 5 state numbers, each action repeated).
from state_repo_control import Cartpole

from alda.agents.sac import SAC, SACConfig


@dataclass
class StateBatch:
    obs: torch.Tensor
    next_obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    not_done: torch.Tensor

    def to(self, device: torch.device) -> StateBatch:
        return self


class StateSAC(SAC):
    """SAC over a Linear embedding of the true state."""

    name = "state_sac"
    config_class = SACConfig

    def __init__(self, state_dim: int, action_dim: int, config: SACConfig):
        super().__init__((state_dim,), action_dim, config)
        self.encoder = torch.nn.Linear(state_dim, config.embedding_size)
        self.build_sac(init=(self.encoder,), critic_trains=self.encoder.parameters())
        self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)

    def embed(self, batch: StateBatch, role: str) -> torch.Tensor:
        if role == "target":
            return self.encoder_target(batch.next_obs)
        return self.encoder(batch.next_obs if role == "next" else batch.obs)

    def embed_observation(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encoder(obs)

    def representation_targets(self) -> list[tuple[torch.nn.Module, torch.nn.Module]]:
        return [(self.encoder, self.encoder_target)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=8000)
    p.add_argument("--action-repeat", type=int, default=4)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    env = Cartpole(args.seed, args.action_repeat)
    state_dim, action_dim = 5, 1
    agent = StateSAC(state_dim, action_dim, SACConfig())

    def evaluate(episodes: int = 5) -> float:
        returns = []
        for _ in range(episodes):
            o, done, ret = env.reset(), False, 0.0
            while not done:
                o, r, done = env.step(agent.act(o, sample=False))
                ret += r
            returns.append(ret)
        return float(np.mean(returns))

    n = args.steps
    obs = np.zeros((n, state_dim), np.float32)
    next_obs = np.zeros_like(obs)
    actions = np.zeros((n, action_dim), np.float32)
    rewards = np.zeros((n, 1), np.float32)
    o, t0, size, q = env.reset(), time.time(), 0, float("nan")
    for s in range(n):
        a = rng.uniform(-1, 1, action_dim).astype(np.float32) if s < 1000 else agent.act(o, True)
        o2, r, done = env.step(a)
        obs[size], actions[size], rewards[size], next_obs[size] = o, a, r, o2
        size += 1
        o = o2
        if done:  # time limit: not terminal, the TD target bootstraps through it
            o = env.reset()
        if s >= 1000:
            idx = rng.integers(0, size, args.batch_size)
            b_obs, b_act, b_rew, b_next = (torch.as_tensor(x[idx])
                                           for x in (obs, actions, rewards, next_obs))
            metrics = agent.update_batch(StateBatch(b_obs, b_next, b_act, b_rew,
                                                    torch.ones_like(b_rew)), s)
            q = metrics["q1"]
        if (s + 1) % 1000 == 0:
            print(f"step {s + 1}: eval return {evaluate():.0f} (5 episodes, mean action), "
                  f"mean Q {q:.1f}, alpha {float(agent.alpha.detach()):.3f}, "
                  f"{time.time() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
