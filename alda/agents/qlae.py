"""SAC+QLAE, the paper's QLAE row (Hsu et al. 2023, "Disentanglement via Latent
Quantization"; paper Eqs. 5-6): each latent is quantised to its codebook's nearest value
(argmin of |f_j - v_jk|), the decoder reads it straight-through, and the quantisation
loss |sg(f) - z_q|^2 (it trains the codebook) and the commitment loss |f - sg(z_q)|^2
(it trains the encoder) stand beside the reconstruction. No association: this is the
beta -> infinity limit of ALDA's softmax. Everything else is SAC+ALDA's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch.nn import functional as F

from alda.agents.autoencoder_sac import AutoencoderSAC, AutoencoderSACConfig
from alda.agents.sac_alda import ALDARepresentation
from alda.config import option
from alda.latent import AssociativeLatent


class QuantizedLatent(AssociativeLatent):
    """Argmin quantisation per latent: the association's weights become one-hot."""

    def weights(self, z: torch.Tensor) -> torch.Tensor:
        distance = (z.unsqueeze(-1) - self.codebook).abs()
        return F.one_hot(distance.argmin(-1), self.values_per_latent).to(self.codebook.dtype)


@dataclass
class QLAEConfig(AutoencoderSACConfig):
    # ALDA's codebook keys (alda/agents/sac_alda.py's ALDAConfig, in its order) but beta:
    # the argmin has no softmax whose temperature beta would be.
    dead_keys: ClassVar[dict[str, str]] = {
        "beta": "qlae's argmin quantisation has no softmax, so beta (the association's "
                "inverse temperature) never acted on it"}

    values_per_latent: int = option(12, "codebook values per latent")
    latent_lr: float = option(1e-3, "Adam learning rate of the codebook")
    # Source of both weights: the ALDA authors' QLAE settings (SumeetBatra/
    # disentanglement_playground, disentangle/configs/qlae.yaml: quantization 0.01,
    # commitment 0.01, weight decay 0.1, lr 1e-3, latent lr 1e-3).
    commitment_weight: float = option(0.01, "weight of the commitment loss |z - sg(z_q)|^2")
    quantization_weight: float = option(0.01, "weight of the quantisation loss "
                                        "|sg(z) - z_q|^2, which trains the codebook")

    def validate(self) -> None:
        super().validate()
        if self.values_per_latent < 1:
            raise ValueError(f"impossible value for agent.values_per_latent: "
                             f"{self.values_per_latent}")
        if self.quantization_weight <= 0:
            raise ValueError("agent.quantization_weight must be > 0 for qlae: without it "
                             "the codebook never moves")


class QLAERepresentation(ALDARepresentation):
    """ALDA's representation with the argmin quantisation for its association."""

    def make_latent(self) -> torch.nn.Module:
        c = self.config
        return QuantizedLatent(c.num_latents, c.values_per_latent)  # argmin: no beta


class SACQLAE(AutoencoderSAC):
    name = "qlae"
    config_class = QLAEConfig
    representation_class = QLAERepresentation
