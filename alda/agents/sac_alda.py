"""SAC + ALDA, the paper's agent (SPEC.md section 1), in one file.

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
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
from torch.nn import functional as F

from alda.agents.base import Agent, Batch, frozen, fused_optimizer, soft_update
from alda.latent import AssociativeLatent
from alda.networks import (
    Actor,
    Critic,
    Decoder,
    Encoder,
    HistoryEncoder,
    Projection,
    conv_layers,
    fold_frames,
    run_in_channels_last,
    unfold_latents,
    weight_init,
)

# SACALDA.conv_layers() names: four conv blocks (conv, norm, GELU) in the encoder; four
# transposed-conv blocks and the output layer in the decoder.
CONV_LAYER_NAMES = (*(f"encoder.convs.{3 * i}" for i in range(4)),
                    *(f"decoder.deconvs.{3 * i}" for i in range(5)))


@dataclass
class ALDAConfig:
    num_latents: int = 12
    values_per_latent: int = 12
    beta: float = 100.0
    embedding_size: int = 256
    hidden_dim: int = 1024
    # SAC
    discount: float = 0.99
    actor_lr: float = 1e-3
    actor_beta1: float = 0.9
    critic_lr: float = 1e-3
    critic_beta1: float = 0.9
    alpha_lr: float = 1e-4
    alpha_beta1: float = 0.5
    init_temperature: float = 0.1
    log_std_min: float = -10.0
    log_std_max: float = 2.0
    actor_update_freq: int = 2
    target_update_freq: int = 2
    critic_tau: float = 0.01
    encoder_tau: float = 0.05
    # ALDA
    encoder_lr: float = 1e-3
    encoder_weight_decay: float = 0.1
    latent_lr: float = 1e-3
    reconstruction_weight: float = 1.0
    commitment_weight: float = 0.01
    quantization_weight: float = 0.0
    # Speed switches (same mathematics)
    reuse_encoder_pass: bool = True
    precision: Literal["fp32", "bf16"] = "fp32"
    channels_last: bool = False
    # Conv layers run in channels-last inside the NCHW encoder/decoder, by module name
    # ("encoder.convs.0", "decoder.deconvs.9", ...); `alda bench --tune-layers` says which
    # gain on a machine. Ignored when channels_last is on (everything is NHWC then).
    channels_last_layers: list[str] = field(default_factory=list)
    # torch.compile of the encoder/decoder stacks in update(): "off", "default", or
    # "reduce-overhead" (adds CUDA graphs on a GPU). The first updates pay the compilation.
    compile: Literal["off", "default", "reduce-overhead"] = "off"

    def validate(self) -> None:
        checks = {
            "num_latents": self.num_latents >= 4,
            "values_per_latent": self.values_per_latent >= 1,
            "beta": self.beta > 0,
            "discount": 0 <= self.discount <= 1,
            "critic_tau": 0 < self.critic_tau <= 1,
            "encoder_tau": 0 < self.encoder_tau <= 1,
            "actor_update_freq": self.actor_update_freq >= 1,
            "target_update_freq": self.target_update_freq >= 1,
            "init_temperature": self.init_temperature > 0,
            "log_std_max": self.log_std_max > self.log_std_min,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"impossible value for agent.{bad[0]}: {getattr(self, bad[0])}")
        unknown = [n for n in self.channels_last_layers if n not in CONV_LAYER_NAMES]
        if unknown:
            raise ValueError(f"agent.channels_last_layers: unknown layer {unknown[0]!r}; "
                             f"accepted: {', '.join(CONV_LAYER_NAMES)}")


def soft_td_target(reward: torch.Tensor, not_done: torch.Tensor, discount: float,
                   target_q1: torch.Tensor, target_q2: torch.Tensor, alpha: torch.Tensor,
                   next_log_pi: torch.Tensor) -> torch.Tensor:
    """y = r + not_done * discount * (min(Q1', Q2') - alpha * log pi(a'|s')).

    `not_done` is 0 only at true terminations; a time-limit end bootstraps."""
    return reward + not_done * discount * (torch.min(target_q1, target_q2) - alpha * next_log_pi)


def psnr(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Peak signal-to-noise ratio (dB) of sigmoid(logits) against images in [0, 1]."""
    mse = (torch.sigmoid(logits.float()) - target).pow(2).flatten(1).mean(1)
    return (-10.0 * torch.log10(mse.clamp_min(1e-10))).mean()


class SACALDA(Agent):
    name = "alda"
    config_class = ALDAConfig

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int,
                 config: ALDAConfig | None = None):
        config = config or ALDAConfig()
        super().__init__(obs_shape, action_dim, config)
        c = config
        channels, size = obs_shape[0], obs_shape[-1]
        if channels % 3:
            raise ValueError(f"obs_shape must be (3*frame_stack, H, W), got {obs_shape}")
        self.frame_stack = channels // 3

        self.encoder = Encoder(c.num_latents, size)
        self.decoder = Decoder(c.num_latents, size)
        self.latent = AssociativeLatent(c.num_latents, c.values_per_latent, c.beta)
        self.history_encoder = HistoryEncoder(c.num_latents, self.frame_stack, c.embedding_size)
        self.actor_projection = Projection(c.embedding_size)
        self.critic_projection = Projection(c.embedding_size)
        self.actor = Actor(c.embedding_size, action_dim, c.hidden_dim, c.log_std_min, c.log_std_max)
        self.critic = Critic(c.embedding_size, action_dim, c.hidden_dim)
        # The history encoder's Linear is orthogonal too; its Conv1d layers keep PyTorch's
        # defaults (weight_init leaves Conv1d alone).
        for m in (self.encoder, self.decoder, self.history_encoder, self.actor_projection,
                  self.critic_projection, self.actor, self.critic):
            m.apply(weight_init)
        if c.channels_last:  # conv weights in NHWC too, so oneDNN/cuDNN need no reorders
            self.encoder.to(memory_format=torch.channels_last)
            self.decoder.to(memory_format=torch.channels_last)
        else:
            convs = self.conv_layers()
            for name in c.channels_last_layers:
                run_in_channels_last(convs[name])

        # Targets: the critic's Qs (tau 0.01) and the critic's whole encoder path
        # (encoder, latent model, history encoder, critic projection; tau 0.05).
        self.encoder_target = copy.deepcopy(self.encoder)
        self.latent_target = copy.deepcopy(self.latent)
        self.history_encoder_target = copy.deepcopy(self.history_encoder)
        self.critic_projection_target = copy.deepcopy(self.critic_projection)
        self.critic_target = copy.deepcopy(self.critic)
        for m in self._targets():
            m.requires_grad_(False)

        self.log_alpha = torch.nn.Parameter(torch.tensor(math.log(c.init_temperature)))
        self.target_entropy = -float(action_dim)

        adam, adamw = torch.optim.Adam, torch.optim.AdamW
        self.critic_optimizer = fused_optimizer(
            adam, [*self.critic.parameters(), *self.critic_projection.parameters(),
             *self.history_encoder.parameters()], lr=c.critic_lr, betas=(c.critic_beta1, 0.999))
        self.actor_optimizer = fused_optimizer(
            adam, [*self.actor.parameters(), *self.actor_projection.parameters()],
            lr=c.actor_lr, betas=(c.actor_beta1, 0.999))
        self.autoencoder_optimizer = fused_optimizer(
            adamw, [*self.encoder.parameters(), *self.decoder.parameters()],
            lr=c.encoder_lr, weight_decay=c.encoder_weight_decay)
        self.latent_optimizer = fused_optimizer(adam, self.latent.parameters(), lr=c.latent_lr)
        self.alpha_optimizer = fused_optimizer(adam, [self.log_alpha], lr=c.alpha_lr,
                                               betas=(c.alpha_beta1, 0.999))
        # Compiled views of the conv stacks, built on first use by update() (act() stays
        # eager: batch 1 would only add graphs). A plain dict keeps them out of the module
        # tree, so parameters, state_dict and checkpoints are the same with and without.
        self._compiled: dict[int, torch.nn.Module] = {}

    # ------------------------------------------------------------------ helpers
    def conv_layers(self) -> dict[str, torch.nn.Module]:
        """The online encoder's and decoder's convolutions, by name ("encoder.convs.0")."""
        return {f"{part}.{name}": m for part in ("encoder", "decoder")
                for name, m in conv_layers(getattr(self, part)).items()}

    def _targets(self) -> tuple[torch.nn.Module, ...]:
        return (self.encoder_target, self.latent_target, self.history_encoder_target,
                self.critic_projection_target, self.critic_target)

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"critic": self.critic_optimizer, "actor": self.actor_optimizer,
                "autoencoder": self.autoencoder_optimizer, "latent": self.latent_optimizer,
                "alpha": self.alpha_optimizer}

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp()

    def _autocast(self):
        return torch.autocast(self.device.type, dtype=torch.bfloat16,
                              enabled=self.config.precision == "bf16")

    def _images(self, frames: torch.Tensor, dtype: torch.dtype = torch.float32
                ) -> torch.Tensor:
        """uint8 (N, 3, H, W) -> float in [0, 1], in the configured memory format."""
        x = frames.to(dtype).div_(255.0)
        if self.config.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return x

    def _fast(self, module: torch.nn.Module) -> torch.nn.Module:
        """The module itself, or its torch.compile'd view when `compile` is on."""
        mode = self.config.compile
        if mode == "off":
            return module
        if id(module) not in self._compiled:
            self._compiled[id(module)] = torch.compile(module, mode=mode, dynamic=False)
        return self._compiled[id(module)]

    def _encode(self, encoder: torch.nn.Module, frames: torch.Tensor,
                compiled: bool = True) -> torch.Tensor:
        net = self._fast(encoder) if compiled else encoder
        # In bf16 the pixels go straight to bfloat16 (k/255 rounds the same as via fp32).
        dtype = torch.bfloat16 if self.config.precision == "bf16" else torch.float32
        with self._autocast():
            return net(self._images(frames, dtype)).float()

    def embed(self, z_cont: torch.Tensor, target: bool = False) -> torch.Tensor:
        """(B, k, L) continuous latents -> history embedding (B, E) via the association."""
        latent = self.latent_target if target else self.latent
        history = self.history_encoder_target if target else self.history_encoder
        return history(latent(z_cont))

    def encode_stack(self, obs: torch.Tensor, target: bool = False,
                     compiled: bool = True) -> torch.Tensor:
        """uint8 stacks (B, 3k, H, W) -> continuous latents (B, k, L), frames folded into
        the batch."""
        encoder = self.encoder_target if target else self.encoder
        return unfold_latents(self._encode(encoder, fold_frames(obs), compiled), self.frame_stack)

    # ---------------------------------------------------------------------- act
    @torch.no_grad()
    def act(self, obs: np.ndarray, sample: bool) -> np.ndarray:
        single = obs.ndim == 3
        x = torch.as_tensor(obs[None] if single else obs, device=self.device)
        h = self.embed(self.encode_stack(x, compiled=False))
        mu, pi, _, _ = self.actor(self.actor_projection(h), sample=sample)
        a = (pi if sample else mu).cpu().numpy()
        return a[0] if single else a

    # ------------------------------------------------------------------- update
    def _latents(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Continuous latents of obs and next obs (both (B, k, L), no gradient), and of the
        newest obs frame with gradient (B, L) for the ALDA loss."""
        k, b = self.frame_stack, batch.obs.shape[0]
        frames = batch.obs.view(b, k, 3, *batch.obs.shape[-2:])
        if self.config.reuse_encoder_pass:
            # Unique frames only: the k-1 older obs frames and the next frame carry no
            # gradient; the newest obs frame is encoded once, with gradient.
            with torch.no_grad():
                old = torch.cat([frames[:, :-1].reshape(-1, 3, *frames.shape[-2:]),
                                 batch.next_frame])
                z_old = self._encode(self.encoder, old)
            z_new = self._encode(self.encoder, frames[:, -1])
            z_prev = z_old[: b * (k - 1)].view(b, k - 1, -1)
            z_obs = torch.cat([z_prev, z_new.detach()[:, None]], dim=1)
            z_next = torch.cat([z_obs[:, 1:], z_old[b * (k - 1):, None]], dim=1)
        else:
            # Straightforward: each use encodes its whole stack again.
            with torch.no_grad():
                z_obs = self.encode_stack(batch.obs)
                z_next = self.encode_stack(batch.next_obs)
            z_new = self._encode(self.encoder, frames[:, -1])
        return z_obs, z_next, z_new

    def critic_loss(self, batch: Batch, z_obs: torch.Tensor, z_next: torch.Tensor
                    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        with torch.no_grad():
            _, next_pi, next_log_pi, _ = self.actor(self.actor_projection(self.embed(z_next)))
            z_next_target = self.encode_stack(batch.next_obs, target=True)
            e_target = self.critic_projection_target(self.embed(z_next_target, target=True))
            tq1, tq2 = self.critic_target(e_target, next_pi)
            target_q = soft_td_target(batch.reward, batch.not_done, self.config.discount,
                                      tq1, tq2, self.alpha.detach(), next_log_pi)
        q1, q2 = self.critic(self.critic_projection(self.embed(z_obs)), batch.action)
        loss = F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
        return loss, {"critic_loss": loss, "q1": q1.mean(), "q2": q2.mean(),
                      "target_q": target_q.mean()}

    def actor_loss(self, z_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, dict]:
        h = self.embed(z_obs).detach()  # the actor does not train the history encoder
        _, pi, log_pi, log_std = self.actor(self.actor_projection(h))
        with frozen(self.critic, self.critic_projection):
            q1, q2 = self.critic(self.critic_projection(h), pi)
        loss = (self.alpha.detach() * log_pi - torch.min(q1, q2)).mean()
        alpha_loss = (self.alpha * (-log_pi - self.target_entropy).detach()).mean()
        gauss_entropy = 0.5 * log_std.shape[1] * (1.0 + math.log(2 * math.pi)) + log_std.sum(-1)
        return loss, alpha_loss, {"actor_loss": loss, "alpha_loss": alpha_loss,
                                  "entropy": -log_pi.mean(),
                                  "gaussian_entropy": gauss_entropy.mean()}

    def alda_loss(self, batch: Batch, z_new: torch.Tensor) -> tuple[torch.Tensor, dict]:
        c = self.config
        target = self._images(batch.obs[:, -3:])
        z_d = self.latent(z_new)
        commitment = (z_new - z_d.detach()).pow(2).mean(-1).mean()
        with self._autocast():
            logits = self._fast(self.decoder)(self.latent.straight_through(z_new, z_d))
        bce = F.binary_cross_entropy_with_logits(logits.float(), target)
        loss = c.reconstruction_weight * bce + c.commitment_weight * commitment
        metrics = {"alda_loss": loss, "bce": bce, "commitment": commitment,
                   "psnr": psnr(logits.detach(), target)}
        if c.quantization_weight > 0:
            quantization = (z_new.detach() - z_d).pow(2).mean(-1).mean()
            loss = loss + c.quantization_weight * quantization
            metrics["quantization"] = quantization
        return loss, metrics

    def update(self, batch: Batch, step: int) -> dict[str, float]:
        c = self.config
        batch = batch.to(self.device)
        z_obs, z_next, z_new = self._latents(batch)
        metrics: dict[str, torch.Tensor] = {}

        critic_loss, m = self.critic_loss(batch, z_obs, z_next)
        metrics.update(m)
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optimizer.step()

        if step % c.actor_update_freq == 0:
            if not c.reuse_encoder_pass:
                with torch.no_grad():
                    z_obs = self.encode_stack(batch.obs)
            actor_loss, alpha_loss, m = self.actor_loss(z_obs)
            metrics.update(m)
            self.actor_optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_optimizer.step()
            self.alpha_optimizer.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_optimizer.step()

        alda_loss, m = self.alda_loss(batch, z_new)
        metrics.update(m)
        self.autoencoder_optimizer.zero_grad(set_to_none=True)
        # As in the release: the critic's gradient on the codebook is cleared here, so
        # without the quantisation term the codebook keeps its initial values.
        self.latent_optimizer.zero_grad(set_to_none=True)
        alda_loss.backward()
        self.autoencoder_optimizer.step()
        self.latent_optimizer.step()

        if step % c.target_update_freq == 0:
            self.update_targets()
        metrics["alpha"] = self.alpha.detach()
        return {k: float(v.detach()) for k, v in metrics.items()}

    def update_targets(self) -> None:
        c = self.config
        soft_update(self.critic, self.critic_target, c.critic_tau)
        for net, target in ((self.encoder, self.encoder_target), (self.latent, self.latent_target),
                            (self.history_encoder, self.history_encoder_target),
                            (self.critic_projection, self.critic_projection_target)):
            soft_update(net, target, c.encoder_tau)
