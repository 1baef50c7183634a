"""RePo on states, the control of the pixel comparison's RePo: RePo as the comparison runs
it (alda/agents/repo.py: RSSM, KL constraint and its multiplier, reward model, actor and
value trained on imagined rollouts, optimisers, learning rates and schedule from
`RePoConfig`), with the frame encoder replaced by the release's own encoder for state
observations (zchuning/repo, algorithms/repo/models/encoder.py, `SymbolicEncoder`: three
Linear layers to the 1024-wide embedding, ReLU between) over the task's state vector, as
scripts/state_repo_control.py at commit 4947df1 built it. It tells whether a RePo pixel
run that stays low is held back by its pixels (then this learns) or by its learning at
this budget of updates (then this stays low too). Runs with env.observation=state
(docs/agents.md, "State-based controls").
"""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import nn
from torch.nn import functional as F

from alda.agents.repo import RePo
from alda.agents.sac_state import STATE_TINY
from alda.errors import AldaError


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
    """RePo whose observations are state vectors (N, D)."""

    name = "repo_state"
    observation: ClassVar[str] = "state"
    conv_stacks = ()
    tiny_settings = (*STATE_TINY, *RePo.tiny_settings)

    def make_encoder(self, obs_shape: tuple[int, ...]) -> nn.Module:
        if len(obs_shape) != 1:
            raise AldaError(f"{self.name} reads state vectors (env.observation=state), "
                            f"got observations of shape {tuple(obs_shape)}: frames")
        return SymbolicEncoder(obs_shape[-1])

    def embed(self, obs: torch.Tensor, compiled: bool = True) -> torch.Tensor:
        return self.encoder(obs.float())
