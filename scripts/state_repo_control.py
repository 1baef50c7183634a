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
    MUJOCO_GL=egl .venv/bin/python scripts/state_repo_control.py --resume runs/state_repo_s1

SIGTERM stops it at the next episode's end with a checkpoint; --resume continues exactly.
The states do not make it cheap: an update took 3.9-4.8 s on a Zen 3 EPYC core of its own
(9-10 s on one shared with a training run), nearly all of it the imagination's and the
filter's matrix products. Each burst prints a line; evaluations print theirs.
"""

from __future__ import annotations

import argparse
import csv
import json
import signal
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from alda.agents.repo import RePo, RePoConfig
from alda.envs.rendering import import_suite
from alda.replay import SequenceBatch
from alda.run.checkpoint_files import load_checkpoint, save_checkpoint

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

    _ARRAYS = ("states", "actions", "rewards", "is_first", "has_next")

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

    def state_dict(self) -> dict:
        state = {k: torch.from_numpy(getattr(self, k)[:self.total].copy()) for k in self._ARRAYS}
        return {**state, "rng": json.dumps(self.rng.bit_generator.state)}

    def load_state_dict(self, d: dict) -> None:
        self.total = len(d["states"])
        for k in self._ARRAYS:
            getattr(self, k)[:self.total] = d[k].numpy()
        self.rng.bit_generator.state = json.loads(d["rng"])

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

    def random_state(self) -> str:
        """The generator that draws each episode's initial state, as JSON."""
        name, keys, pos, has_gauss, cached = self.env.task.random.get_state()
        return json.dumps([name, keys.tolist(), pos, has_gauss, cached])

    def load_random_state(self, saved: str) -> None:
        name, keys, pos, has_gauss, cached = json.loads(saved)
        self.env.task.random.set_state((name, np.array(keys, np.uint32), pos, has_gauss,
                                        cached))

    def reset(self) -> np.ndarray:
        return self._state(self.env.reset())

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        total = 0.0
        for _ in range(self.repeat):
            ts = self.env.step(action)
            total += ts.reward or 0.0
            if ts.last():
                break
        return self._state(ts), float(total), ts.last()


def evaluate(agent: StateRePo, env: Cartpole, episodes: int) -> list[float]:
    """Returns of the mean action (the filter runs over each episode, as in acting); the
    training episode's filter is kept across it."""
    returns, kept = [], agent.episode_state()
    for _ in range(episodes):
        state, done, ret = env.reset(), False, 0.0
        agent.reset()
        while not done:
            state, reward, done = env.step(agent.act(state, sample=False))
            ret += reward
        returns.append(ret)
    agent.load_episode_state(kept)
    return returns


class Control:
    """One control run in its directory: eval.csv (a row per evaluation, with the mean
    training return and update metrics since the last), config.json, and checkpoint.pt,
    written at an episode's end every `checkpoint_every` steps and when asked to stop, from
    which `resume` continues exactly (networks, optimisers, buffer and every generator)."""

    def __init__(self, args: argparse.Namespace, config: RePoConfig | None = None):
        self.args, self.out = args, Path(args.out)
        torch.manual_seed(args.seed)
        self.rng = np.random.default_rng(args.seed)
        self.config = config or RePoConfig(train_every=args.train_every,
                                           train_steps=args.train_steps)
        self.config.validate()
        self.agent = StateRePo((STATE_DIM,), ACTION_DIM, self.config)
        self.env = Cartpole(args.seed, args.action_repeat)
        self.eval_env = Cartpole(args.seed + 1000, args.action_repeat)
        episode = -(-1000 // args.action_repeat)  # agent steps in 1,000 simulator steps
        self.replay = StateSequences(args.steps + args.steps // episode + 2, args.seed)
        self.step, self.updates, self.minutes = 0, 0, 0.0
        self.rows: list[dict] = []
        self.window: list[dict] = []  # update metrics since the last evaluation
        self.returns: list[float] = []  # training episodes' returns since then

    # ------------------------------------------------------------ checkpoints
    def save(self) -> None:
        save_checkpoint(self.out / "checkpoint.pt", {
            "step": self.step, "config": vars(self.args), "updates": self.updates,
            "minutes": self.minutes, "rows": self.rows, "window": self.window,
            "returns": self.returns, "agent": self.agent.train_state(),
            "replay": self.replay.state_dict(), "rng": json.dumps(self.rng.bit_generator.state),
            "torch_rng": torch.get_rng_state(), "env_rng": self.env.random_state(),
            "eval_env_rng": self.eval_env.random_state()})

    def load(self) -> None:
        c = load_checkpoint(self.out / "checkpoint.pt")
        self.step, self.updates, self.minutes = c["step"], c["updates"], c["minutes"]
        self.rows, self.window, self.returns = c["rows"], c["window"], c["returns"]
        self.agent.load_train_state(c["agent"])
        self.replay.load_state_dict(c["replay"])
        self.rng.bit_generator.state = json.loads(c["rng"])
        torch.set_rng_state(c["torch_rng"])
        self.env.load_random_state(c["env_rng"])
        self.eval_env.load_random_state(c["eval_env_rng"])

    # --------------------------------------------------------------- the run
    def evaluate(self, minutes: float) -> None:
        a = self.args
        returns = evaluate(self.agent, self.eval_env, a.eval_episodes)
        window = self.window
        metrics = {k: float(np.mean([m[k] for m in window])) for k in window[0]} if window else {}
        self.rows.append({
            "step": self.step, "updates": self.updates, "return": float(np.mean(returns)),
            "return_std": float(np.std(returns)),
            "train_return": float(np.mean(self.returns)) if self.returns else float("nan"),
            "minutes": minutes, **metrics})
        self.window, self.returns = [], []
        with open(self.out / "eval.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(dict.fromkeys(
                k for row in self.rows for k in row)))
            writer.writeheader()
            writer.writerows(self.rows)

    def train(self, stop: Callable[[], bool] = lambda: False) -> list[dict]:
        """Run to `args.steps` (or, when `stop()` turns true, to the next episode's end,
        checkpointed). Returns the evaluation rows."""
        a, agent, replay = self.args, self.agent, self.replay
        t0, first, last_saved, base = time.time(), self.step, self.step, self.minutes
        # ETA from the pace since the random-action steps: they take no updates.
        pace_t0, pace_first = t0, first
        if self.step == 0:
            self.evaluate(0.0)
        episode_return, new_episode = 0.0, True
        while self.step < a.steps:
            if new_episode:  # a time limit (cartpole never terminates): the filter restarts
                state = self.env.reset()
                replay.add_first(state)
                agent.reset()
                episode_return, new_episode = 0.0, False
            if self.step < a.seed_steps:
                action = self.rng.uniform(-1.0, 1.0, ACTION_DIM).astype(np.float32)
            else:
                action = agent.act(state, sample=True)
                burst_start = time.time()
                metrics = agent.update(replay, self.step)  # at step t on transitions < t
                self.updates += agent.updates_at(self.step)
                if metrics:  # a burst: minutes long, so it shows (evaluations are far apart)
                    self.window.append(metrics)
                    print(f"step {self.step}/{a.steps} | burst to {self.updates} updates in "
                          f"{time.time() - burst_start:.0f} s | reward loss "
                          f"{metrics['reward_loss']:.4f} | kl {metrics['kl']:.1f} | entropy "
                          f"{metrics['entropy']:.2f} | imagined return "
                          f"{metrics['imagined_return']:.1f}", flush=True)
            state, reward, done = self.env.step(action)
            replay.add(action, reward, state)
            episode_return += reward
            self.step += 1
            minutes = base + (time.time() - t0) / 60
            if self.step == a.seed_steps:  # the pace: from the updates on (not on a resume past it)
                pace_t0, pace_first = time.time(), self.step
            if self.step % a.eval_every == 0 or self.step == a.steps:
                self.evaluate(minutes)
                rate = (self.step - pace_first) / max(time.time() - pace_t0, 1e-9)
                eta = f"{(a.steps - self.step) / rate / 60:.0f} min" if rate else "-"
                row = self.rows[-1]
                print(f"step {self.step}/{a.steps} | {self.updates} updates | eval return "
                      f"{row['return']:.1f} +- {row['return_std']:.1f} | training episodes "
                      f"{row['train_return']:.1f} | {rate:.2f} steps/s | {minutes:.1f} min | "
                      f"ETA {eta}", flush=True)
            if done:
                self.returns.append(episode_return)
                new_episode = True
            if done or self.step == a.steps:  # checkpoints at an episode's end, and the last
                stopping = stop()
                if stopping or self.step - last_saved >= a.checkpoint_every \
                        or self.step == a.steps:
                    self.minutes = minutes
                    self.save()
                    last_saved = self.step
                    if stopping and self.step < a.steps:
                        print(f"stopped at step {self.step}, checkpointed: resume with "
                              f"--resume {self.out}", flush=True)
                        break
        return self.rows


def start(args: argparse.Namespace, config: RePoConfig | None = None) -> Control:
    """A new control in the new directory `args.out` (never an earlier control's)."""
    Path(args.out).mkdir(parents=True)
    (Path(args.out) / "config.json").write_text(json.dumps(vars(args), indent=1))
    return Control(args, config)


def resume(out: str | Path, config: RePoConfig | None = None) -> Control:
    """The control in `out`, from its checkpoint."""
    args = argparse.Namespace(**json.loads((Path(out) / "config.json").read_text()))
    control = Control(args, config)
    control.load()
    return control


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", help="new directory for eval.csv, config.json, checkpoint.pt")
    p.add_argument("--resume", metavar="DIR", help="continue the control in DIR")
    p.add_argument("--steps", type=int, default=16000, help="agent steps")
    p.add_argument("--action-repeat", type=int, default=8)
    p.add_argument("--seed-steps", type=int, default=1000, help="random-action steps")
    p.add_argument("--train-every", type=int, default=500, help="agent steps between bursts")
    p.add_argument("--train-steps", type=int, default=100, help="updates per burst")
    p.add_argument("--eval-every", type=int, default=2000)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--checkpoint-every", type=int, default=500)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    if (args.out is None) == (args.resume is None):
        p.error("give --out DIR (a new control) or --resume DIR (an interrupted one)")
    if args.resume:
        if not (Path(args.resume) / "checkpoint.pt").is_file():
            p.error(f"{args.resume} holds no checkpoint.pt to resume from")
    elif Path(args.out).exists():
        p.error(f"{args.out} exists: give a new directory (an earlier control's results "
                "are never overwritten)")
    elif args.seed_steps < RePoConfig().sequence_length:
        p.error(f"--seed-steps must be at least the sequence length "
                f"({RePoConfig().sequence_length})")
    requested: list[int] = []
    signal.signal(signal.SIGTERM, lambda *_: requested.append(1))
    control = resume(args.resume) if args.resume else start(args)
    torch.set_num_threads(control.args.threads)
    control.train(stop=lambda: bool(requested))


if __name__ == "__main__":
    main()
