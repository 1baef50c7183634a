"""The autoencoder-SAC that SAC+ALDA and its ablations share (docs/method.md): an encoder
of frames to continuous latents, a latent model between encoder and decoder (ALDA's
association, QLAE's quantisation, BioAE's rectification), a history encoder over the
frame stack's latents, the SAC core's heads, and a decoder that reconstructs the newest
frame. Each agent's representation (an `AutoencoderRepresentation`) supplies its latent
model (`make_latent`) and its loss (`autoencoder_loss`), and its config holds only the
keys that do something for it.

Forward pass (the paper's Algorithm 1): fold the frame stack into the batch, encode each
frame, apply the latent model, unfold to (B, k, L), run the history encoder, then a
per-head projection for the actor and the critic.

What trains what:
- the autoencoder loss (newest frame only) trains the encoder and decoder (AdamW) and
  whatever the agent's latent model learns through its own optimiser;
- the critic's loss: critic, critic projection, history encoder. The latent model reads
  the detached encoder output, so the critic never reaches the encoder (alda_cg: it
  does);
- the actor's loss: the embedding is detached after the history encoder; it trains the
  actor and the actor projection only.

Update order: critic, actor (every `actor_update_freq` steps), autoencoder, targets
(every `target_update_freq` steps). The authors' release steps the autoencoder before the
actor and then encodes the observation again for the actor; here the actor reads the
encoder as it was at the start of the update, so one pass of the online encoder over the
batch's unique frames serves every loss (the release's separate passes are kept as
`alda bench`'s reference computation, `SeparatePassesRepresentation` in sac_alda.py).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from alda.agents.base import fused_optimizer
from alda.agents.sac import (
    SAC,
    Heads,
    Representation,
    SACConfig,
    ShowsDecoder,
    ShowsFrameLatents,
    ShowsLatentModel,
)
from alda.config import option
from alda.networks import Decoder, Encoder, HistoryEncoder, fold_frames, unfold_latents
from alda.replay import Batch

# The conv layers of the per-frame encoder and decoder, as `speed.channels_last_layers`
# names them: four conv blocks (conv, norm, GELU) in the encoder; four transposed-conv
# blocks and the output layer in the decoder.
CONV_LAYER_NAMES = (*(f"encoder.convs.{3 * i}" for i in range(4)),
                    *(f"decoder.deconvs.{3 * i}" for i in range(5)))


@dataclass
class AutoencoderSACConfig(SACConfig):
    # Dropped settings and the value under which old runs and checkpoints still load: the
    # whole-network channels-last switch (measured slower, alda/perf/fastpath.py), and the
    # separate encoder passes, now `alda bench`'s reference computation only.
    removed_keys: ClassVar[dict[str, Any]] = {"channels_last": False,
                                              "reuse_encoder_pass": True}
    removed_reasons: ClassVar[dict[str, str]] = {
        "reuse_encoder_pass": "the release's separate encoder passes are alda bench's "
                              "reference computation only (alda/perf/bench.py)"}

    num_latents: int = option(12, "continuous latents per frame (the encoder's width)")
    encoder_lr: float = option(1e-3, "AdamW learning rate of the encoder and decoder")
    encoder_weight_decay: float = option(0.1, "AdamW weight decay of the encoder and decoder")
    reconstruction_weight: float = option(1.0, "weight of the BCE reconstruction loss")

    def validate(self) -> None:
        super().validate()
        if self.num_latents < 4:
            raise ValueError(f"impossible value for agent.num_latents: {self.num_latents}")


def psnr(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Peak signal-to-noise ratio (dB) of sigmoid(logits) against images in [0, 1]."""
    mse = (torch.sigmoid(logits.float()) - target).pow(2).flatten(1).mean(1)
    return (-10.0 * torch.log10(mse.clamp_min(1e-10))).mean()


@dataclass
class Latents:
    """One update's encoder pass: continuous latents of obs and next obs (B, k, L), no
    gradient, and of the newest obs frame with gradient (B, L), for the autoencoder
    loss."""

    batch: Batch
    z_obs: torch.Tensor
    z_next: torch.Tensor
    z_new: torch.Tensor | None  # None where an agent encodes it later (alda_cg)


class AutoencoderRepresentation(Representation):
    """The shared representation; an agent's subclass supplies its latent model
    (`make_latent`) and its loss (`autoencoder_loss`)."""

    config: AutoencoderSACConfig

    def __init__(self, obs_shape: tuple[int, ...], config: AutoencoderSACConfig):
        super().__init__(obs_shape, config)
        channels, size = obs_shape[0], obs_shape[-1]
        if channels % 3:
            raise ValueError(f"obs_shape must be (3*frame_stack, H, W), got {obs_shape}")
        self.frame_stack = channels // 3
        self.build_networks(channels, size)

    def build_networks(self, channels: int, size: int) -> None:
        """The per-frame layout: encoder and decoder of single frames, the latent model
        and the history encoder."""
        c = self.config
        self.encoder = Encoder(c.num_latents, size)
        self.decoder = Decoder(c.num_latents, size)
        self.latent = self.make_latent()
        self.history_encoder = HistoryEncoder(c.num_latents, self.frame_stack, c.embedding_size)

    def heads(self) -> Heads:
        return Heads(init=(self.encoder, self.decoder, self.history_encoder),
                     critic_trains=tuple(self.critic_trains()))

    def attach(self, agent: Any) -> None:
        """The targets of the critic's whole encoder path (encoder, latent model, history
        encoder; the core adds the critic projection), all moved with encoder_tau, then
        the autoencoder's optimiser."""
        super().attach(agent)
        self.build_targets()
        self.autoencoder_optimizer = fused_optimizer(
            torch.optim.AdamW, [*self.encoder.parameters(), *self.decoder.parameters()],
            lr=self.config.encoder_lr, weight_decay=self.config.encoder_weight_decay)

    def build_targets(self) -> None:
        self.encoder_target = copy.deepcopy(self.encoder)
        self.latent_target = copy.deepcopy(self.latent)
        self.history_encoder_target = copy.deepcopy(self.history_encoder)
        for m in (self.encoder_target, self.latent_target, self.history_encoder_target):
            m.requires_grad_(False)

    # ------------------------------------------------------------- the agent's parts
    def make_latent(self) -> nn.Module:
        """The latent model between encoder and decoder, applied per latent vector."""
        raise NotImplementedError

    def autoencoder_loss(self, batch: Batch, z_new: torch.Tensor
                         ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The representation's loss on the newest frame's latents `z_new` (with
        gradient), and its metrics."""
        raise NotImplementedError

    def representation_optimizers(self) -> list[torch.optim.Optimizer]:
        """What the autoencoder loss steps: the encoder and decoder's optimiser (ALDA adds
        the codebook's)."""
        return [self.autoencoder_optimizer]

    def critic_trains(self) -> list[nn.Parameter]:
        """What the critic's loss trains in the representation: the history encoder."""
        return list(self.history_encoder.parameters())

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"autoencoder": self.autoencoder_optimizer}

    # ------------------------------------------------------------ representation
    def embed_latents(self, z_cont: torch.Tensor, target: bool = False) -> torch.Tensor:
        """(B, k, L) continuous latents -> history embedding (B, E) via the latent model."""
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

    def observation_embedding(self, obs: torch.Tensor) -> torch.Tensor:
        return self.embed_latents(self.encode_stack(obs, compiled=False))

    # What `alda analyze` reads: the encoder's latents, the latent model, the decoder.
    def frame_latents(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encode_stack(obs, compiled=False)

    def decode_latents(self, z: torch.Tensor) -> torch.Tensor:
        logits = self.decoder(z.float())[:, -3:]  # a whole-stack decoder: the newest frame
        return (torch.sigmoid(logits) * 255).round().byte()

    def encode(self, batch: Batch) -> Latents:
        """One online encoder pass over the batch's unique frames: the k-1 older obs
        frames and the next frame carry no gradient; the newest obs frame is encoded
        once, with gradient."""
        k, b = self.frame_stack, batch.obs.shape[0]
        frames = batch.obs.view(b, k, 3, *batch.obs.shape[-2:])
        with torch.no_grad():
            old = torch.cat([frames[:, :-1].reshape(-1, 3, *frames.shape[-2:]),
                             batch.next_frame])
            z_old = self.fast.encode(self.encoder, old)
        z_new = self.fast.encode(self.encoder, frames[:, -1])
        z_prev = z_old[: b * (k - 1)].view(b, k - 1, -1)
        z_obs = torch.cat([z_prev, z_new.detach()[:, None]], dim=1)
        z_next = torch.cat([z_obs[:, 1:], z_old[b * (k - 1):, None]], dim=1)
        return Latents(batch, z_obs, z_next, z_new)

    def critic_embedding(self, encoded: Latents) -> torch.Tensor:
        return self.embed_latents(encoded.z_obs)

    def actor_embedding(self, encoded: Latents) -> torch.Tensor:
        return self.embed_latents(encoded.z_obs)  # the core detaches it

    def next_embedding(self, encoded: Latents) -> torch.Tensor:
        return self.embed_latents(encoded.z_next)

    def target_embedding(self, encoded: Latents) -> torch.Tensor:
        return self.embed_latents(self.encode_stack(encoded.batch.next_obs, target=True),
                                  target=True)

    def targets(self) -> list[tuple[nn.Module, nn.Module]]:
        return [(self.encoder, self.encoder_target), (self.latent, self.latent_target),
                (self.history_encoder, self.history_encoder_target)]

    def reconstruction_target(self, batch: Batch) -> torch.Tensor:
        """What the decoder reconstructs: the newest frame of each stack."""
        return batch.obs[:, -3:]

    def update(self, batch: Batch, encoded: Latents, step: int) -> dict[str, torch.Tensor]:
        loss, metrics = self.autoencoder_loss(batch, encoded.z_new)
        optimizers = self.representation_optimizers()
        # As in the release: the critic's gradient on the codebook is cleared here, so
        # without ALDA's quantisation term the codebook keeps its initial values.
        for opt in optimizers:
            opt.zero_grad(set_to_none=True)
        loss.backward()
        for opt in optimizers:
            opt.step()
        return metrics


class AutoencoderSAC(ShowsFrameLatents, ShowsLatentModel, ShowsDecoder, SAC):
    """The SAC core over an autoencoder representation; not registered itself."""

    config: AutoencoderSACConfig
    conv_stacks = ("encoder", "decoder")
    tiny_settings = ("env.image_size=32", "agent.hidden_dim=16", "agent.embedding_size=16")
