"""Replay buffer that stores every rendered frame once and rebuilds frame stacks at
sample time.

A frame stack of k frames repeats each frame in k consecutive observations, and the
next observation repeats k-1 of them again; storing stacks for obs and next obs keeps
each frame 2k times. Here frame i of the stream is stored once with its step index in the
episode; the stack for frame i is frames [i-k+1 .. i] clipped at the episode's first
frame (the environment repeats the first frame at reset). Transition i goes from frame i
to frame i+1 with action[i], reward[i], not_done[i].

Memory per transition at 64x64 RGB: 12,288 bytes of frame plus action, reward, flags
and the step index (see `bytes_per_transition`).

`StateReplay` is the same stream for a state run (env.observation=state): a state vector
per step in place of a frame.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch


def on_device(sample: Any, device: torch.device | str) -> Any:
    """The same replay sample (a dataclass of tensors) with every field on `device`."""
    return type(sample)(**{f.name: getattr(sample, f.name).to(device, non_blocking=True)
                           for f in fields(sample)})


@dataclass
class Batch:
    """A replay sample. Frames stay uint8 until the agent scales them.

    obs: (B, 3k, H, W) uint8 stack, newest frame last.
    next_frame: (B, 3, H, W) uint8, the frame the action led to; the next observation
        is `obs` shifted by one frame with `next_frame` appended (see `next_obs`).
    action: (B, A) float32; reward: (B, 1) float32.
    not_done: (B, 1) float32, 0 only at true terminations: a time-limit end still
        bootstraps.
    """

    obs: torch.Tensor
    next_frame: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    not_done: torch.Tensor

    @property
    def next_obs(self) -> torch.Tensor:
        return torch.cat([self.obs[:, 3:], self.next_frame], dim=1)

    def to(self, device: torch.device | str) -> Batch:
        return on_device(self, device)


@dataclass
class SequenceBatch:
    """Contiguous stretches of the stream for sequence models (a recurrent filter).

    frames: (B, L, 3, H, W) uint8, one frame per step (the filter is the memory).
    action: (B, L, A) float32, the action taken at each frame; reward: (B, L) float32, the
        reward that followed it; not_done: (B, L) float32 as in `Batch`.
    is_first: (B, L) bool, the frame is an episode's reset frame: a stretch may run on
        into the next episode, and the model must reset its state there.
    has_next: (B, L) bool, the frame has a transition (false at an episode's last frame
        and at the buffer's newest one): the action and reward there mean nothing.
    """

    frames: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    not_done: torch.Tensor
    is_first: torch.Tensor
    has_next: torch.Tensor

    def to(self, device: torch.device | str) -> SequenceBatch:
        return on_device(self, device)


class ReplayBuffer:
    frame_dtype: type = np.uint8  # what one stored step is (a state replay's: float32)

    def __init__(self, capacity: int, frame_shape: tuple[int, ...], action_dim: int,
                 frame_stack: int = 3, seed: int = 0):
        if capacity < frame_stack + 1:
            raise ValueError(f"capacity must be at least frame_stack + 1, got {capacity}")
        self.capacity = int(capacity)
        self.frame_shape = tuple(frame_shape)
        self.action_dim = int(action_dim)
        self.frame_stack = int(frame_stack)
        self.frames = np.zeros((capacity, *frame_shape), dtype=self.frame_dtype)
        self.actions = np.zeros((capacity, action_dim), dtype=np.float32)
        self.rewards = np.zeros((capacity,), dtype=np.float32)
        self.not_done = np.zeros((capacity,), dtype=np.float32)
        # Step of the frame within its episode (0 at reset): bounds the stack.
        self.episode_step = np.zeros((capacity,), dtype=np.int32)
        # Whether a transition starts at this frame (false for an episode's last frame).
        self.has_next = np.zeros((capacity,), dtype=np.bool_)
        self.total = 0  # frames ever written; slot = position % capacity
        self.rng = np.random.default_rng(seed)

    # ------------------------------------------------------------------ writing
    def _write_frame(self, frame: np.ndarray, step: int) -> None:
        slot = self.total % self.capacity
        self.frames[slot] = frame
        self.episode_step[slot] = step
        self.has_next[slot] = False
        self.total += 1

    def newest_frame(self, obs: np.ndarray) -> np.ndarray:
        """What of an observation is stored: its newest frame (the stack is rebuilt)."""
        return obs[-3:]

    def add_first(self, obs: np.ndarray) -> None:
        """Start an episode with its reset observation (its newest frame is stored)."""
        self._write_frame(self.newest_frame(obs), 0)

    def add(self, action: np.ndarray, reward: float, next_obs: np.ndarray,
            terminated: bool) -> None:
        """Record the transition from the last stored frame; `terminated` is a true end
        (a time-limit truncation is not, so the TD target bootstraps through it)."""
        if self.total == 0:
            raise RuntimeError("call add_first(obs) at the start of each episode")
        prev = (self.total - 1) % self.capacity
        self.actions[prev] = action
        self.rewards[prev] = reward
        self.not_done[prev] = 0.0 if terminated else 1.0
        self.has_next[prev] = True
        self._write_frame(self.newest_frame(next_obs), int(self.episode_step[prev]) + 1)

    # ----------------------------------------------------------------- reading
    def __len__(self) -> int:
        """Number of transitions that can be sampled."""
        return int(self.has_next[: min(self.total, self.capacity)].sum())

    def _valid(self, pos: np.ndarray) -> np.ndarray:
        """Positions whose transition and whole stack are still in the buffer."""
        oldest = self.total - min(self.total, self.capacity)
        slot = pos % self.capacity
        back = np.minimum(self.episode_step[slot], self.frame_stack - 1)
        return self.has_next[slot] & (pos + 1 < self.total) & (pos - back >= oldest)

    def sample_positions(self, batch_size: int) -> np.ndarray:
        oldest = self.total - min(self.total, self.capacity)
        if len(self) == 0:
            raise RuntimeError("replay buffer is empty")
        out = np.empty(0, dtype=np.int64)
        while out.size < batch_size:
            pos = self.rng.integers(oldest, self.total, size=2 * batch_size)
            out = np.concatenate([out, pos[self._valid(pos)]])
        return out[:batch_size]

    def stacks(self, pos: np.ndarray) -> np.ndarray:
        """(N, 3k, H, W) uint8 frame stacks ending at positions `pos`."""
        k = self.frame_stack
        step = self.episode_step[pos % self.capacity]
        offsets = np.arange(k - 1, -1, -1)  # oldest first
        src = pos[:, None] - np.minimum(offsets[None, :], step[:, None])
        stack = self.frames[src % self.capacity]  # (N, k, 3, H, W)
        return stack.reshape(len(pos), k * self.frame_shape[0], *self.frame_shape[1:])

    def newest_is_episode_start(self) -> bool:
        """Whether the newest stored frame is an episode's reset frame."""
        return self.total > 0 and int(self.episode_step[(self.total - 1) % self.capacity]) == 0

    def sample(self, batch_size: int) -> Batch:
        """`batch_size` transitions drawn uniformly (the agent says how many)."""
        pos = self.sample_positions(batch_size)
        slot = pos % self.capacity
        return Batch(
            obs=torch.from_numpy(self.stacks(pos)),
            next_frame=torch.from_numpy(self.frames[(pos + 1) % self.capacity]),
            action=torch.from_numpy(self.actions[slot]),
            reward=torch.from_numpy(self.rewards[slot][:, None]),
            not_done=torch.from_numpy(self.not_done[slot][:, None]),
        )

    def sample_sequences(self, batch_size: int, length: int) -> SequenceBatch:
        """`batch_size` stretches of `length` consecutive stored frames, drawn uniformly
        among those wholly in the buffer (see `SequenceBatch`)."""
        n = min(self.total, self.capacity)
        if length < 1 or length > n:
            raise ValueError(f"sequence length {length} must be between 1 and the {n} "
                             "frames in the buffer")
        oldest = self.total - n
        start = self.rng.integers(oldest, self.total - length + 1, size=batch_size)
        pos = start[:, None] + np.arange(length)[None, :]
        slot = pos % self.capacity
        return SequenceBatch(
            frames=torch.from_numpy(self.frames[slot]),
            action=torch.from_numpy(self.actions[slot]),
            reward=torch.from_numpy(self.rewards[slot]),
            not_done=torch.from_numpy(self.not_done[slot]),
            is_first=torch.from_numpy(self.episode_step[slot] == 0),
            has_next=torch.from_numpy(self.has_next[slot] & (pos + 1 < self.total)),
        )

    # ---------------------------------------------------------------- size, I/O
    def bytes_per_transition(self) -> float:
        arrays = (self.frames, self.actions, self.rewards, self.not_done, self.episode_step,
                  self.has_next)
        return sum(a.nbytes for a in arrays) / self.capacity

    def planned_bytes(self) -> int:
        return int(self.bytes_per_transition() * self.capacity)

    _ARRAYS = ("frames", "actions", "rewards", "not_done", "episode_step", "has_next")

    def save(self, directory: str | Path) -> None:
        """Write the filled part and the sampler state into `directory` (created)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        n = min(self.total, self.capacity)
        for name in self._ARRAYS:
            with open(directory / f"{name}.npy", "wb") as f:
                np.save(f, getattr(self, name)[:n])
                f.flush()
                os.fsync(f.fileno())
        meta = {"total": self.total, "capacity": self.capacity, "frame_stack": self.frame_stack,
                "frame_shape": list(self.frame_shape), "action_dim": self.action_dim,
                "rng": self.rng.bit_generator.state}
        (directory / "meta.json").write_text(json.dumps(meta))

    def save_atomic(self, directory: str | Path) -> None:
        """`save` into a temporary directory renamed into place: `directory` only ever
        holds a complete buffer."""
        directory = Path(directory)
        tmp = directory.with_suffix(".buffer.tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        self.save(tmp)
        shutil.rmtree(directory, ignore_errors=True)
        tmp.rename(directory)

    def load(self, directory: str | Path) -> None:
        directory = Path(directory)
        meta = json.loads((directory / "meta.json").read_text())
        same_layout = (meta["frame_stack"], tuple(meta["frame_shape"]), meta["action_dim"]) == (
            self.frame_stack, self.frame_shape, self.action_dim)
        # A different capacity is fine while nothing has wrapped around: positions are then
        # the same slots in both (this lets an extended run keep its buffer).
        fits = meta["capacity"] == self.capacity or meta["total"] <= min(meta["capacity"],
                                                                         self.capacity)
        if not (same_layout and fits):
            raise ValueError(f"replay buffer in {directory} does not fit this one "
                             f"(capacity {self.capacity}, frame_stack {self.frame_stack}, "
                             f"frame {self.frame_shape}, action_dim {self.action_dim}): {meta}")
        for name in self._ARRAYS:
            data = np.load(directory / f"{name}.npy")
            getattr(self, name)[: len(data)] = data
        self.total = int(meta["total"])
        self.rng.bit_generator.state = meta["rng"]


@dataclass
class StateBatch:
    """A sample of state transitions, the fields the SAC core reads.

    obs, next_obs: (B, D) float32 state vectors; action, reward, not_done as in `Batch`."""

    obs: torch.Tensor
    next_obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    not_done: torch.Tensor

    def to(self, device: torch.device | str) -> StateBatch:
        return on_device(self, device)


class StateReplay(ReplayBuffer):
    """The replay of a state run (`env.observation=state`): the stream as the pixel replay
    keeps it, one float32 state vector (D,) per step in place of a frame, no stack (the
    state is the observation). Sampling, `sample_sequences` (its `frames` are (B, L, D)
    states), the sizes and the persistence (alda/run/replay_chunks.py reads the same
    arrays) are the pixel replay's; `sample` returns a `StateBatch`."""

    frame_dtype = np.float32

    def __init__(self, capacity: int, state_dim: int, action_dim: int, seed: int = 0):
        super().__init__(capacity, (int(state_dim),), action_dim, frame_stack=1, seed=seed)

    def newest_frame(self, obs: np.ndarray) -> np.ndarray:
        return obs

    def stacks(self, pos: np.ndarray) -> np.ndarray:
        """(N, D) states at positions `pos`."""
        return self.frames[pos % self.capacity]

    def sample(self, batch_size: int) -> StateBatch:  # type: ignore[override]
        """`batch_size` transitions drawn uniformly, as the pixel replay draws them."""
        pos = self.sample_positions(batch_size)
        slot = pos % self.capacity
        return StateBatch(
            obs=torch.from_numpy(self.frames[slot]),
            next_obs=torch.from_numpy(self.frames[(pos + 1) % self.capacity]),
            action=torch.from_numpy(self.actions[slot]),
            reward=torch.from_numpy(self.rewards[slot][:, None]),
            not_done=torch.from_numpy(self.not_done[slot][:, None]),
        )
