"""The associative latent model (paper, Eq. 4 and Algorithm 2).

Each of the `num_latents` continuous encoder outputs is compared, by L1 distance, with
its own scalar codebook of `values_per_latent` memories; a softmax with inverse
temperature `beta` over the negative distances weighs the memories, and the weighted
sum is the associated value. As beta grows this becomes QLAE's argmin quantisation; at
small beta it blends neighbouring memories. An out-of-distribution encoder output is
pulled onto the codebook's values, which is what lets ALDA generalise zero-shot.
"""

from __future__ import annotations

import torch
from torch import nn


class AssociativeLatent(nn.Module):
    """Softmax-over-L1 association of each latent with a per-latent scalar codebook.

    Args:
        num_latents: number of continuous latents (the encoder's output width).
        values_per_latent: memories per latent; initialised evenly spaced in [-1, 1].
        beta: inverse temperature of the softmax (the paper uses 100).
    """

    def __init__(self, num_latents: int = 12, values_per_latent: int = 12, beta: float = 100.0):
        super().__init__()
        if num_latents < 1 or values_per_latent < 1:
            raise ValueError("num_latents and values_per_latent must be >= 1")
        if beta <= 0:
            raise ValueError(f"beta must be > 0, got {beta}")
        self.num_latents = num_latents
        self.values_per_latent = values_per_latent
        self.beta = float(beta)
        init = torch.linspace(-1.0, 1.0, values_per_latent).repeat(num_latents, 1)
        self.codebook = nn.Parameter(init)  # (num_latents, values_per_latent)

    def weights(self, z: torch.Tensor) -> torch.Tensor:
        """Association weights softmax(-beta * |z_j - v_jk|) over k, shape (..., L, V)."""
        distance = (z.unsqueeze(-1) - self.codebook).abs()
        return torch.softmax(-self.beta * distance, dim=-1)

    def forward(self, z: torch.Tensor, detach_input: bool = True) -> torch.Tensor:
        """Associated latents z_d, same shape as `z` (..., num_latents).

        By default the association reads a detached copy of `z`, as in the paper's
        agent: nothing downstream of z_d trains the encoder through this path (the
        codebook still receives gradient).
        """
        if z.shape[-1] != self.num_latents:
            raise ValueError(f"expected last dim {self.num_latents}, got shape {tuple(z.shape)}")
        query = z.detach() if detach_input else z
        return (self.weights(query) * self.codebook).sum(-1)

    @staticmethod
    def straight_through(z: torch.Tensor, z_d: torch.Tensor) -> torch.Tensor:
        """Value of z_d, gradient of z: what the decoder sees, so that the reconstruction
        loss trains the encoder."""
        return z + (z_d - z).detach()

    def extra_repr(self) -> str:
        return (
            f"num_latents={self.num_latents}, values_per_latent={self.values_per_latent}, "
            f"beta={self.beta}"
        )
