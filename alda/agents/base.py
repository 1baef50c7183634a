"""The interface every agent implements, so ALDA, its ablations and the baselines share
one training loop, one replay buffer and one evaluation."""

from __future__ import annotations

import abc
import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn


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
        return Batch(*(getattr(self, f).to(device, non_blocking=True) for f in
                       ("obs", "next_frame", "action", "reward", "not_done")))


class Agent(nn.Module, abc.ABC):
    """An off-policy pixel agent.

    Subclasses define `name`, `config_class` (a dataclass validated by `alda.config`),
    build their networks and optimisers in `__init__`, and implement `act` and `update`.
    The module's `state_dict` holds every network; `optimizers()` names every optimiser,
    so checkpoints and resume need nothing agent-specific.
    """

    name: ClassVar[str]
    config_class: ClassVar[type]

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int, config: Any):
        super().__init__()
        self.obs_shape = tuple(obs_shape)
        self.action_dim = int(action_dim)
        self.config = config

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    @abc.abstractmethod
    def act(self, obs: np.ndarray, sample: bool) -> np.ndarray:
        """Action(s) in [-1, 1] for uint8 observation(s) (3k, H, W) or (N, 3k, H, W):
        a policy sample when `sample`, else the mean action (evaluation)."""

    @abc.abstractmethod
    def update(self, batch: Batch, step: int) -> dict[str, float]:
        """One gradient update on `batch` at agent step `step`; returns scalar metrics."""

    @abc.abstractmethod
    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Every optimiser by name (for checkpoints)."""

    def train_state(self) -> dict[str, Any]:
        return {"networks": self.state_dict(),
                "optimizers": {k: o.state_dict() for k, o in self.optimizers().items()}}

    def load_train_state(self, state: dict[str, Any]) -> None:
        self.load_state_dict(state["networks"])
        for k, opt in self.optimizers().items():
            opt.load_state_dict(state["optimizers"][k])


@contextlib.contextmanager
def frozen(*modules: nn.Module) -> Iterator[None]:
    """Temporarily stop parameters from collecting gradient (saves the backward work
    through, e.g., the critic when only the actor is trained)."""
    params = [p for m in modules for p in m.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


def soft_update(net: nn.Module, target: nn.Module, tau: float) -> None:
    """target <- tau * net + (1 - tau) * target, parameters and buffers."""
    with torch.no_grad():
        for p, tp in zip(net.parameters(), target.parameters()):
            tp.lerp_(p, tau)
        for b, tb in zip(net.buffers(), target.buffers()):
            tb.copy_(b)


def fused_optimizer(cls: type[torch.optim.Optimizer], params: Any, **kwargs: Any
                    ) -> torch.optim.Optimizer:
    """`cls(params, fused=True, ...)`: Adam/AdamW's single-kernel step (the same
    algorithm, fewer passes over the weights; on CPU since PyTorch 2.4), else the default."""
    params = list(params)
    try:
        return cls(params, fused=True, **kwargs)
    except (RuntimeError, TypeError, ValueError):
        return cls(params, **kwargs)
