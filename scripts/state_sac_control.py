"""Control experiment: the agent's SAC half on cartpole-balance from true states.

Same actor, critic, per-head projections, initialisation, soft TD target, optimisers,
learning rates, temperature, taus and update schedule as SAC+ALDA (alda/agents/sac_alda.py),
with the pixel path (encoder, association, history encoder) replaced by one Linear layer
over the 5 state numbers, trained by the critic like the history encoder is. Batch 128,
action repeat 4, 1000 random seed steps, one update per step. It tells whether a slow
pixel run is slow because of SAC's value propagation (then this is slow too) or because
of what the critic can read from the latents.

    MUJOCO_GL=egl .venv/bin/python scripts/state_sac_control.py --steps 8000
"""

from __future__ import annotations

import argparse
import copy
import math
import time

import numpy as np
import torch
from dm_control import suite
from torch.nn import functional as F

from alda.agents.base import frozen, soft_update
from alda.agents.sac_alda import ALDAConfig, soft_td_target
from alda.networks import Actor, Critic, Projection, weight_init


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=8000)
    p.add_argument("--action-repeat", type=int, default=4)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    c = ALDAConfig()
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    env = suite.load("cartpole", "balance", task_kwargs={"random": args.seed})
    state_dim, action_dim, e = 5, 1, c.embedding_size

    encoder = torch.nn.Linear(state_dim, e)
    actor_projection, critic_projection = Projection(e), Projection(e)
    actor = Actor(e, action_dim, c.hidden_dim, c.log_std_min, c.log_std_max)
    critic = Critic(e, action_dim, c.hidden_dim)
    for m in (encoder, actor_projection, critic_projection, actor, critic):
        m.apply(weight_init)
    encoder_t, critic_projection_t, critic_t = (copy.deepcopy(m) for m in
                                                (encoder, critic_projection, critic))
    log_alpha = torch.nn.Parameter(torch.tensor(math.log(c.init_temperature)))
    critic_opt = torch.optim.Adam([*critic.parameters(), *critic_projection.parameters(),
                                   *encoder.parameters()], lr=c.critic_lr)
    actor_opt = torch.optim.Adam([*actor.parameters(), *actor_projection.parameters()],
                                 lr=c.actor_lr)
    alpha_opt = torch.optim.Adam([log_alpha], lr=c.alpha_lr, betas=(c.alpha_beta1, 0.999))

    def observe(ts) -> np.ndarray:
        return np.concatenate([np.ravel(v) for v in ts.observation.values()]).astype(np.float32)

    def step_env(a: np.ndarray):
        total = 0.0
        for _ in range(args.action_repeat):
            ts = env.step(a)
            total += ts.reward or 0.0
            if ts.last():
                break
        return ts, total

    def act(o: np.ndarray, sample: bool) -> np.ndarray:
        with torch.no_grad():
            mu, pi, _, _ = actor(actor_projection(encoder(torch.as_tensor(o)[None])), sample)
        return (pi if sample else mu)[0].numpy()

    def evaluate(episodes: int = 5) -> float:
        returns = []
        for _ in range(episodes):
            ts = env.reset()
            o, ret = observe(ts), 0.0
            while not ts.last():
                ts, r = step_env(act(o, sample=False))
                o, ret = observe(ts), ret + r
            returns.append(ret)
        return float(np.mean(returns))

    n = args.steps
    obs = np.zeros((n, state_dim), np.float32)
    next_obs = np.zeros_like(obs)
    actions = np.zeros((n, action_dim), np.float32)
    rewards = np.zeros((n, 1), np.float32)
    ts = env.reset()
    o, t0, size, q = observe(ts), time.time(), 0, float("nan")
    for s in range(n):
        a = rng.uniform(-1, 1, action_dim).astype(np.float32) if s < 1000 else act(o, True)
        ts, r = step_env(a)
        o2 = observe(ts)
        obs[size], actions[size], rewards[size], next_obs[size] = o, a, r, o2
        size += 1
        o = o2
        if ts.last():  # time limit: not terminal, the TD target bootstraps through it
            o = observe(env.reset())
        if s >= 1000:
            idx = rng.integers(0, size, args.batch_size)
            b_obs, b_act, b_rew, b_next = (torch.as_tensor(x[idx])
                                           for x in (obs, actions, rewards, next_obs))
            with torch.no_grad():
                _, next_pi, next_log_pi, _ = actor(actor_projection(encoder(b_next)))
                tq1, tq2 = critic_t(critic_projection_t(encoder_t(b_next)), next_pi)
                y = soft_td_target(b_rew, torch.ones_like(b_rew), c.discount, tq1, tq2,
                                   log_alpha.exp(), next_log_pi)
            q1, q2 = critic(critic_projection(encoder(b_obs)), b_act)
            loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
            critic_opt.zero_grad()
            loss.backward()
            critic_opt.step()
            q = float(q1.mean())
            if s % c.actor_update_freq == 0:
                h = encoder(b_obs).detach()
                _, pi, log_pi, _ = actor(actor_projection(h))
                with frozen(critic, critic_projection):
                    aq1, aq2 = critic(critic_projection(h), pi)
                actor_loss = (log_alpha.exp().detach() * log_pi - torch.min(aq1, aq2)).mean()
                actor_opt.zero_grad()
                actor_loss.backward()
                actor_opt.step()
                alpha_loss = (log_alpha.exp() * (-log_pi + action_dim).detach()).mean()
                alpha_opt.zero_grad()
                alpha_loss.backward()
                alpha_opt.step()
            if s % c.target_update_freq == 0:
                soft_update(critic, critic_t, c.critic_tau)
                soft_update(encoder, encoder_t, c.encoder_tau)
                soft_update(critic_projection, critic_projection_t, c.encoder_tau)
        if (s + 1) % 1000 == 0:
            print(f"step {s + 1}: eval return {evaluate():.0f} (5 episodes, mean action), "
                  f"mean Q {q:.1f}, alpha {float(log_alpha.exp()):.3f}, "
                  f"{time.time() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
