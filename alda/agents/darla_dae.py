"""DARLA's denoising autoencoder and its beta-VAE_DAE loss (Higgins et al. 2017, "DARLA:
Improving Zero-Shot Transfer in Reinforcement Learning", section 2.2).

DARLA's stage 1 trains two networks in turn on the same random-action frames:

1. a denoising autoencoder (DAE): a frame with masking noise (a random fraction of its
   pixels set to 0 in every channel, Vincent et al. 2010's masking corruption) in, the
   clean frame out (Bernoulli likelihood, as the beta-VAE's pixel target);
2. with the DAE frozen, the beta-VAE, whose reconstruction term is the squared L2
   distance between the DAE's representation J(x) of the input frame and J(x_hat) of the
   beta-VAE's reconstruction x_hat = sigmoid(decoder logits), plus beta times the KL of
   the posterior from N(0, I):  ||J(x) - J(x_hat)||_2^2 + beta * KL(q(z|x) || p(z)).

J, the layer the distance is measured in: the paper's J is "a stack of DAE layers up to a
certain layer depth"; `dae_features` picks it (`DAE_FEATURES`): the whole DAE encoder,
its `bottleneck`-unit code (`code`, the default), or the map after its first, second,
third or fourth convolution and ReLU (`conv1` .. `conv4`), flattened.
- Why the code: on DMControl's frames the background and the camera do not change
  between frames, so what varies in a code trained to reconstruct them is what moves, the
  bodies. A distance in the code is then a distance between body configurations, whatever
  the number of pixels the bodies cover (the pixel loss weighs a cart and pole by their
  ~60 of 4,096 pixels, too little to pay for beta x KL: docs/results/README.md, DARLA
  section). A convolution's map, in contrast, is still local: a cart moved by its own
  width changes it only where the cart was and is, as in pixel space.
- Why a convolution's map nonetheless: a distance in a 100-unit code is met by many
  frames that look like nothing (the cartpole probe's beta-VAE_DAE matched the code with
  grey noise), while a map keeps the frame's layout, so a reconstruction that matches it
  must draw the bodies where they are (scripts/darla_stage1_probe.py compares the two).

The DAE's network is the beta-VAE's (four 4x4 stride-2 convolutions of 32, 32, 64 and 64
filters and a 256-unit layer, mirrored by its decoder) with a deterministic 100-unit code
in place of the posterior: the DAE of DARLA's appendix, as recalled (the same
convolutions as its beta-VAE, a 100-unit bottleneck); the masking fraction and the DAE's
training budget are this project's choices (alda/agents/darla.py's DARLAConfig).
"""

from __future__ import annotations

from typing import Literal, get_args

import torch
from torch import nn
from torch.nn import functional as F

from alda.errors import AldaError


def conv_encoder(image_size: int, out_dim: int, hidden: int) -> nn.Sequential:
    """The beta-VAE paper's image encoder: four 4x4 stride-2 convolutions (32, 32, 64, 64
    filters), a `hidden`-unit layer, then `out_dim` linear outputs."""
    if image_size % 16:
        raise AldaError(f"DARLA's networks need frames whose side is a multiple of 16 "
                        f"(four stride-2 convolutions): env.image_size={image_size}")
    side = image_size // 16
    return nn.Sequential(
        nn.Conv2d(3, 32, 4, 2, 1), nn.ReLU(), nn.Conv2d(32, 32, 4, 2, 1), nn.ReLU(),
        nn.Conv2d(32, 64, 4, 2, 1), nn.ReLU(), nn.Conv2d(64, 64, 4, 2, 1), nn.ReLU(),
        nn.Flatten(), nn.Linear(64 * side ** 2, hidden), nn.ReLU(),
        nn.Linear(hidden, out_dim))


# Where J may be taken: the code, or after the k-th convolution's ReLU (layer 2k of the
# encoder's Sequential). The type of DARLAConfig.dae_features, so one list is accepted.
DAEFeatures = Literal["code", "conv1", "conv2", "conv3", "conv4"]
DAE_FEATURES: tuple[str, ...] = get_args(DAEFeatures)


class DenoisingAutoencoder(nn.Module):
    """`encoder`: a frame (3, H, W) in [0, 1] -> its `bottleneck`-unit code;
    `decoder`: a code -> the clean frame's Bernoulli logits; `features(layer)`: the part
    of the encoder whose output is J."""

    def __init__(self, image_size: int = 64, bottleneck: int = 100, hidden: int = 256):
        super().__init__()
        # Here, not at the top: alda.agents.darla imports this module (an import cycle).
        from alda.agents.darla import FrameDecoder

        self.bottleneck = bottleneck
        self.encoder = conv_encoder(image_size, bottleneck, hidden)
        self.decoder = FrameDecoder(image_size // 16, bottleneck, hidden)

    def features(self, layer: str) -> nn.Module:
        """J as a module of the encoder's own layers (their weights, not copies): the
        whole encoder for `code`, else its layers up to the `layer`-th convolution's
        ReLU, then a flatten, so that J(x) is (B, N) at every depth."""
        if layer not in DAE_FEATURES:
            raise AldaError(f"agent.dae_features={layer!r}: accepted values are "
                            + ", ".join(DAE_FEATURES))
        if layer == "code":
            return self.encoder
        depth = 2 * int(layer.removeprefix("conv"))
        return nn.Sequential(*list(self.encoder)[:depth], nn.Flatten())


def mask_pixels(frames: torch.Tensor, fraction: float,
                generator: torch.Generator | None = None) -> torch.Tensor:
    """Masking noise: each pixel of each frame (B, C, H, W), independently with
    probability `fraction`, set to 0 in every channel."""
    b, _, h, w = frames.shape
    keep = torch.rand(b, 1, h, w, device=frames.device, generator=generator) >= fraction
    return frames * keep.to(frames.dtype)


def dae_loss(frames: torch.Tensor, logits: torch.Tensor) -> tuple[torch.Tensor, dict]:
    """The DAE's loss: the clean frames' Bernoulli negative log-likelihood under the logits
    decoded from their masked versions, summed over pixels, mean over the batch."""
    loss = F.binary_cross_entropy_with_logits(logits, frames, reduction="none")
    loss = loss.flatten(1).sum(-1).mean()
    return loss, {"dae_loss": loss}


def beta_vae_dae_loss(target_features: torch.Tensor, reconstruction_features: torch.Tensor,
                      mu: torch.Tensor, logvar: torch.Tensor, beta: float
                      ) -> tuple[torch.Tensor, dict]:
    """DARLA's beta-VAE_DAE loss, per frame (mean over the batch): the squared L2 distance
    between J(x) (`target_features`, (B, N)) and J(x_hat) (`reconstruction_features`)
    plus beta times the KL of N(mu, exp(logvar)) from N(0, I)."""
    # Here, not at the top: alda.agents.darla imports this module (an import cycle).
    from alda.agents.darla import kl_to_standard_normal

    reconstruction = (reconstruction_features - target_features).pow(2).flatten(1).sum(-1)
    reconstruction = reconstruction.mean()
    kl = kl_to_standard_normal(mu, logvar).mean()
    loss = reconstruction + beta * kl
    return loss, {"vae_loss": loss, "reconstruction": reconstruction, "kl": kl}


__all__ = ["DAE_FEATURES", "DAEFeatures", "DenoisingAutoencoder", "beta_vae_dae_loss",
           "conv_encoder", "dae_loss", "mask_pixels"]
