"""Control experiment: RePo on cartpole-balance from true states instead of pixels.

RePo as the comparison runs it (alda/agents/repo.py: RSSM, KL constraint and its
multiplier, reward model, actor and value trained on imagined rollouts, optimisers and
learning rates from `RePoConfig`), with the frame encoder replaced by the release's own
encoder for state observations (zchuning/repo, algorithms/repo/models/encoder.py,
`SymbolicEncoder`: three Linear layers to the 1024-wide embedding, ReLU between) over
cartpole's 5 state numbers. The schedule is the pixel comparison's by default: action
repeat 8, 1,000 random-action steps, a burst of 100 updates every 500 agent steps from
step 1,000, 16,000 agent steps, the mean action evaluated every 2,000 steps over 10
episodes.

It tells whether a RePo pixel run that stays low is held back by its pixels (then this
learns) or by its learning at this budget of updates (then this stays low too).
`--train-every 125` gives the release's updates per simulator step instead (100 every
1,000: the release repeats each action twice and trains every 500 agent steps).

    MUJOCO_GL=egl .venv/bin/python scripts/state_repo_control.py --out runs/state_repo_s1
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from alda.agents.repo import RePo, RePoConfig
from alda.envs.rendering import import_suite
from alda.replay import SequenceBatch

STATE_DIM, ACTION_DIM = 5, 1  # cartpole: cart position, pole cos and sin; two velocities


class SymbolicEncoder(nn.Module):
    """The release's encoder for state observations."""

    def __init__(self, state_dim: int, dim: int = 1024):
        super().__init__()
        self.dim = dim
        self.fc1, self.fc2, self.fc3 = (nn.Linear(state_dim, dim), nn.Linear(dim, dim),
                                        nn.Linear(dim, dim))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.fc3(F.relu(self.fc2(F.relu(self.fc1(state)))))


class StateRePo(RePo):
    """RePo whose observations are state vectors (N, state_dim)."""

    name = "state_repo"

    def make_encoder(self, obs_shape: tuple[int, ...]) -> nn.Module:
        return SymbolicEncoder(obs_shape[-1])

    def embed(self, obs: torch.Tensor, compiled: bool = True) -> torch.Tensor:
        return self.encoder(obs.float())


class StateSequences:
    """The stream of states as the pixel replay stores frames: one row per step, with its
    action and the reward that followed, `is_first` at reset steps and `has_next` where a
    transition starts; stretches drawn uniformly may run on into the next episode, as
    `ReplayBuffer.sample_sequences` draws them (RePo's filter restarts at reset steps)."""

    def __init__(self, capacity: int, seed: int):
        self.states = np.zeros((capacity, STATE_DIM), np.float32)
        self.actions = np.zeros((capacity, ACTION_DIM), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.is_first = np.zeros(capacity, bool)
        self.has_next = np.zeros(capacity, bool)
        self.total, self.rng = 0, np.random.default_rng(seed)

    def add_first(self, state: np.ndarray) -> None:
        self._write(state, first=True)

    def add(self, action: np.ndarray, reward: float, next_state: np.ndarray) -> None:
        prev = self.total - 1
        self.actions[prev], self.rewards[prev], self.has_next[prev] = action, reward, True
        self._write(next_state, first=False)

    def _write(self, state: np.ndarray, first: bool) -> None:
        if self.total == len(self.states):
            raise RuntimeError(f"the control's buffer holds {len(self.states)} steps")
        self.states[self.total], self.is_first[self.total] = state, first
        self.has_next[self.total] = False
        self.total += 1

    def sample_sequences(self, batch_size: int, length: int) -> SequenceBatch:
        start = self.rng.integers(0, self.total - length + 1, size=batch_size)
        pos = start[:, None] + np.arange(length)[None, :]
        has_next = self.has_next[pos] & (pos + 1 < self.total)
        return SequenceBatch(
            frames=torch.from_numpy(self.states[pos]),
            action=torch.from_numpy(self.actions[pos]),
            reward=torch.from_numpy(self.rewards[pos]),
            not_done=torch.ones(batch_size, length),  # cartpole never terminates
            is_first=torch.from_numpy(self.is_first[pos]),
            has_next=torch.from_numpy(has_next))


class Cartpole:
    """cartpole-balance from its state, each action repeated `repeat` times."""

    def __init__(self, seed: int, repeat: int):
        self.env = import_suite().load("cartpole", "balance", task_kwargs={"random": seed})
        self.repeat = repeat

    @staticmethod
    def _state(ts) -> np.ndarray:
        return np.concatenate([np.ravel(v) for v in ts.observation.values()]).astype(np.float32)

    def reset(self) -> np.ndarray:
        return self._state(self.env.reset())

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        total = 0.0
        for _ in range(self.repeat):
            ts = self.env.step(action)
            total += ts.reward or 0.0
            if ts.last():
                break
        return self._state(ts), total, ts.last()


def evaluate(agent: StateRePo, env: Cartpole, episodes: int) -> list[float]:
    """Returns of the mean action (the filter runs over each episode, as in acting)."""
    returns = []
    for _ in range(episodes):
        state, done, ret = env.reset(), False, 0.0
        agent.reset()
        while not done:
            state, reward, done = env.step(agent.act(state, sample=False))
            ret += reward
        returns.append(ret)
    return returns


def run(args: argparse.Namespace, config: RePoConfig | None = None) -> list[dict]:
    """The control: eval.csv (one row per evaluation, with the mean of the update
    metrics since the last one) and config.json in the new directory `args.out`.
    `config` replaces the agent's (the release's values with the schedule's options)."""
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    config = config or RePoConfig(train_every=args.train_every, train_steps=args.train_steps)
    config.validate()
    agent = StateRePo((STATE_DIM,), ACTION_DIM, config)
    env, eval_env = Cartpole(args.seed, args.action_repeat), Cartpole(args.seed + 1000,
                                                                      args.action_repeat)
    episode = -(-1000 // args.action_repeat)  # agent steps in cartpole's 1,000 simulator steps
    replay = StateSequences(args.steps + args.steps // episode + 2, args.seed)  # + reset rows
    out = Path(args.out)
    out.mkdir(parents=True)  # never into an earlier control's directory
    (out / "config.json").write_text(json.dumps(vars(args), indent=1))
    rows: list[dict] = []
    t0, updates, window = time.time(), 0, []

    def log_eval(step: int) -> None:
        returns = evaluate(agent, eval_env, args.eval_episodes)
        metrics = {k: float(np.mean([m[k] for m in window])) for k in window[0]} if window else {}
        rows.append({"step": step, "updates": updates, "return": float(np.mean(returns)),
                     "return_std": float(np.std(returns)), "minutes": (time.time() - t0) / 60,
                     **metrics})
        window.clear()
        with open(out / "eval.csv", "w", newline="") as f:
            fields = list(dict.fromkeys(k for row in rows for k in row))
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
        eta = (time.time() - t0) / max(step, 1) * (args.steps - step) / 60
        print(f"step {step}/{args.steps} | {updates} updates | eval return "
              f"{rows[-1]['return']:.1f} +- {rows[-1]['return_std']:.1f} | "
              f"{rows[-1]['minutes']:.1f} min | ETA {eta:.0f} min", flush=True)

    state = env.reset()
    replay.add_first(state)
    agent.reset()
    log_eval(0)
    for step in range(args.steps):
        if step < args.seed_steps:
            action = rng.uniform(-1.0, 1.0, ACTION_DIM).astype(np.float32)
        else:
            action = agent.act(state, sample=True)
            metrics = agent.update(replay, step)  # at step t on transitions 0..t-1
            if metrics:
                updates += config.train_steps
                window.append(metrics)
        state, reward, done = env.step(action)
        replay.add(action, reward, state)
        if done:  # a time limit: a new episode, its filter from zeros
            state = env.reset()
            replay.add_first(state)
            agent.reset()
        if (step + 1) % args.eval_every == 0:
            log_eval(step + 1)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="new directory for eval.csv and config.json")
    p.add_argument("--steps", type=int, default=16000, help="agent steps")
    p.add_argument("--action-repeat", type=int, default=8)
    p.add_argument("--seed-steps", type=int, default=1000, help="random-action steps")
    p.add_argument("--train-every", type=int, default=500, help="agent steps between bursts")
    p.add_argument("--train-steps", type=int, default=100, help="updates per burst")
    p.add_argument("--eval-every", type=int, default=2000)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    if Path(args.out).exists():
        p.error(f"{args.out} exists: give a new directory (an earlier control's results "
                "are never overwritten)")
    if args.seed_steps < RePoConfig().sequence_length:
        p.error(f"--seed-steps must be at least the sequence length "
                f"({RePoConfig().sequence_length})")
    torch.set_num_threads(args.threads)
    run(args)


if __name__ == "__main__":
    main()
