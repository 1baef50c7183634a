"""SAC+BioAE (Whittington et al. 2023, "Disentanglement with Biological Constraints"),
the paper's BioAE ablation: non-negative latents (the encoder's output rectified) with
an activity energy 0.5 |z|^2 and a weight energy (the squared weights of the decoder's
fully connected layers) beside a summed binary cross-entropy; no association and no
codebook. The autoencoder-SAC base of alda/agents/autoencoder_sac.py, as SAC+ALDA's: the
critic reads the latents detached (it trains the history encoder, not the encoder), and
the actor the detached embedding.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn
from torch.nn import functional as F

from alda.agents.autoencoder_sac import (
    AutoencoderRepresentation,
    AutoencoderSAC,
    AutoencoderSACConfig,
    psnr,
)
from alda.config import option
from alda.replay import Batch


class RectifiedLatent(nn.Module):
    """z -> relu(z): BioAE's non-negativity as a hard constraint (no parameters)."""

    def forward(self, z: torch.Tensor, detach_input: bool = True) -> torch.Tensor:
        return F.relu(z.detach() if detach_input else z)


@dataclass
class BioAEConfig(AutoencoderSACConfig):
    # Keys that BioAE accepted from ALDA's config while they did nothing for it (no
    # codebook, no commitment): old runs and checkpoints hold their defaults.
    removed_keys: ClassVar[dict[str, Any]] = {
        **AutoencoderSACConfig.removed_keys, "values_per_latent": 12, "beta": 100.0,
        "latent_lr": 1e-3, "commitment_weight": 0.01, "quantization_weight": 0.0}
    removed_reasons: ClassVar[dict[str, str]] = {
        **AutoencoderSACConfig.removed_reasons, **{
            k: "bioae has no codebook and no commitment loss: the key never acted on it"
            for k in ("values_per_latent", "beta", "latent_lr", "commitment_weight",
                      "quantization_weight")}}

    # Sources: the ALDA authors' BioAE settings (SumeetBatra/disentanglement_playground,
    # disentangle/configs/bio_ae.yaml and disentangle/autoencoder/bio_ae.py: summed BCE
    # weight 1, activity ("ent") 1.0, weight energy 0.03 on the decoder's non-conv
    # weights, Adam lr 1e-3 without weight decay).
    activity_weight: float = option(1.0, "weight of the activity energy 0.5 |z|^2 "
                                    "(per frame, summed over latents)")
    weight_energy_weight: float = option(0.03, "weight of the squared decoder "
                                         "fully-connected weights")
    encoder_weight_decay: float = option(0.0, "AdamW weight decay of the encoder and "
                                         "decoder (the energies regularise instead)")

    def validate(self) -> None:
        super().validate()
        if self.activity_weight < 0 or self.weight_energy_weight < 0:
            raise ValueError("agent.activity_weight and weight_energy_weight must be >= 0")


class BioAERepresentation(AutoencoderRepresentation):
    """The autoencoder with rectified latents and BioAE's energies."""

    config: BioAEConfig

    def make_latent(self) -> nn.Module:
        return RectifiedLatent()

    def weight_energy(self) -> torch.Tensor:
        """Sum of squared weights of the decoder's Linear layers (biases excluded)."""
        return sum(m.weight.pow(2).sum() for m in self.decoder.modules()
                   if isinstance(m, nn.Linear))

    def autoencoder_loss(self, batch: Batch, z_new: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """Summed BCE of the newest frame from the rectified latents, plus the activity and
        weight energies."""
        c = self.config
        target = self.fast.images(self.reconstruction_target(batch))
        z = F.relu(z_new)
        logits = self.fast.decode(self.decoder, z)
        bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
        bce = bce.flatten(1).sum(1).mean()  # summed over pixels, as BioAE's energies assume
        activity = (0.5 * z.pow(2)).sum(-1).mean()
        weights = self.weight_energy()
        loss = (c.reconstruction_weight * bce + c.activity_weight * activity
                + c.weight_energy_weight * weights)
        return loss, {"bioae_loss": loss, "bce": bce, "activity_energy": activity,
                      "weight_energy": weights, "psnr": psnr(logits.detach(), target)}


class SACBioAE(AutoencoderSAC):
    name = "bioae"
    config_class = BioAEConfig
    config: BioAEConfig
    representation_class = BioAERepresentation
