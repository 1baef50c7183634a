"""Soft Actor-Critic (Haarnoja et al. 2018) as the paper's agents use it, written once
over a representation that each agent supplies (docs/method.md, "SAC").

The core owns what every agent of the comparison shares: the per-head projections, the
tanh-Gaussian actor, the clipped double-Q critic, the temperature, the soft TD target,
the target critic, their optimisers and the update schedule (critic every update, actor
and temperature every `actor_update_freq`, targets every `target_update_freq`).

An agent supplies the representation by overriding:
- `encode(batch)`: whatever it computes once per update (ALDA: one encoder pass);
- `embed(encoded, role)`: the embedding (B, E) the heads read, for role
  "critic" (gradient into what the critic trains), "actor" (read after the critic step,
  detached by the core), "next" (online, next observation, no gradient) or "target"
  (target networks, next observation, no gradient);
- `embed_observation(obs)`: the embedding of raw uint8 observations, for acting;
- `representation_targets()`: its (online, target) module pairs, moved with encoder_tau;
- `update_representation(batch, encoded, step)`: its own loss and optimiser step, run
  after the actor (ALDA's reconstruction + commitment loss).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from alda.agents.base import Agent, frozen, fused_optimizer, soft_update
from alda.config import option
from alda.networks import Actor, Critic, Projection, weight_init
from alda.replay import ReplayBuffer


@dataclass
class _EmbeddingSize:
    embedding_size: int = option(256, "width of the embedding the two projections read")


@dataclass
class SACCoreConfig:
    """SAC's hyperparameters but the embedding width: the config base of an agent whose
    heads read a width its source names otherwise (SAC+AE's feature_dim)."""

    hidden_dim: int = option(1024, "hidden width of the actor and critic MLPs")
    discount: float = option(0.99, "discount factor gamma")
    actor_lr: float = option(1e-3, "Adam learning rate of the actor and its projection")
    actor_beta1: float = option(0.9, "Adam beta1 of the actor")
    critic_lr: float = option(1e-3, "Adam learning rate of the critic, its projection and "
                              "what the critic trains in the representation")
    critic_beta1: float = option(0.9, "Adam beta1 of the critic")
    alpha_lr: float = option(1e-4, "Adam learning rate of the temperature")
    alpha_beta1: float = option(0.5, "Adam beta1 of the temperature")
    init_temperature: float = option(0.1, "initial entropy temperature alpha")
    log_std_min: float = option(-10.0, "lower bound of the policy's log std")
    log_std_max: float = option(2.0, "upper bound of the policy's log std")
    actor_update_freq: int = option(2, "actor and temperature step every N updates")
    target_update_freq: int = option(2, "target networks move every N updates")
    critic_tau: float = option(0.01, "soft-update rate of the target critic")
    encoder_tau: float = option(0.05, "soft-update rate of the target representation and "
                                "the target critic projection")

    def validate(self) -> None:
        checks = {
            "hidden_dim": self.hidden_dim >= 1,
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


# _EmbeddingSize is the last base so that embedding_size stays the first key (dataclass
# fields come in reverse MRO order): config.yaml and --help-config list it first as before.
@dataclass
class SACConfig(SACCoreConfig, _EmbeddingSize):
    """SAC's hyperparameters (docs/method.md, "Hyperparameters")."""

    def validate(self) -> None:
        if self.embedding_size < 1:
            raise ValueError(f"impossible value for agent.embedding_size: "
                             f"{self.embedding_size}")
        super().validate()


def soft_td_target(reward: torch.Tensor, not_done: torch.Tensor, discount: float,
                   target_q1: torch.Tensor, target_q2: torch.Tensor, alpha: torch.Tensor,
                   next_log_pi: torch.Tensor) -> torch.Tensor:
    """y = r + not_done * discount * (min(Q1', Q2') - alpha * log pi(a'|s')).

    `not_done` is 0 only at true terminations; a time-limit end bootstraps."""
    return reward + not_done * discount * (torch.min(target_q1, target_q2) - alpha * next_log_pi)


class SAC(Agent):
    """The SAC core. Subclasses build their representation in `__init__`, then call
    `build_sac`, then build their own targets and optimisers."""

    config: SACCoreConfig  # SACConfig but for agents that size the heads themselves

    def build_sac(self, init: Iterable[nn.Module] = (),
                  critic_trains: Iterable[nn.Parameter] = (),
                  feature_dim: int | None = None, projections: bool = True,
                  projection_dim: int | None = None) -> None:
        """Heads, temperature, target critic and SAC's optimisers.

        `init`: the representation's modules, initialised (orthogonal Linear,
        delta-orthogonal convolutions) before the heads, in this order. `critic_trains`:
        the representation's parameters that the critic's loss trains. `feature_dim`: the
        width of what `embed` returns (default: embedding_size), which the projections
        map to embedding_size (or `projection_dim`, for agents whose source names that
        width otherwise). `projections=False`: the heads read the embedding as it is (for
        representations that end in their own normalisation)."""
        c = self.config
        if projections:
            e = projection_dim or c.embedding_size
            self.actor_projection: nn.Module = Projection(e, feature_dim)
            self.critic_projection: nn.Module = Projection(e, feature_dim)
        else:
            e = feature_dim or c.embedding_size
            self.actor_projection, self.critic_projection = nn.Identity(), nn.Identity()
        self.actor = Actor(e, self.action_dim, c.hidden_dim, c.log_std_min, c.log_std_max)
        self.critic = Critic(e, self.action_dim, c.hidden_dim)
        for m in (*init, self.actor_projection, self.critic_projection, self.actor,
                  self.critic):
            m.apply(weight_init)
        self.critic_projection_target = copy.deepcopy(self.critic_projection)
        self.critic_target = copy.deepcopy(self.critic)
        for m in (self.critic_projection_target, self.critic_target):
            m.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(c.init_temperature)))
        self.target_entropy = -float(self.action_dim)

        adam = torch.optim.Adam
        self.critic_optimizer = fused_optimizer(
            adam, [*self.critic.parameters(), *self.critic_projection.parameters(),
                   *critic_trains], lr=c.critic_lr, betas=(c.critic_beta1, 0.999))
        self.actor_optimizer = fused_optimizer(
            adam, [*self.actor.parameters(), *self.actor_projection.parameters()],
            lr=c.actor_lr, betas=(c.actor_beta1, 0.999))
        self.alpha_optimizer = fused_optimizer(adam, [self.log_alpha], lr=c.alpha_lr,
                                               betas=(c.alpha_beta1, 0.999))

    # ------------------------------------------------- the representation's hooks
    def encode(self, batch: Any) -> Any:
        """What the representation computes once per update; default: the batch."""
        return batch

    def embed(self, encoded: Any, role: str) -> torch.Tensor:
        raise NotImplementedError

    def embed_observation(self, obs: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def representation_targets(self) -> list[tuple[nn.Module, nn.Module]]:
        return []

    def update_representation(self, batch: Any, encoded: Any, step: int
                              ) -> dict[str, torch.Tensor]:
        return {}

    # ------------------------------------------------------------------- core
    def sac_optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"critic": self.critic_optimizer, "actor": self.actor_optimizer,
                "alpha": self.alpha_optimizer}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return self.sac_optimizers()

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp()

    @torch.no_grad()
    def act(self, obs: np.ndarray, sample: bool) -> np.ndarray:
        single = obs.ndim == len(self.obs_shape)
        x = torch.as_tensor(obs[None] if single else obs, device=self.device)
        mu, pi, _, _ = self.actor(self.actor_projection(self.embed_observation(x)),
                                  sample=sample)
        a = (pi if sample else mu).cpu().numpy()
        return a[0] if single else a

    @torch.no_grad()
    def q_value(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """min(Q1, Q2) of raw observations and actions, (N,)."""
        q1, q2 = self.critic(self.critic_projection(self.embed_observation(obs)), action)
        return torch.min(q1, q2).squeeze(-1)

    @torch.no_grad()
    def td_target(self, batch: Any, encoded: Any) -> torch.Tensor:
        """The soft TD target: a' from the online actor on the next observation, Q' from
        the target critic on the target embedding."""
        _, next_pi, next_log_pi, _ = self.actor(
            self.actor_projection(self.embed(encoded, "next")))
        e_target = self.critic_projection_target(self.embed(encoded, "target"))
        tq1, tq2 = self.critic_target(e_target, next_pi)
        return soft_td_target(batch.reward, batch.not_done, self.config.discount, tq1, tq2,
                              self.alpha.detach(), next_log_pi)

    def critic_loss(self, batch: Any, encoded: Any
                    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        target_q = self.td_target(batch, encoded)
        q1, q2 = self.critic(self.critic_projection(self.embed(encoded, "critic")),
                             batch.action)
        loss = F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
        return loss, {"critic_loss": loss, "q1": q1.mean(), "q2": q2.mean(),
                      "target_q": target_q.mean()}

    def actor_loss(self, encoded: Any) -> tuple[torch.Tensor, torch.Tensor, dict]:
        h = self.embed(encoded, "actor").detach()  # the actor trains only its own head
        _, pi, log_pi, log_std = self.actor(self.actor_projection(h))
        with frozen(self.critic, self.critic_projection):
            q1, q2 = self.critic(self.critic_projection(h), pi)
        loss = (self.alpha.detach() * log_pi - torch.min(q1, q2)).mean()
        alpha_loss = (self.alpha * (-log_pi - self.target_entropy).detach()).mean()
        gauss_entropy = 0.5 * log_std.shape[1] * (1.0 + math.log(2 * math.pi)) + log_std.sum(-1)
        return loss, alpha_loss, {"actor_loss": loss, "alpha_loss": alpha_loss,
                                  "entropy": -log_pi.mean(),
                                  "gaussian_entropy": gauss_entropy.mean()}

    def update(self, replay: ReplayBuffer, step: int) -> dict[str, float]:
        return self.update_batch(replay.sample(), step)

    def update_batch(self, batch: Any, step: int) -> dict[str, float]:
        """One update on `batch`: critic, actor and temperature, representation, targets."""
        c = self.config
        batch = batch.to(self.device)
        encoded = self.encode(batch)
        metrics: dict[str, torch.Tensor] = {}

        critic_loss, m = self.critic_loss(batch, encoded)
        metrics.update(m)
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optimizer.step()

        if step % c.actor_update_freq == 0:
            actor_loss, alpha_loss, m = self.actor_loss(encoded)
            metrics.update(m)
            self.actor_optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_optimizer.step()
            self.alpha_optimizer.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_optimizer.step()

        metrics.update(self.update_representation(batch, encoded, step))

        if step % c.target_update_freq == 0:
            self.update_targets()
        metrics["alpha"] = self.alpha.detach()
        return {k: float(v.detach()) for k, v in metrics.items()}

    def update_targets(self) -> None:
        c = self.config
        soft_update(self.critic, self.critic_target, c.critic_tau)
        for net, target in (*self.representation_targets(),
                            (self.critic_projection, self.critic_projection_target)):
            soft_update(net, target, c.encoder_tau)
