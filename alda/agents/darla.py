"""DARLA (Higgins et al. 2017, "DARLA: Improving Zero-Shot Transfer in Reinforcement
Learning"), the paper's two-stage disentanglement baseline, on the shared SAC core.

Stage 1: the run's seed phase collects frames with random actions, and the pre-training
phase trains DARLA's vision on single frames sampled from them. With
`reconstruction: dae` (DARLA's beta-VAE_DAE, the presets' setting) it first trains a
denoising autoencoder (masking noise; alda/agents/darla_dae.py) for `dae_updates`
updates, then, with the DAE frozen, the beta-VAE for `vae_updates`: the squared L2
distance between the DAE's code J(x) of the frame and J(x_hat) of the beta-VAE's
reconstruction, plus beta times the KL divergence of the posterior N(mu, sigma) from
N(0, I). J is the DAE's bottleneck or a convolution's map (`dae_features`; darla_dae.py
says why). With `reconstruction:
pixel`, the beta-VAE alone with a Bernoulli pixel likelihood (the beta-VAE paper's
loss), what every DARLA run before the DAE target was (an old config, without the key,
reads as `pixel`: the dataclass default stays `pixel`; the presets set `dae`).
Stage 2: SAC on the frozen encoder's posterior means, one per frame of the stack,
concatenated; no loss reaches the encoder again. Both stages are phases of one run
directory: the frames are the replay buffer and the networks are part of the agent, so
both are in every checkpoint, and the phase checkpoints itself every
`vae_checkpoint_every` updates (a run killed in stage 1 resumes there, in the DAE's part
or the beta-VAE's).

The encoder is the beta-VAE paper's image network (four 4x4 stride-2 convolutions of 32
and 64 filters, a 256 unit layer) at 64x64; the DAE has the same convolutions and a
100-unit code.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import torch
from torch import nn
from torch.nn import functional as F

from alda.agents.base import frozen, fused_optimizer
from alda.agents.darla_dae import (
    DAEFeatures,
    DenoisingAutoencoder,
    beta_vae_dae_loss,
    dae_loss,
    mask_pixels,
)
from alda.agents.sac import (
    SAC,
    Heads,
    Representation,
    SACConfig,
    ShowsDecoder,
    ShowsFrameLatents,
)
from alda.config import option
from alda.errors import AldaError
from alda.replay import Batch, ReplayBuffer
from alda.run.checkpoint_files import load_checkpoint


class FrameDecoder(nn.Module):
    """A latent -> a frame's Bernoulli logits (3, 64, 64): the encoder mirrored."""

    def __init__(self, side: int, latent_dim: int, hidden: int):
        super().__init__()
        self.side = side
        self.fc = nn.Sequential(nn.Linear(latent_dim, hidden), nn.ReLU(),
                                nn.Linear(hidden, 64 * side ** 2), nn.ReLU())
        self.convs = nn.Sequential(
            nn.ConvTranspose2d(64, 64, 4, 2, 1), nn.ReLU(),
            nn.ConvTranspose2d(64, 32, 4, 2, 1), nn.ReLU(),
            nn.ConvTranspose2d(32, 32, 4, 2, 1), nn.ReLU(),
            nn.ConvTranspose2d(32, 3, 4, 2, 1))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.convs(self.fc(z).view(-1, 64, self.side, self.side))


class BetaVAE(nn.Module):
    """`encoder`: a frame (3, H, W) in [0, 1] -> posterior mean and log-variance
    (latent_dim each, concatenated); `decoder`: a latent -> the frame's Bernoulli logits."""

    def __init__(self, image_size: int = 64, latent_dim: int = 32, hidden: int = 256):
        super().__init__()
        if image_size % 16:
            raise AldaError(f"DARLA's beta-VAE needs frames whose side is a multiple of 16 "
                            f"(four stride-2 convolutions): env.image_size={image_size}")
        side = image_size // 16
        self.latent_dim = latent_dim
        self.encoder = nn.Sequential(
            nn.Conv2d(3, 32, 4, 2, 1), nn.ReLU(), nn.Conv2d(32, 32, 4, 2, 1), nn.ReLU(),
            nn.Conv2d(32, 64, 4, 2, 1), nn.ReLU(), nn.Conv2d(64, 64, 4, 2, 1), nn.ReLU(),
            nn.Flatten(), nn.Linear(64 * side ** 2, hidden), nn.ReLU(),
            nn.Linear(hidden, 2 * latent_dim))
        self.decoder = FrameDecoder(side, latent_dim, hidden)


def kl_to_standard_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, exp(logvar)) || N(0, I)) per sample, summed over latents."""
    return 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar).sum(-1)


def beta_vae_loss(frames: torch.Tensor, logits: torch.Tensor, mu: torch.Tensor,
                  logvar: torch.Tensor, beta: float) -> tuple[torch.Tensor, dict]:
    """Negative ELBO with the KL weighted by beta, per frame (mean over the batch):
    Bernoulli reconstruction summed over pixels + beta * KL."""
    reconstruction = F.binary_cross_entropy_with_logits(logits, frames, reduction="none")
    reconstruction = reconstruction.flatten(1).sum(-1).mean()
    kl = kl_to_standard_normal(mu, logvar).mean()
    loss = reconstruction + beta * kl
    return loss, {"vae_loss": loss, "reconstruction": reconstruction, "kl": kl}


@dataclass
class DARLAConfig(SACConfig):
    latent_dim: int = option(32, "beta-VAE latents per frame")
    beta: float = option(4.0, "weight of the KL term (beta > 1 presses for disentangling)")
    vae_hidden: int = option(256, "width of the beta-VAE's fully connected layer")
    vae_lr: float = option(1e-4, "Adam learning rate of the beta-VAE")
    vae_batch_size: int = option(64, "frames per beta-VAE update")
    vae_updates: int | None = option(
        None, "beta-VAE updates of stage 1 (null: 64 passes over the seed phase's frames, "
        "train.seed_steps x 64 / vae_batch_size, the ratio of the paper-scale preset's "
        "50,000 updates on 50,000 frames)")
    vae_checkpoint_every: int = option(5_000, "stage-1 updates between checkpoints (0: "
                                       "only when stopped)")
    vae_from: str | None = option(None, "a DARLA checkpoint whose beta-VAE to use: stage 1 "
                                  "is then skipped (vae_updates must be 0)")
    reconstruction: Literal["dae", "pixel"] = option(
        "pixel", "the beta-VAE's reconstruction target: dae (DARLA's beta-VAE_DAE: squared "
        "L2 between the frozen DAE's codes of the frame and of its reconstruction; the "
        "presets' setting) or pixel (Bernoulli pixel likelihood; the default, so that a "
        "config written before the key existed keeps meaning what it ran)")
    dae_bottleneck: int = option(100, "units of the DAE's code, J (as recalled from "
                                 "DARLA's appendix, not checked against it)")
    dae_features: DAEFeatures = option(
        "code", "the DAE layer J the beta-VAE_DAE's distance is measured in: code (the "
        "bottleneck) or the map after the k-th convolution (alda/agents/darla_dae.py)")
    dae_mask: float = option(0.5, "masking noise: the fraction of each frame's pixels the "
                             "DAE sees set to 0 (this project's choice)")
    dae_lr: float = option(1e-3, "Adam learning rate of the DAE (scripts/"
                           "darla_stage1_probe.py on cartpole-balance: at 1e-4 it kept to "
                           "the mean frame for 1,600 updates, at 1e-3 it learnt the cart)")
    dae_updates: int | None = option(
        None, "DAE updates of stage 1 with reconstruction=dae, before the beta-VAE's "
        "(null: as many as the beta-VAE's, stage_one_updates, and at least "
        "DAE_MIN_UPDATES, 4,800: the DAE first learnt the cart after ~2,600 updates at "
        "1e-3 in the cartpole probe)")

    def validate(self) -> None:
        super().validate()
        if min(self.latent_dim, self.vae_hidden, self.vae_batch_size) < 1:
            raise ValueError("agent.latent_dim, vae_hidden and vae_batch_size must be >= 1")
        if self.beta < 0 or (self.vae_updates or 0) < 0 or self.vae_checkpoint_every < 0:
            raise ValueError("agent.beta, vae_updates and vae_checkpoint_every must be >= 0")
        if self.vae_updates == 0 and not self.vae_from:
            raise ValueError("DARLA's stage 2 needs a stage-1 beta-VAE: give "
                             "agent.vae_updates > 0, or agent.vae_from=CHECKPOINT of a "
                             "DARLA run whose stage 1 is done")
        if self.vae_from and self.vae_updates:
            raise ValueError("agent.vae_from takes stage 1 from another run: set "
                             "agent.vae_updates=0 with it")
        if self.vae_from and not Path(self.vae_from).is_file():
            raise ValueError(f"agent.vae_from: no such checkpoint: {self.vae_from}")
        if self.dae_bottleneck < 1 or not 0.0 <= self.dae_mask < 1.0:
            raise ValueError("agent.dae_bottleneck must be >= 1 and agent.dae_mask in "
                             "[0, 1)")
        if (self.dae_updates or 0) < 0:
            raise ValueError("agent.dae_updates must be >= 0")
        if self.reconstruction == "dae" and self.dae_updates == 0 and not self.vae_from:
            raise ValueError("agent.reconstruction=dae measures the beta-VAE's "
                             "reconstruction in a trained DAE's code: give "
                             "agent.dae_updates > 0 (or null)")
        if self.reconstruction == "pixel" and self.dae_updates:
            raise ValueError("agent.dae_updates trains the DAE of reconstruction=dae: with "
                             "agent.reconstruction=pixel there is none (leave it null)")
        if self.vae_from and self.dae_updates:
            raise ValueError("agent.vae_from takes stage 1 from another run: leave "
                             "agent.dae_updates null with it")


class DARLARepresentation(Representation):
    """DARLA's vision: the beta-VAE (and the DAE of its target), trained in stage 1 and
    frozen in stage 2, where the heads read its posterior means."""

    config: DARLAConfig

    def __init__(self, obs_shape: tuple[int, ...], config: DARLAConfig):
        super().__init__(obs_shape, config)
        self.frames = obs_shape[0] // 3
        self.vae = BetaVAE(obs_shape[-1], config.latent_dim, config.vae_hidden)
        if config.vae_from:
            self.vae.load_state_dict(stage_one_model(config.vae_from))

    def heads(self) -> Heads:
        # Stage 2 trains nothing of the beta-VAE: the critic's optimiser gets none of it.
        return Heads(feature_dim=self.frames * self.config.latent_dim)

    def attach(self, agent: Any) -> None:
        super().attach(agent)
        c = self.config
        self.vae_optimizer = fused_optimizer(torch.optim.Adam, self.vae.parameters(),
                                             lr=c.vae_lr)
        # The DAE exists only where this run's stage 1 uses it: a pixel-target run (every
        # checkpoint written before the DAE target) has the networks and optimisers it had.
        self.dae: DenoisingAutoencoder | None = None
        if c.reconstruction == "dae" and not c.vae_from:
            self.dae = DenoisingAutoencoder(self.obs_shape[-1], c.dae_bottleneck, c.vae_hidden)
            # J: the DAE's own layers, not a submodule (its weights are saved as the DAE's)
            object.__setattr__(self, "dae_j", self.dae.features(c.dae_features))
            self.dae_optimizer = fused_optimizer(torch.optim.Adam, self.dae.parameters(),
                                                 lr=c.dae_lr)

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        extra = {"dae": self.dae_optimizer} if self.dae is not None else {}
        return {"vae": self.vae_optimizer, **extra}

    # ---------------------------------------------------------------- stage 1
    def dae_length(self, seed_steps: int) -> int:
        """Stage 1's DAE updates (0 without a DAE), before the beta-VAE's."""
        return stage_one_dae_updates(self.config, seed_steps)

    def pretrain_length(self, seed_steps: int) -> int:
        return self.dae_length(seed_steps) + stage_one_updates(self.config, seed_steps)

    def dae_update(self, frames: torch.Tensor) -> dict[str, float]:
        """One DAE step on uint8 frames (B, 3, H, W): masked frames in, clean frames out."""
        assert self.dae is not None
        x = self.fast.images(frames.to(self.agent.device))
        code = self.fast.run(self.dae.encoder, mask_pixels(x, self.config.dae_mask))
        loss, metrics = dae_loss(x, self.fast.decode(self.dae.decoder, code))
        self.dae_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.dae_optimizer.step()
        return {k: float(v.detach()) for k, v in metrics.items()}

    def vae_loss(self, x: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """The beta-VAE's loss on frames `x` (B, 3, H, W) in [0, 1], for the configured
        target. With the DAE's, J(x) is a constant and the DAE's weights collect no
        gradient (the beta-VAE's decoder does, through J(x_hat))."""
        mu, logvar = self.fast.run(self.vae.encoder, x).chunk(2, dim=-1)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()  # reparameterised sample
        logits = self.fast.decode(self.vae.decoder, z)
        if self.dae is None:
            return beta_vae_loss(x, logits, mu, logvar, self.config.beta)
        with frozen(self.dae):
            with torch.no_grad():
                target = self.fast.run(self.dae_j, x)
            reconstructed = self.fast.run(self.dae_j, torch.sigmoid(logits))
        return beta_vae_dae_loss(target, reconstructed, mu, logvar, self.config.beta)

    def vae_update(self, frames: torch.Tensor) -> dict[str, float]:
        """One beta-VAE step on uint8 frames (B, 3, H, W)."""
        loss, metrics = self.vae_loss(self.fast.images(frames.to(self.agent.device)))
        self.vae_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.vae_optimizer.step()
        return {k: float(v.detach()) for k, v in metrics.items()}

    def pretrain_update(self, replay: ReplayBuffer, step: int, index: int) -> dict[str, float]:
        """Stage 1: the replay holds only random-action frames here (the seed phase's);
        each update takes the newest frame of `vae_batch_size` sampled stacks. Updates
        0 .. dae_length - 1 train the DAE, the rest the beta-VAE."""
        batch = replay.sample(self.config.vae_batch_size)
        if index < self.dae_length(step):
            return self.dae_update(batch.obs[:, -3:])
        return self.vae_update(batch.obs[:, -3:])

    # ---------------------------------------------------------------- stage 2
    @torch.no_grad()
    def encode_stack(self, obs: torch.Tensor, target: bool = False,
                     compiled: bool = True) -> torch.Tensor:
        """uint8 stacks (B, 3k, H, W) -> posterior means (B, k, latent_dim), oldest first."""
        b = obs.shape[0]
        frames = obs.reshape(b * self.frames, 3, *obs.shape[-2:])
        mu = self.fast.encode(self.vae.encoder, frames, compiled).chunk(2, dim=-1)[0]
        return mu.view(b, self.frames, -1)

    def observation_embedding(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encode_stack(obs, compiled=False).flatten(1)

    def frame_latents(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encode_stack(obs, compiled=False)

    @torch.no_grad()
    def decode_latents(self, z: torch.Tensor) -> torch.Tensor:
        return (torch.sigmoid(self.vae.decoder(z.float())) * 255).round().byte()

    # The frozen encoder: the target embedding is the online one.
    def critic_embedding(self, batch: Batch) -> torch.Tensor:
        return self.encode_stack(batch.obs).flatten(1)

    def next_embedding(self, batch: Batch) -> torch.Tensor:
        return self.encode_stack(batch.next_obs).flatten(1)

    def target_embedding(self, batch: Batch) -> torch.Tensor:
        return self.encode_stack(batch.next_obs).flatten(1)


class DARLA(ShowsFrameLatents, ShowsDecoder, SAC):
    name = "darla"
    config_class = DARLAConfig
    config: DARLAConfig
    representation_class = DARLARepresentation
    conv_stacks = ("vae.encoder", "vae.decoder")
    # Stage 1 of one beta-VAE update stands for the seed burst.
    tiny_settings = ("env.image_size=32", "agent.hidden_dim=16", "agent.embedding_size=16",
                     "agent.vae_updates=1", "agent.vae_batch_size=4", "agent.latent_dim=4",
                     "agent.vae_hidden=16")

    @classmethod
    def report_label(cls, agent_config: dict[str, Any]) -> str:
        """"darla" for DARLA's own beta-VAE_DAE; "darla (pixel target)" for the beta-VAE
        with the Bernoulli pixel loss (the key's default, so every config written before
        the DAE target, the cartpole comparison's first DARLA runs, is named as that)."""
        target = agent_config.get("reconstruction", DARLAConfig.reconstruction)
        return cls.name if target == "dae" else f"{cls.name} (pixel target)"

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int,
                 config: DARLAConfig | None = None):
        super().__init__(obs_shape, action_dim, config)
        if self.representation.dae is not None:
            self.conv_stacks = (*type(self).conv_stacks, "dae.encoder", "dae.decoder")

    def pretrain_length(self, seed_updates: int, seed_steps: int) -> int:
        return self.representation.pretrain_length(seed_steps)

    def pretrain_checkpoint_every(self) -> int:
        return self.config.vae_checkpoint_every

    def pretrain_update(self, replay: ReplayBuffer, step: int, index: int) -> dict[str, float]:
        return self.representation.pretrain_update(replay, step, index)

    def load_train_state(self, state: dict) -> None:
        # Checkpoints written before the beta-VAE's decoder was stored once held it twice
        # (also as `decoder.*`): the same tensors, dropped here.
        networks = {k: v for k, v in state["networks"].items() if not k.startswith("decoder.")}
        super().load_train_state({**state, "networks": networks})


STAGE_ONE_PASSES = 64  # the paper-scale preset: 50,000 updates of 64 on 50,000 frames
# The DAE's floor (dae_updates null): on the comparison's 1,600 cartpole frames its loss
# stayed at the mean frame's for ~2,400 updates at 1e-3 (for all 1,600 at 1e-4), then
# fell as it learnt the cart (scripts/darla_stage1_probe.py, docs/agents.md).
DAE_MIN_UPDATES = 4_800


def stage_one_updates(config: DARLAConfig, seed_steps: int) -> int:
    """Stage 1's beta-VAE updates: `vae_updates`, or where it is null, 64 passes over the
    seed phase's `seed_steps` frames, so that stage 1 follows the run's budget."""
    if config.vae_from:
        return 0
    if config.vae_updates is not None:
        return config.vae_updates
    return max(1, -(-seed_steps * STAGE_ONE_PASSES // config.vae_batch_size))


def stage_one_dae_updates(config: DARLAConfig, seed_steps: int) -> int:
    """Stage 1's DAE updates, before the beta-VAE's: 0 without the DAE target (or with
    `vae_from`), else `dae_updates`, or where it is null as many as the beta-VAE's and
    at least DAE_MIN_UPDATES."""
    if config.vae_from or config.reconstruction != "dae":
        return 0
    if config.dae_updates is not None:
        return config.dae_updates
    return max(stage_one_updates(config, seed_steps), DAE_MIN_UPDATES)


def stage_one_model(path: str) -> dict[str, torch.Tensor]:
    """The beta-VAE weights of a DARLA checkpoint (stage 1 done), for `vae_from`."""
    state = load_checkpoint(path)
    if state.get("agent_name") != "darla":
        raise AldaError(f"agent.vae_from={path} is a checkpoint of "
                        f"{state.get('agent_name')!r}, not of a DARLA run")
    agent_cfg, seed_steps = state["config"]["agent"], state["config"]["train"]["seed_steps"]
    needed = agent_cfg.get("vae_updates")
    if needed is None:  # the budget's default (stage_one_updates)
        batch = agent_cfg.get("vae_batch_size", DARLAConfig.vae_batch_size)
        needed = max(1, -(-seed_steps * STAGE_ONE_PASSES // batch))
    if agent_cfg.get("reconstruction", "pixel") == "dae":  # the DAE's updates come first
        dae = agent_cfg.get("dae_updates")
        needed += max(needed, DAE_MIN_UPDATES) if dae is None else dae
    if state.get("pretrain_done", 0) < needed or state.get("step", 0) < seed_steps:
        raise AldaError(f"agent.vae_from={path} was written before its stage 1 ended "
                        f"({state.get('pretrain_done', 0)} of {needed} stage-1 updates)")
    prefix = "vae."
    return {k[len(prefix):]: v for k, v in state["agent"]["networks"].items()
            if k.startswith(prefix)}


__all__ = ["BetaVAE", "DARLA", "DARLAConfig", "DARLARepresentation", "beta_vae_loss",
           "kl_to_standard_normal",
           "stage_one_dae_updates", "stage_one_updates"]
