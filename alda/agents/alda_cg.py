"""ALDA with critic gradients (the appendix's ablation): the critic's gradient flows
through the association into the encoder, which the critic's optimiser then also steps.
In ALDA the association reads the encoder's output detached, so only the reconstruction
and commitment losses train the encoder. Everything else is SAC+ALDA's.
"""

from __future__ import annotations

import torch

from alda.agents.autoencoder_sac import AutoencoderSAC
from alda.agents.sac_alda import ALDAConfig, ALDARepresentation, Latents
from alda.replay import Batch


class CriticGradientsRepresentation(ALDARepresentation):
    """ALDA's representation whose critic embedding keeps the encoder's gradient."""

    def critic_trains(self) -> list[torch.nn.Parameter]:
        return [*self.history_encoder.parameters(), *self.encoder.parameters()]

    def encode(self, batch: Batch) -> Latents:
        # The observation's stack with gradient (for the critic); the ALDA loss encodes
        # its frame again after the critic has stepped the encoder.
        z_obs = self.encode_stack(batch.obs)
        with torch.no_grad():
            z_next = self.encode_stack(batch.next_obs)
        return Latents(batch, z_obs, z_next, z_new=None)

    def critic_embedding(self, encoded: Latents) -> torch.Tensor:
        # The association reads the encoder output with its gradient.
        return self.history_encoder(self.latent(encoded.z_obs, detach_input=False))

    def actor_embedding(self, encoded: Latents) -> torch.Tensor:
        return self.embed_latents(encoded.z_obs.detach())

    def update(self, batch: Batch, encoded: Latents, step: int) -> dict[str, torch.Tensor]:
        z_new = self.fast.encode(self.encoder, batch.obs[:, -3:])
        return super().update(batch, Latents(batch, encoded.z_obs, encoded.z_next, z_new),
                              step)


class ALDACriticGradients(AutoencoderSAC):
    name = "alda_cg"
    config_class = ALDAConfig
    representation_class = CriticGradientsRepresentation
