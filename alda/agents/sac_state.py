"""SAC on states, the control of the pixel comparison's value propagation: the SAC core
of every agent here (alda/agents/sac.py: actor, critic, per-head projections,
initialisation, soft TD target, optimisers, temperature, taus and update schedule) with
the pixel path replaced by one Linear layer over the task's state vector, trained by the
critic as a pixel agent's history encoder is (scripts/state_sac_control.py at commit
4947df1 built it so). It tells whether a slow pixel run is slow because of SAC's value
propagation (then this is slow too) or because of what the critic can read from the
latents. Runs with env.observation=state (docs/agents.md, "State-based controls").
"""

from __future__ import annotations

import copy
from typing import ClassVar

import torch

from alda.agents.sac import SAC, SACConfig
from alda.errors import AldaError
from alda.replay import StateBatch

STATE_TINY = ("env.observation=state", "train.eval_suites=[train]")


class StateSAC(SAC):
    """SAC over a Linear embedding of the true state (N, D)."""

    name = "sac_state"
    config_class = SACConfig
    observation: ClassVar[str] = "state"
    tiny_settings = (*STATE_TINY, "agent.hidden_dim=16", "agent.embedding_size=16")

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int,
                 config: SACConfig | None = None):
        config = config or SACConfig()
        super().__init__(obs_shape, action_dim, config)
        if len(self.obs_shape) != 1:
            raise AldaError(f"{self.name} reads state vectors (env.observation=state), "
                            f"got observations of shape {tuple(obs_shape)}: frames")
        self.encoder = torch.nn.Linear(self.obs_shape[0], config.embedding_size)
        self.build_sac(init=(self.encoder,), critic_trains=self.encoder.parameters())
        self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)

    def embed(self, batch: StateBatch, role: str) -> torch.Tensor:
        if role == "target":
            return self.encoder_target(batch.next_obs)
        return self.encoder(batch.next_obs if role == "next" else batch.obs)

    def embed_observation(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encoder(obs.float())

    def representation_targets(self) -> list[tuple[torch.nn.Module, torch.nn.Module]]:
        return [(self.encoder, self.encoder_target)]

    @classmethod
    def missing(cls, part: str) -> str:
        return (f"{cls.name} reads the task's state vector, not frames: it has no "
                "per-frame latent, latent model or decoder to analyse")
