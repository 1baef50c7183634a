"""SAC on states, the control of the pixel comparison's value propagation: the SAC core
of every agent here (alda/agents/sac.py: actor, critic, per-head projections,
initialisation, soft TD target, optimisers, temperature, taus and update schedule) over
a representation of one Linear layer on the task's state vector, trained by the critic
as a pixel agent's history encoder is (scripts/state_sac_control.py at commit 4947df1
built it so). It tells whether a slow pixel run is slow because of SAC's value
propagation (then this is slow too) or because of what the critic can read from the
latents. Runs with env.observation=state (docs/agents.md, "State-based controls").
"""

from __future__ import annotations

import copy
from typing import Any, ClassVar

import torch

from alda.agents.sac import SAC, Heads, Representation, SACConfig
from alda.errors import AldaError
from alda.replay import StateBatch

STATE_TINY = ("env.observation=state", "train.eval_suites=[train]")


class StateRepresentation(Representation):
    """A Linear embedding of the state vector, trained by the critic."""

    def __init__(self, obs_shape: tuple[int, ...], config: SACConfig):
        super().__init__(obs_shape, config)
        if len(self.obs_shape) != 1:
            raise AldaError(f"sac_state reads state vectors (env.observation=state), "
                            f"got observations of shape {tuple(obs_shape)}: frames")
        self.encoder = torch.nn.Linear(self.obs_shape[0], config.embedding_size)

    def heads(self) -> Heads:
        return Heads(init=(self.encoder,), critic_trains=tuple(self.encoder.parameters()))

    def attach(self, agent: Any) -> None:
        super().attach(agent)
        self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)

    def critic_embedding(self, batch: StateBatch) -> torch.Tensor:
        return self.encoder(batch.obs)

    def next_embedding(self, batch: StateBatch) -> torch.Tensor:
        return self.encoder(batch.next_obs)

    def target_embedding(self, batch: StateBatch) -> torch.Tensor:
        return self.encoder_target(batch.next_obs)

    def observation_embedding(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encoder(obs.float())

    def targets(self) -> list[tuple[torch.nn.Module, torch.nn.Module]]:
        return [(self.encoder, self.encoder_target)]


class StateSAC(SAC):
    """SAC over a Linear embedding of the true state (N, D)."""

    name = "sac_state"
    config_class = SACConfig
    representation_class = StateRepresentation
    observation: ClassVar[str] = "state"
    tiny_settings = (*STATE_TINY, "agent.hidden_dim=16", "agent.embedding_size=16")
