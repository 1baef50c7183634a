"""Networks of SAC+ALDA (docs/method.md, "Architecture"): QLAE-style encoder/decoder with GELU, the
1D-CNN history encoder, the actor/critic projections and the SAC actor and critic.

Frame stacks are folded into the batch before the encoder, so every image is encoded on
its own and the latents of one image do not mix with those of its neighbours in time.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

# ----------------------------------------------------------------------------- init


def delta_orthogonal_(weight: torch.Tensor, gain: float) -> None:
    """All taps zero except the centre one (index k // 2), which is orthogonal."""
    with torch.no_grad():
        weight.zero_()
        centre = weight.shape[2] // 2
        nn.init.orthogonal_(weight[:, :, centre, centre], gain)


def weight_init(module: nn.Module) -> None:
    """Orthogonal Linear, delta-orthogonal Conv2d/ConvTranspose2d, zero biases.

    Conv1d (the history encoder's) and norm layers keep PyTorch's defaults, as in the
    release; the history encoder's Linear is orthogonal like every other Linear.
    """
    if isinstance(module, nn.Linear):
        nn.init.orthogonal_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, (nn.Conv2d, nn.ConvTranspose2d)):
        delta_orthogonal_(module.weight, nn.init.calculate_gain("relu"))
        if module.bias is not None:
            nn.init.zeros_(module.bias)


# ------------------------------------------------------------------ frame stacking


def fold_frames(obs: torch.Tensor, channels: int = 3) -> torch.Tensor:
    """(B, C*k, H, W) -> (B*k, C, H, W), frames of one sample adjacent, oldest first."""
    b, ck, h, w = obs.shape
    return obs.reshape(b * (ck // channels), channels, h, w)


def unfold_latents(z: torch.Tensor, frame_stack: int) -> torch.Tensor:
    """(B*k, L) -> (B, k, L): the inverse of `fold_frames` on the latent side."""
    return z.reshape(-1, frame_stack, z.shape[-1])


# ----------------------------------------------------------------- encoder/decoder


class GroupNorm(nn.GroupNorm):
    """nn.GroupNorm that stays in bfloat16 under autocast.

    Autocast runs group_norm in float32, so every conv block of a bf16 stack would convert
    its activations to fp32 and back (and run GELU in fp32): about a quarter of a bf16
    update on CPU. Here a bf16 input is normalised in bf16 (the kernel accumulates its
    statistics in fp32) with the affine parameters cast to bf16; fp32 inputs are
    unchanged. Same parameters and state_dict as nn.GroupNorm.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dtype != torch.bfloat16:
            return super().forward(x)
        with torch.autocast(x.device.type, enabled=False):
            return F.group_norm(x, self.num_groups, self.weight.to(x.dtype),
                                self.bias.to(x.dtype), self.eps)


def conv_layers(model: nn.Module) -> dict[str, nn.Module]:
    """The 2D convolutions and transposed convolutions of `model`, by module name."""
    return {name: m for name, m in model.named_modules()
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))}


def _input_channels_last(module: nn.Module, args: tuple) -> tuple:
    return (args[0].contiguous(memory_format=torch.channels_last),)


def _output_nchw(module: nn.Module, args: tuple, output: torch.Tensor) -> torch.Tensor:
    return output.contiguous()


def run_in_channels_last(conv: nn.Module) -> None:
    """Run one convolution in channels-last inside an NCHW network: its weight is stored
    NHWC, its input is converted on the way in and its output back to NCHW.

    On CPU some convolutions are much faster in channels-last (oneDNN computes NHWC
    directly; PyTorch sends a float32 NCHW transposed convolution to a slow non-oneDNN
    kernel), while GroupNorm is slow on channels-last input, so the whole network in
    channels-last can be slower than NCHW. Same values, different memory layout;
    `alda bench --tune-layers` measures which layers gain."""
    conv.weight.data = conv.weight.data.contiguous(memory_format=torch.channels_last)
    conv.register_forward_pre_hook(_input_channels_last)
    conv.register_forward_hook(_output_nchw)


class Encoder(nn.Module):
    """f_theta: one 3x64x64 image in [0, 1] -> `num_latents` continuous latents."""

    def __init__(self, num_latents: int = 12, image_size: int = 64, channels: int = 3):
        super().__init__()
        widths = [channels, 32, 64, 128, 256]
        blocks: list[nn.Module] = []
        for c_in, c_out in zip(widths[:-1], widths[1:]):
            blocks += [nn.Conv2d(c_in, c_out, 4, 2, 1), GroupNorm(c_out, c_out), nn.GELU()]
        self.convs = nn.Sequential(*blocks)
        side = image_size // 16
        self.mlp = nn.Sequential(
            nn.Linear(256 * side * side, 256), nn.GELU(),
            nn.Linear(256, 256), nn.GELU(),
            nn.Linear(256, num_latents),
        )

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.convs(images).flatten(1))


class Decoder(nn.Module):
    """g_phi: latents -> per-pixel logits of a 3x64x64 image (trained with BCE)."""

    def __init__(self, num_latents: int = 12, image_size: int = 64, channels: int = 3):
        super().__init__()
        self.side = image_size // 16
        self.mlp = nn.Sequential(
            nn.Linear(num_latents, 256), nn.GELU(),
            nn.Linear(256, 256), nn.GELU(),
            nn.Linear(256, 256 * self.side * self.side), nn.GELU(),
        )
        widths = [256, 128, 64, 32, 16]
        blocks: list[nn.Module] = []
        for c_in, c_out in zip(widths[:-1], widths[1:]):
            blocks += [nn.ConvTranspose2d(c_in, c_out, 4, 2, 1), GroupNorm(c_out, c_out),
                       nn.GELU()]
        blocks.append(nn.ConvTranspose2d(16, channels, 3, 1, 1))
        self.deconvs = nn.Sequential(*blocks)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        h = self.mlp(z).view(-1, 256, self.side, self.side)
        return self.deconvs(h)


# ------------------------------------------------------------------ history encoder


class HistoryEncoder(nn.Module):
    """h_gamma: 1D CNN over the latent axis with the k frames as channels -> embedding."""

    def __init__(self, num_latents: int = 12, frame_stack: int = 3, embedding_size: int = 256):
        super().__init__()
        self.convs = nn.Sequential(
            nn.Conv1d(frame_stack, 8, 4, 2, 1), nn.GELU(),
            nn.Conv1d(8, 16, 4, 2, 2), nn.GELU(),
        )
        length = (num_latents + 2 - 4) // 2 + 1
        length = (length + 4 - 4) // 2 + 1
        self.linear = nn.Linear(16 * length, embedding_size)

    def forward(self, z_d: torch.Tensor) -> torch.Tensor:
        """z_d: (B, k, num_latents) -> (B, embedding_size)."""
        return self.linear(self.convs(z_d).flatten(1))


class Projection(nn.Module):
    """Per-head projection: Linear + LayerNorm + Tanh (one for the actor, one for the critic)."""

    def __init__(self, embedding_size: int = 256, in_features: int | None = None):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(in_features or embedding_size, embedding_size),
            nn.LayerNorm(embedding_size), nn.Tanh()
        )

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.net(h)


# ---------------------------------------------------------------------- actor/critic


def mlp(in_dim: int, hidden: int, out_dim: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(in_dim, hidden), nn.GELU(),
        nn.Linear(hidden, hidden), nn.GELU(),
        nn.Linear(hidden, out_dim),
    )


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy over the projected embedding."""

    def __init__(self, embedding_size: int, action_dim: int, hidden_dim: int = 1024,
                 log_std_min: float = -10.0, log_std_max: float = 2.0):
        super().__init__()
        self.net = mlp(embedding_size, hidden_dim, 2 * action_dim)
        self.log_std_min, self.log_std_max = log_std_min, log_std_max

    def forward(self, e: torch.Tensor, sample: bool = True
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Returns (mean action, sampled action, log-prob of the sample, log std).

        Actions are tanh-squashed into [-1, 1]; the log-prob carries the tanh Jacobian.
        """
        mu, log_std = self.net(e).chunk(2, dim=-1)
        # Squash log std smoothly into [log_std_min, log_std_max].
        log_std = torch.tanh(log_std)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (log_std + 1)
        if sample:
            noise = torch.randn_like(mu)
            pre_tanh = mu + noise * log_std.exp()
            log_prob = (-0.5 * noise.pow(2) - log_std).sum(-1, keepdim=True)
            log_prob = log_prob - 0.5 * math.log(2 * math.pi) * mu.shape[-1]
            pi = torch.tanh(pre_tanh)
            log_prob = log_prob - torch.log(F.relu(1 - pi.pow(2)) + 1e-6).sum(-1, keepdim=True)
        else:
            pi, log_prob = torch.tanh(mu), torch.zeros_like(mu[..., :1])
        return torch.tanh(mu), pi, log_prob, log_std


class Critic(nn.Module):
    """Two Q-functions (clipped double Q) over (projected embedding, action)."""

    def __init__(self, embedding_size: int, action_dim: int, hidden_dim: int = 1024):
        super().__init__()
        self.q1 = mlp(embedding_size + action_dim, hidden_dim, 1)
        self.q2 = mlp(embedding_size + action_dim, hidden_dim, 1)

    def forward(self, e: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([e, action], dim=-1)
        return self.q1(x), self.q2(x)
