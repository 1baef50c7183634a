"""Pixel SAC, the comparison's lower bound: SAC+ALDA's convolutional encoder, frame
folding and history encoder, without the decoder, the association or any auxiliary
loss. The critic's loss trains the encoder and the history encoder (as SAC from pixels
does); the actor reads the detached embedding. Same SAC core and hyperparameters as ALDA
(docs/method.md), so the two differ only in the representation.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import torch

from alda.agents.sac import SAC, Heads, Representation, SACConfig, ShowsFrameLatents
from alda.config import option
from alda.networks import Encoder, HistoryEncoder, fold_frames, unfold_latents
from alda.replay import Batch


@dataclass
class PixelSACConfig(SACConfig):
    num_latents: int = option(12, "encoder outputs per frame (as ALDA's latents)")

    def validate(self) -> None:
        super().validate()
        if self.num_latents < 4:
            raise ValueError(f"impossible value for agent.num_latents: {self.num_latents}")


class PixelRepresentation(Representation):
    """Per-frame encoder and history encoder, both trained by the critic."""

    config: PixelSACConfig

    def __init__(self, obs_shape: tuple[int, ...], config: PixelSACConfig):
        super().__init__(obs_shape, config)
        if obs_shape[0] % 3:
            raise ValueError(f"obs_shape must be (3*frame_stack, H, W), got {obs_shape}")
        self.frame_stack = obs_shape[0] // 3
        self.encoder = Encoder(config.num_latents, obs_shape[-1])
        self.history_encoder = HistoryEncoder(config.num_latents, self.frame_stack,
                                              config.embedding_size)

    def heads(self) -> Heads:
        # The critic trains the whole representation.
        return Heads(init=(self.encoder, self.history_encoder),
                     critic_trains=(*self.encoder.parameters(),
                                    *self.history_encoder.parameters()))

    def attach(self, agent: Any) -> None:
        super().attach(agent)
        self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)
        self.history_encoder_target = copy.deepcopy(self.history_encoder).requires_grad_(False)

    def encode_stack(self, obs: torch.Tensor, target: bool = False,
                     compiled: bool = True) -> torch.Tensor:
        """uint8 stacks (B, 3k, H, W) -> encoder outputs (B, k, L)."""
        encoder = self.encoder_target if target else self.encoder
        return unfold_latents(self.fast.encode(encoder, fold_frames(obs), compiled),
                              self.frame_stack)

    def observation_embedding(self, obs: torch.Tensor) -> torch.Tensor:
        return self.history_encoder(self.encode_stack(obs, compiled=False))

    def frame_latents(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encode_stack(obs, compiled=False)

    def critic_embedding(self, batch: Batch) -> torch.Tensor:
        return self.history_encoder(self.encode_stack(batch.obs))

    def next_embedding(self, batch: Batch) -> torch.Tensor:
        return self.history_encoder(self.encode_stack(batch.next_obs))

    def target_embedding(self, batch: Batch) -> torch.Tensor:
        return self.history_encoder_target(self.encode_stack(batch.next_obs, target=True))

    def targets(self) -> list[tuple[torch.nn.Module, torch.nn.Module]]:
        return [(self.encoder, self.encoder_target),
                (self.history_encoder, self.history_encoder_target)]


class PixelSAC(ShowsFrameLatents, SAC):
    name = "sac"
    config_class = PixelSACConfig
    config: PixelSACConfig
    representation_class = PixelRepresentation
    conv_stacks = ("encoder",)
    tiny_settings = ("env.image_size=32", "agent.hidden_dim=16", "agent.embedding_size=16")
