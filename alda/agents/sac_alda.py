"""SAC + ALDA, the paper's agent (docs/method.md): the autoencoder-SAC of
`alda/agents/autoencoder_sac.py` with the associative latent between encoder and decoder
(softmax over the L1 distance of each latent to its codebook, beta = 100) and the ALDA
loss.

What trains what:
- ALDA loss (newest frame only): BCE reconstruction + 0.01 commitment (+ optional
  quantisation) trains the encoder and decoder (AdamW, weight decay 0.1) and, only with
  the quantisation term, the codebook.
- Critic loss: critic, critic projection, history encoder. The association reads the
  detached encoder output, so it never reaches the encoder.
- Actor loss: the embedding is detached after the history encoder; it trains the actor
  and the actor projection only.

Update order: critic, actor (every `actor_update_freq` steps), ALDA, targets (every
`target_update_freq` steps); one encoder pass serves every loss (the base's docstring
says why and where the release's order is kept).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch.nn import functional as F

from alda.agents.autoencoder_sac import (
    CONV_LAYER_NAMES,
    AutoencoderRepresentation,
    AutoencoderSAC,
    AutoencoderSACConfig,
    Latents,
    psnr,
)
from alda.agents.base import fused_optimizer
from alda.config import option
from alda.latent import AssociativeLatent
from alda.replay import Batch


@dataclass
class ALDAConfig(AutoencoderSACConfig):
    values_per_latent: int = option(12, "codebook values per latent")
    beta: float = option(100.0, "inverse temperature of the association's softmax")
    latent_lr: float = option(1e-3, "Adam learning rate of the codebook")
    commitment_weight: float = option(0.01, "weight of the commitment loss |z - sg(z_d)|^2")
    quantization_weight: float = option(0.0, "weight of the quantisation loss "
                                        "|sg(z) - z_d|^2 (0: the codebook stays fixed)")

    def validate(self) -> None:
        super().validate()
        checks = {"values_per_latent": self.values_per_latent >= 1, "beta": self.beta > 0}
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"impossible value for agent.{bad[0]}: {getattr(self, bad[0])}")


class ALDARepresentation(AutoencoderRepresentation):
    """The autoencoder with ALDA's association and loss."""

    config: ALDAConfig

    def attach(self, agent: Any) -> None:
        super().attach(agent)
        self.latent_optimizer = fused_optimizer(torch.optim.Adam, self.latent.parameters(),
                                                lr=self.config.latent_lr)

    def make_latent(self) -> torch.nn.Module:
        """The latent model between encoder and decoder: ALDA's association."""
        c = self.config
        return AssociativeLatent(c.num_latents, c.values_per_latent, c.beta)

    def representation_optimizers(self) -> list[torch.optim.Optimizer]:
        return [self.autoencoder_optimizer, self.latent_optimizer]

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {**super().optimizers(), "latent": self.latent_optimizer}

    def autoencoder_loss(self, batch: Batch, z_new: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """The ALDA loss: reconstruction of the newest frame through the association
        (straight-through to the encoder) plus commitment; optionally quantisation (it
        trains the codebook)."""
        c = self.config
        target = self.fast.images(self.reconstruction_target(batch))
        z_d = self.latent(z_new)
        commitment = (z_new - z_d.detach()).pow(2).mean(-1).mean()
        logits = self.fast.decode(self.decoder, self.latent.straight_through(z_new, z_d))
        bce = F.binary_cross_entropy_with_logits(logits, target)
        loss = c.reconstruction_weight * bce + c.commitment_weight * commitment
        metrics = {"alda_loss": loss, "bce": bce, "commitment": commitment,
                   "psnr": psnr(logits.detach(), target)}
        if c.quantization_weight > 0:
            quantization = (z_new.detach() - z_d).pow(2).mean(-1).mean()
            loss = loss + c.quantization_weight * quantization
            metrics["quantization"] = quantization
        return loss, metrics


class SACALDA(AutoencoderSAC):
    name = "alda"
    config_class = ALDAConfig
    config: ALDAConfig
    representation_class = ALDARepresentation


class SeparatePassesRepresentation(ALDARepresentation):
    """SAC+ALDA computed as the authors' release does, each use encoding its whole stack
    again (obs and next obs for the critic, the newest frame for the ALDA loss, obs once
    more for the actor) where `ALDARepresentation` encodes the batch's unique frames
    once. The same numbers (tests/test_agent.py), more work: `alda bench`'s reference."""

    def encode(self, batch: Batch) -> Latents:
        with torch.no_grad():
            z_obs = self.encode_stack(batch.obs)
            z_next = self.encode_stack(batch.next_obs)
        return Latents(batch, z_obs, z_next, self.fast.encode(self.encoder, batch.obs[:, -3:]))

    def actor_embedding(self, encoded: Latents) -> torch.Tensor:
        # The release encodes the stack again for the actor.
        with torch.no_grad():
            return self.embed_latents(self.encode_stack(encoded.batch.obs))


class SeparatePassesALDA(SACALDA):
    """SAC+ALDA over the separate-passes representation (not registered)."""

    representation_class = SeparatePassesRepresentation


__all__ = ["CONV_LAYER_NAMES", "ALDAConfig", "ALDARepresentation", "Latents", "SACALDA",
           "SeparatePassesALDA",
           "SeparatePassesRepresentation", "psnr"]
