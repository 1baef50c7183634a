"""SAC + ALDA, the paper's agent (docs/method.md), in one file: the SAC core of
`alda/agents/sac.py` over the associative latent representation.

Forward pass (Algorithm 1): fold the frame stack into the batch, encode each frame to 12
continuous latents, associate them with the codebook, unfold to (B, k, 12), run the
history encoder, then a per-head projection for the actor and the critic.

What trains what:
- ALDA loss (newest frame only): BCE reconstruction + 0.01 commitment (+ optional
  quantisation) trains the encoder and decoder (AdamW, weight decay 0.1) and, only with
  the quantisation term, the codebook.
- Critic loss: critic, critic projection, history encoder. The association reads the
  detached encoder output, so it never reaches the encoder.
- Actor loss: the embedding is detached after the history encoder; it trains the actor
  and the actor projection only.

Update order: critic, actor (every `actor_update_freq` steps), ALDA, targets (every
`target_update_freq` steps). The authors' release steps ALDA before the actor and then
re-encodes the observation for the actor; here the actor reads the encoder as it was at
the start of the update, so one pass of the online encoder over the batch's unique
frames serves every loss (`reuse_encoder_pass`). Set it to false for the straightforward
separate passes (same order, same numbers, more work).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import torch
from torch.nn import functional as F

from alda.agents.base import fused_optimizer
from alda.agents.sac import SAC, SACConfig
from alda.config import option
from alda.fastpath import FastPath
from alda.latent import AssociativeLatent
from alda.networks import (
    Decoder,
    Encoder,
    HistoryEncoder,
    conv_layers,
    fold_frames,
    run_in_channels_last,
    unfold_latents,
)
from alda.replay import Batch

# SACALDA.conv_layers() names: four conv blocks (conv, norm, GELU) in the encoder; four
# transposed-conv blocks and the output layer in the decoder.
CONV_LAYER_NAMES = (*(f"encoder.convs.{3 * i}" for i in range(4)),
                    *(f"decoder.deconvs.{3 * i}" for i in range(5)))


@dataclass
class ALDAConfig(SACConfig):
    # Dropped settings and the value under which old runs and checkpoints still load: the
    # whole-network channels-last switch (measured slower, alda/fastpath.py).
    removed_keys: ClassVar[dict[str, Any]] = {"channels_last": False}

    num_latents: int = option(12, "continuous latents per frame (the encoder's width)")
    values_per_latent: int = option(12, "codebook values per latent")
    beta: float = option(100.0, "inverse temperature of the association's softmax")
    encoder_lr: float = option(1e-3, "AdamW learning rate of the encoder and decoder")
    encoder_weight_decay: float = option(0.1, "AdamW weight decay of the encoder and decoder")
    latent_lr: float = option(1e-3, "Adam learning rate of the codebook")
    reconstruction_weight: float = option(1.0, "weight of the BCE reconstruction loss")
    commitment_weight: float = option(0.01, "weight of the commitment loss |z - sg(z_d)|^2")
    quantization_weight: float = option(0.0, "weight of the quantisation loss "
                                        "|sg(z) - z_d|^2 (0: the codebook stays fixed)")
    # Speed switches (same mathematics; alda/fastpath.py, docs/benchmarks.md)
    reuse_encoder_pass: bool = option(True, "one online encoder pass serves every loss "
                                      "(false: the release's separate passes, same numbers)")
    precision: Literal["fp32", "bf16", "auto"] = option(
        "fp32", "encoder/decoder precision (bf16: bfloat16 autocast; auto: bf16 where the "
        "CPU or GPU computes it natively, else fp32)")
    channels_last_layers: list[str] = option([], "conv layers run in NHWC inside the NCHW "
                                             "stacks (alda bench --tune-layers says which)")
    compile: Literal["off", "default", "reduce-overhead"] = option(
        "off", "torch.compile of the encoder/decoder in updates (reduce-overhead: CUDA graphs)")

    def validate(self) -> None:
        super().validate()
        checks = {"num_latents": self.num_latents >= 4,
                  "values_per_latent": self.values_per_latent >= 1, "beta": self.beta > 0}
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"impossible value for agent.{bad[0]}: {getattr(self, bad[0])}")
        unknown = [n for n in self.channels_last_layers if n not in CONV_LAYER_NAMES]
        if unknown:
            raise ValueError(f"agent.channels_last_layers: unknown layer {unknown[0]!r}; "
                             f"accepted: {', '.join(CONV_LAYER_NAMES)}")


def psnr(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Peak signal-to-noise ratio (dB) of sigmoid(logits) against images in [0, 1]."""
    mse = (torch.sigmoid(logits.float()) - target).pow(2).flatten(1).mean(1)
    return (-10.0 * torch.log10(mse.clamp_min(1e-10))).mean()


@dataclass
class Latents:
    """One update's encoder pass: continuous latents of obs and next obs (B, k, L), no
    gradient, and of the newest obs frame with gradient (B, L), for the ALDA loss."""

    batch: Batch
    z_obs: torch.Tensor
    z_next: torch.Tensor
    z_new: torch.Tensor | None  # None where an agent encodes it later (alda_cg)


class SACALDA(SAC):
    name = "alda"
    config_class = ALDAConfig
    config: ALDAConfig

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int,
                 config: ALDAConfig | None = None):
        config = config or ALDAConfig()
        super().__init__(obs_shape, action_dim, config)
        c = config
        channels, size = obs_shape[0], obs_shape[-1]
        if channels % 3:
            raise ValueError(f"obs_shape must be (3*frame_stack, H, W), got {obs_shape}")
        self.frame_stack = channels // 3
        self.fast = FastPath(c.precision, c.compile)

        self.encoder = Encoder(c.num_latents, size)
        self.decoder = Decoder(c.num_latents, size)
        self.latent = self.make_latent()
        self.history_encoder = HistoryEncoder(c.num_latents, self.frame_stack, c.embedding_size)
        # The critic trains the history encoder (and sends gradient to the codebook, which
        # the ALDA step clears); the association reads a detached encoder output, so the
        # critic never reaches the encoder.
        self.build_sac(init=(self.encoder, self.decoder, self.history_encoder),
                       critic_trains=self.critic_trains())
        convs = self.conv_layers()
        for name in c.channels_last_layers:
            run_in_channels_last(convs[name])

        # Targets of the critic's whole encoder path (encoder, latent model, history
        # encoder; the core adds the critic projection), all with encoder_tau.
        self.encoder_target = copy.deepcopy(self.encoder)
        self.latent_target = copy.deepcopy(self.latent)
        self.history_encoder_target = copy.deepcopy(self.history_encoder)
        for m in (self.encoder_target, self.latent_target, self.history_encoder_target):
            m.requires_grad_(False)

        self.autoencoder_optimizer = fused_optimizer(
            torch.optim.AdamW, [*self.encoder.parameters(), *self.decoder.parameters()],
            lr=c.encoder_lr, weight_decay=c.encoder_weight_decay)
        # A latent model without parameters (BioAE's rectification) has no optimiser.
        latent_params = list(self.latent.parameters())
        self.latent_optimizer = fused_optimizer(torch.optim.Adam, latent_params,
                                                lr=c.latent_lr) if latent_params else None

    def make_latent(self) -> torch.nn.Module:
        """The latent model between encoder and decoder: ALDA's association."""
        c = self.config
        return AssociativeLatent(c.num_latents, c.values_per_latent, c.beta)

    def critic_trains(self) -> list[torch.nn.Parameter]:
        """What the critic's loss trains in the representation: the history encoder."""
        return list(self.history_encoder.parameters())

    def conv_layers(self) -> dict[str, torch.nn.Module]:
        """The online encoder's and decoder's convolutions, by name ("encoder.convs.0")."""
        return {f"{part}.{name}": m for part in ("encoder", "decoder")
                for name, m in conv_layers(getattr(self, part)).items()}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        latent = {"latent": self.latent_optimizer} if self.latent_optimizer is not None else {}
        return {**self.sac_optimizers(), "autoencoder": self.autoencoder_optimizer, **latent}

    # ------------------------------------------------------------ representation
    def embed_latents(self, z_cont: torch.Tensor, target: bool = False) -> torch.Tensor:
        """(B, k, L) continuous latents -> history embedding (B, E) via the association."""
        latent = self.latent_target if target else self.latent
        history = self.history_encoder_target if target else self.history_encoder
        return history(latent(z_cont))

    def encode_stack(self, obs: torch.Tensor, target: bool = False,
                     compiled: bool = True) -> torch.Tensor:
        """uint8 stacks (B, 3k, H, W) -> continuous latents (B, k, L), frames folded into
        the batch."""
        encoder = self.encoder_target if target else self.encoder
        return unfold_latents(self.fast.encode(encoder, fold_frames(obs), compiled),
                              self.frame_stack)

    def embed_observation(self, obs: torch.Tensor) -> torch.Tensor:
        return self.embed_latents(self.encode_stack(obs, compiled=False))

    # What `alda analyze` reads: the encoder's latents, the association, the decoder.
    def frame_latents(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encode_stack(obs, compiled=False)

    def latent_model(self) -> torch.nn.Module:
        return self.latent

    def decode_latents(self, z: torch.Tensor) -> torch.Tensor:
        logits = self.decoder(z.float())[:, -3:]  # a whole-stack decoder: the newest frame
        return (torch.sigmoid(logits) * 255).round().byte()

    def encode(self, batch: Batch) -> Latents:
        k, b = self.frame_stack, batch.obs.shape[0]
        frames = batch.obs.view(b, k, 3, *batch.obs.shape[-2:])
        if self.config.reuse_encoder_pass:
            # Unique frames only: the k-1 older obs frames and the next frame carry no
            # gradient; the newest obs frame is encoded once, with gradient.
            with torch.no_grad():
                old = torch.cat([frames[:, :-1].reshape(-1, 3, *frames.shape[-2:]),
                                 batch.next_frame])
                z_old = self.fast.encode(self.encoder, old)
            z_new = self.fast.encode(self.encoder, frames[:, -1])
            z_prev = z_old[: b * (k - 1)].view(b, k - 1, -1)
            z_obs = torch.cat([z_prev, z_new.detach()[:, None]], dim=1)
            z_next = torch.cat([z_obs[:, 1:], z_old[b * (k - 1):, None]], dim=1)
        else:
            # Straightforward: each use encodes its whole stack again.
            with torch.no_grad():
                z_obs = self.encode_stack(batch.obs)
                z_next = self.encode_stack(batch.next_obs)
            z_new = self.fast.encode(self.encoder, frames[:, -1])
        return Latents(batch, z_obs, z_next, z_new)

    def embed(self, encoded: Latents, role: str) -> torch.Tensor:
        if role == "target":
            return self.embed_latents(self.encode_stack(encoded.batch.next_obs, target=True),
                                      target=True)
        if role == "next":
            return self.embed_latents(encoded.z_next)
        if role == "actor" and not self.config.reuse_encoder_pass:
            with torch.no_grad():  # the release encodes the stack again for the actor
                return self.embed_latents(self.encode_stack(encoded.batch.obs))
        return self.embed_latents(encoded.z_obs)  # "critic", "actor"

    def representation_targets(self) -> list[tuple[torch.nn.Module, torch.nn.Module]]:
        return [(self.encoder, self.encoder_target), (self.latent, self.latent_target),
                (self.history_encoder, self.history_encoder_target)]

    # ---------------------------------------------------------------- ALDA loss
    def reconstruction_target(self, batch: Batch) -> torch.Tensor:
        """What the decoder reconstructs: the newest frame of each stack."""
        return batch.obs[:, -3:]

    def alda_loss(self, batch: Batch, z_new: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """Reconstruction of the newest frame through the association (straight-through
        to the encoder) plus commitment; optionally quantisation (trains the codebook)."""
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

    def update_representation(self, batch: Batch, encoded: Latents, step: int
                              ) -> dict[str, torch.Tensor]:
        alda_loss, metrics = self.alda_loss(batch, encoded.z_new)
        self.autoencoder_optimizer.zero_grad(set_to_none=True)
        # As in the release: the critic's gradient on the codebook is cleared here, so
        # without the quantisation term the codebook keeps its initial values.
        if self.latent_optimizer is not None:
            self.latent_optimizer.zero_grad(set_to_none=True)
        alda_loss.backward()
        self.autoencoder_optimizer.step()
        if self.latent_optimizer is not None:
            self.latent_optimizer.step()
        return metrics
