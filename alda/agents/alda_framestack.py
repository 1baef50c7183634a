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

from alda.agents.base import fused_optimizer
from alda.agents.sac import SAC
from alda.agents.sac_alda import SACALDA, ALDAConfig, Latents
from alda.fastpath import FastPath
from alda.networks import Decoder, Encoder, conv_layers
from alda.replay import Batch


class ALDAFramestack(SACALDA):
    name = "alda_framestack"
    config_class = ALDAConfig

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int,
                 config: ALDAConfig | None = None):
        config = config or ALDAConfig()
        SAC.__init__(self, obs_shape, action_dim, config)  # not ALDA's per-frame layout
        c = config
        channels, size = obs_shape[0], obs_shape[-1]
        self.frame_stack = channels // 3
        self.fast = FastPath(c.precision, c.compile)
        self.encoder = Encoder(c.num_latents, size, channels=channels)
        self.decoder = Decoder(c.num_latents, size, channels=channels)
        self.latent = self.make_latent()
        self.build_sac(init=(self.encoder, self.decoder), critic_trains=(),
                       feature_dim=c.num_latents)
        if c.channels_last_layers:
            raise ValueError("agent.channels_last_layers is not supported by alda_framestack")
        self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)
        self.latent_target = copy.deepcopy(self.latent).requires_grad_(False)
        self.autoencoder_optimizer = fused_optimizer(
            torch.optim.AdamW, [*self.encoder.parameters(), *self.decoder.parameters()],
            lr=c.encoder_lr, weight_decay=c.encoder_weight_decay)
        self.latent_optimizer = fused_optimizer(torch.optim.Adam, self.latent.parameters(),
                                                lr=c.latent_lr)

    def conv_layers(self) -> dict[str, torch.nn.Module]:
        return {f"{part}.{name}": m for part in ("encoder", "decoder")
                for name, m in conv_layers(getattr(self, part)).items()}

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

    def representation_targets(self) -> list[tuple[torch.nn.Module, torch.nn.Module]]:
        return [(self.encoder, self.encoder_target), (self.latent, self.latent_target)]
