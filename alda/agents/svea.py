"""SVEA (Hansen et al. 2021, "Stabilizing Deep Q-Learning with ConvNets and Vision
Transformers under Data Augmentation"), the paper's data-augmentation baseline, on the
shared SAC core. The critic is trained on the clean view and an augmented view of each
observation, both regressed to one TD target computed from clean views only; the actor
and the target see clean views. Sources: the paper and the DMControl Generalization
Benchmark's release (`nicklashansen/dmcontrol-generalization-benchmark`:
src/algorithms/svea.py, src/augmentations.py, src/arguments.py), at 64x64 instead of 84x84.

Architecture (the benchmark's): a shared CNN of 11 3x3 convolutions of 32 filters (the
first with stride 2) with ReLU, trained by the critic; per head a projection
Linear + LayerNorm + Tanh to 100. The actor's and critics' MLPs are the shared SAC core's,
with GELU where the benchmark's use ReLU (docs/agents.md). Every sampled stack is randomly
shifted by up to 4 pixels (the benchmark's `random_shift`); the augmented view is
`overlay` (images from a folder, the paper uses Places365, each randomly cropped, resized
and flipped per batch as the benchmark's loader does) or `conv` (random convolution, no
data needed; the variant the benchmark's release calls in its SVEA critic update). With
`none` there is no augmented view, only the random shift: the paper's "SVEA (color
easy)", which trains on `env.train_suite=color_easy` as its weaker augmentation instead
of the overlay (the critic's loss is then (alpha + beta) times the clean view's).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import torch
from torch import nn
from torch.nn import functional as F

from alda.agents.sac import SAC, Heads, Representation, SACConfig, ShowsFrameLatents
from alda.augmentations import Overlay, random_conv, random_shift
from alda.config import option
from alda.replay import Batch


class SharedCNN(nn.Module):
    """uint8 stacks -> flattened conv features (the benchmark's SharedCNN + HeadCNN(0))."""

    def __init__(self, channels: int, image_size: int, layers: int = 11, filters: int = 32):
        super().__init__()
        convs: list[nn.Module] = [nn.Conv2d(channels, filters, 3, stride=2)]
        for _ in range(layers - 1):
            convs += [nn.ReLU(), nn.Conv2d(filters, filters, 3, stride=1)]
        self.convs = nn.Sequential(*convs)
        side = (image_size - 3) // 2 + 1 - 2 * (layers - 1)
        if side < 1:
            raise ValueError(f"{layers} conv layers do not fit {image_size}px frames")
        self.out_dim = filters * side * side

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.convs(obs.float() / 255.0).flatten(1)


@dataclass
class SVEAConfig(SACConfig):
    # Source of every value: dmcontrol-generalization-benchmark src/arguments.py.
    embedding_size: int = option(100, "projection width of each head (projection_dim)")
    num_shared_layers: int = option(11, "conv layers of the shared CNN")
    num_filters: int = option(32, "filters of each conv layer")
    svea_alpha: float = option(0.5, "weight of the clean view's critic loss")
    svea_beta: float = option(0.5, "weight of the augmented view's critic loss")
    augmentation: Literal["overlay", "conv", "none"] = option(
        "overlay", "augmented view: overlay (images from agent.overlay_images), conv, or "
        "none (random shift only: SVEA (color easy) with env.train_suite=color_easy)")
    overlay_images: str | None = option(None, "folder of .jpg/.png images for the overlay "
                                        "(the paper uses Places365)")
    shift_pad: int = option(4, "random shift of every sampled stack, in pixels (0: none)")

    def validate(self) -> None:
        super().validate()
        if self.augmentation == "overlay" and not self.overlay_images:
            raise ValueError("svea with agent.augmentation=overlay needs images: give a "
                             "folder with agent.overlay_images=PATH (the paper uses "
                             "Places365), or use agent.augmentation=conv, which needs none")
        if self.svea_alpha < 0 or self.svea_beta < 0 or self.shift_pad < 0:
            raise ValueError("agent.svea_alpha, svea_beta and shift_pad must be >= 0")


@dataclass
class Views:
    """One update's views: shifted clean obs and next obs, and the augmented obs."""

    obs: torch.Tensor
    next_obs: torch.Tensor
    augmented: torch.Tensor | None  # None: augmentation none


class SVEARepresentation(Representation):
    """The shared CNN (trained by the critic), the shifted views and the augmented one."""

    config: SVEAConfig

    def __init__(self, obs_shape: tuple[int, ...], config: SVEAConfig):
        super().__init__(obs_shape, config)
        self.cnn = SharedCNN(obs_shape[0], obs_shape[-1], config.num_shared_layers,
                             config.num_filters)

    def heads(self) -> Heads:
        return Heads(init=(self.cnn,), critic_trains=tuple(self.cnn.parameters()),
                     feature_dim=self.cnn.out_dim)

    def attach(self, agent: Any) -> None:
        super().attach(agent)
        c = self.config
        self.cnn_target = copy.deepcopy(self.cnn).requires_grad_(False)
        self.overlay = (Overlay(c.overlay_images, self.obs_shape[-1])
                        if c.augmentation == "overlay" else None)

    def augment(self, obs: torch.Tensor) -> torch.Tensor | None:
        if self.config.augmentation == "none":
            return None
        return self.overlay(obs) if self.overlay is not None else random_conv(obs)

    def encode(self, batch: Batch) -> Views:
        pad = self.config.shift_pad
        obs = random_shift(batch.obs, pad) if pad else batch.obs.float()
        next_obs = random_shift(batch.next_obs, pad) if pad else batch.next_obs.float()
        return Views(obs, next_obs, self.augment(obs))

    def features(self, obs: torch.Tensor, target: bool = False,
                 compiled: bool = True) -> torch.Tensor:
        """The shared CNN's features of stacks (uint8, or the float views of an update)."""
        return self.fast.run(self.cnn_target if target else self.cnn, obs, compiled)

    def observation_embedding(self, obs: torch.Tensor) -> torch.Tensor:
        return self.features(obs, compiled=False)

    def encode_stack(self, obs: torch.Tensor, target: bool = False,
                     compiled: bool = True) -> torch.Tensor:
        """uint8 stacks (B, 3k, H, W) -> the stack's latent, (B, 1, feature_dim): the
        critic's projection of the shared CNN's features, the compact code of SVEA's
        encoder (Hansen et al. 2021), which `alda analyze` scores against the state."""
        agent = self.agent
        projection = agent.critic_projection_target if target else agent.critic_projection
        return projection(self.features(obs, target, compiled))[:, None]

    def frame_latents(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encode_stack(obs, compiled=False)

    def critic_embedding(self, views: Views) -> torch.Tensor:
        return self.features(views.obs)

    def next_embedding(self, views: Views) -> torch.Tensor:
        return self.features(views.next_obs)

    def target_embedding(self, views: Views) -> torch.Tensor:
        return self.features(views.next_obs, target=True)

    def targets(self) -> list[tuple[nn.Module, nn.Module]]:
        return [(self.cnn, self.cnn_target)]

    def critic_loss(self, q: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]],
                    views: Views, target_q: torch.Tensor
                    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """alpha * clean-view loss + beta * augmented-view loss, one clean TD target."""
        c = self.config
        q1, q2 = q(self.critic_embedding(views))
        clean = F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
        stats = {"q1": q1.mean(), "q2": q2.mean(), "target_q": target_q.mean()}
        if views.augmented is None:  # no augmented view: it is the clean one
            loss = (c.svea_alpha + c.svea_beta) * clean
            return loss, {"critic_loss": loss, "critic_loss_clean": clean, **stats}
        a1, a2 = q(self.features(views.augmented))
        augmented = F.mse_loss(a1, target_q) + F.mse_loss(a2, target_q)
        loss = c.svea_alpha * clean + c.svea_beta * augmented
        return loss, {"critic_loss": loss, "critic_loss_clean": clean,
                      "critic_loss_augmented": augmented, **stats}


class SVEA(ShowsFrameLatents, SAC):
    name = "svea"
    config_class = SVEAConfig
    config: SVEAConfig
    representation_class = SVEARepresentation
    conv_stacks = ("cnn",)
    # 32px frames fit 4 of its conv layers; conv needs no image folder.
    tiny_settings = ("env.image_size=32", "agent.hidden_dim=16", "agent.embedding_size=16",
                     "agent.num_shared_layers=4", "agent.augmentation=conv")

    @classmethod
    def report_label(cls, agent_config: dict[str, Any]) -> str:
        """"svea (conv)", "svea (overlay)", "svea (none)": the paper's SVEA row is the
        Places365 overlay, so a run of another augmentation is named as what it is."""
        return f"{cls.name} ({agent_config.get('augmentation', SVEAConfig.augmentation)})"

    @classmethod
    def default_config(cls) -> SVEAConfig:
        """Built without a config: the augmentation that needs no data."""
        return SVEAConfig(augmentation="conv")
