"""ALDA (framestack), the appendix's ablation: the encoder reads the whole k-frame stack
(9 channels at k = 3) and the decoder reconstructs it; the latents of the stack are
associated and go straight to the actor's and critic's projections, so there is no
history encoder (paper, appendix "Framestack Ablation"). Losses, optimisers and what
trains what are SAC+ALDA's: the critic trains its head only, reading the association of
the detached encoder output.
"""

from __future__ import annotations

import copy

import torch

from alda.agents.autoencoder_sac import AutoencoderSAC
from alda.agents.sac import Heads
from alda.agents.sac_alda import ALDAConfig, ALDARepresentation, Latents
from alda.networks import Decoder, Encoder
from alda.replay import Batch


class FramestackRepresentation(ALDARepresentation):
    """ALDA's representation of the whole stack at once."""

    def build_networks(self, channels: int, size: int) -> None:
        """The stack layout: encoder and decoder of the whole stack and the association."""
        c = self.config
        self.encoder = Encoder(c.num_latents, size, channels=channels)
        self.decoder = Decoder(c.num_latents, size, channels=channels)
        self.latent = self.make_latent()

    def heads(self) -> Heads:
        """The heads on the association's output; the critic trains its head only."""
        return Heads(init=(self.encoder, self.decoder), feature_dim=self.config.num_latents)

    def build_targets(self) -> None:
        """Targets of the encoder and the association."""
        self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)
        self.latent_target = copy.deepcopy(self.latent).requires_grad_(False)

    def encode_stack(self, obs: torch.Tensor, target: bool = False,
                     compiled: bool = True) -> torch.Tensor:
        """uint8 stacks (B, 3k, H, W) -> the stack's latents, (B, 1, L)."""
        encoder = self.encoder_target if target else self.encoder
        return self.fast.encode(encoder, obs, compiled)[:, None]

    def embed_latents(self, z_cont: torch.Tensor, target: bool = False) -> torch.Tensor:
        """(B, 1, L) latents of stacks -> their association (B, L), the embedding."""
        latent = self.latent_target if target else self.latent
        return latent(z_cont[:, 0])

    def encode(self, batch: Batch) -> Latents:
        z_new = self.fast.encode(self.encoder, batch.obs)  # with gradient, for the ALDA loss
        with torch.no_grad():
            z_next = self.encode_stack(batch.next_obs)
        return Latents(batch, z_new.detach()[:, None], z_next, z_new)

    def reconstruction_target(self, batch: Batch) -> torch.Tensor:
        return batch.obs  # the whole stack

    def targets(self) -> list[tuple[torch.nn.Module, torch.nn.Module]]:
        return [(self.encoder, self.encoder_target), (self.latent, self.latent_target)]


class ALDAFramestack(AutoencoderSAC):
    name = "alda_framestack"
    config_class = ALDAConfig
    representation_class = FramestackRepresentation
