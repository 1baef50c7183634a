"""Soft Actor-Critic (Haarnoja et al. 2018) as the paper's agents use it, written once
over a representation that each agent supplies (docs/method.md, "SAC").

The core owns what every agent of the comparison shares: the per-head projections, the
tanh-Gaussian actor, the clipped double-Q critic, the temperature, the soft TD target,
the target critic, their optimisers and the update schedule (critic every update, actor
and temperature every `actor_update_freq`, targets every `target_update_freq`).

An agent is the core plus a representation (`Representation`: what the heads read, its
own loss step and targets), composed rather than inherited, as jaxrl2's
`PixelMultiplexer(encoder=..., network=...)`: the paper agents differ only in the
representation class they name.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from alda.agents.base import Agent, frozen, fused_optimizer, soft_update
from alda.config import option
from alda.networks import Actor, Critic, Projection, weight_init
from alda.perf.fastpath import FastPath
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


@dataclass
class Heads:
    """What a representation tells the core about the heads that read it.

    `init`: the representation's modules, initialised (orthogonal Linear, delta-orthogonal
    convolutions) before the heads, in this order. `critic_trains`: the representation's
    parameters that the critic's loss trains. `feature_dim`: the width of its embeddings
    (default: embedding_size), which the projections map to embedding_size (or
    `projection_dim`, for agents whose source names that width otherwise)."""

    init: tuple[nn.Module, ...] = ()
    critic_trains: tuple[nn.Parameter, ...] = ()
    feature_dim: int | None = None
    projection_dim: int | None = None


class Representation(nn.Module):
    """What the SAC core's heads read: built (its networks) before the heads, `attach`ed
    (its targets and optimisers) after them. Its modules are adopted by the agent under
    their own names (`encoder`, `history_encoder`...), so checkpoints name them as the
    agent's; the representation itself is not a submodule of the agent.

    Per update the core calls `encode(batch)` once, then reads the embeddings (B, E) of
    what it encoded: `critic_embedding` (gradient into what the critic trains),
    `actor_embedding` (read after the critic step; the core detaches it),
    `next_embedding` (online, next observation) and `target_embedding` (target networks,
    next observation), the last two under no_grad; after the actor, `update` runs the
    representation's own loss and optimiser step."""

    def __init__(self, obs_shape: tuple[int, ...], config: Any):
        super().__init__()
        self.obs_shape, self.config = tuple(obs_shape), config

    def heads(self) -> Heads:
        """How the core builds the heads that read this representation."""
        return Heads()

    def attach(self, agent: SAC) -> None:
        """Called once the core's heads exist: a subclass builds its targets and
        optimisers here (after calling this), and reaches the agent's heads and fast path
        through `self.agent`."""
        object.__setattr__(self, "agent", agent)  # not a submodule: no cycle

    @property
    def fast(self) -> FastPath:
        """The agent's fast path (what the run's speed section sets)."""
        return self.agent.fast

    def encode(self, batch: Any) -> Any:
        """What the representation computes once per update; default: the batch."""
        return batch

    def critic_embedding(self, encoded: Any) -> torch.Tensor:
        raise NotImplementedError

    def actor_embedding(self, encoded: Any) -> torch.Tensor:
        """Default: the critic's embedding again, after the critic step, no gradient."""
        with torch.no_grad():
            return self.critic_embedding(encoded)

    def next_embedding(self, encoded: Any) -> torch.Tensor:
        raise NotImplementedError

    def target_embedding(self, encoded: Any) -> torch.Tensor:
        raise NotImplementedError

    def observation_embedding(self, obs: torch.Tensor) -> torch.Tensor:
        """The embedding of raw uint8 observations, for acting."""
        raise NotImplementedError

    def critic_loss(self, q: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]],
                    encoded: Any, target_q: torch.Tensor
                    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The critic's loss, `q` mapping an embedding to the two critics' values of the
        batch's actions: the TD error of the critic embedding (SVEA adds its views)."""
        q1, q2 = q(self.critic_embedding(encoded))
        loss = F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
        return loss, {"critic_loss": loss, "q1": q1.mean(), "q2": q2.mean(),
                      "target_q": target_q.mean()}

    def targets(self) -> list[tuple[nn.Module, nn.Module]]:
        """Its (online, target) module pairs, moved with encoder_tau."""
        return []

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Its own optimisers by name (for checkpoints)."""
        return {}

    def update(self, batch: Any, encoded: Any, step: int) -> dict[str, torch.Tensor]:
        """Its own loss and optimiser step, after the actor's (ALDA's reconstruction and
        commitment); default: none."""
        return {}


class SAC(Agent):
    """The SAC core over a representation: a paper agent names its representation class
    (`representation_class`, built from the observation shape and the config), and the
    core builds the heads that read it."""

    config: SACCoreConfig  # SACConfig but for agents that size the heads themselves
    batch_size: int = 128  # transitions per update: the run's, as `make` sets it
    representation_class: ClassVar[type[Representation]]

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int, config: Any = None,
                 representation: Representation | None = None):
        config = config or self.default_config()
        super().__init__(obs_shape, action_dim, config)
        rep = representation or self.representation_class(self.obs_shape, config)
        object.__setattr__(self, "representation", rep)  # its modules are adopted below
        self.adopt()
        self.build_heads(rep.heads())
        rep.attach(self)
        self.adopt()

    @classmethod
    def default_config(cls) -> Any:
        """The config an agent built without one takes."""
        return cls.config_class()

    def adopt(self) -> None:
        """Register the representation's modules on the agent under their own names."""
        for name, module in self.representation.named_children():
            if name not in self._modules:
                self.add_module(name, module)

    def build_heads(self, spec: Heads) -> None:
        """Heads, temperature, target critic and SAC's optimisers."""
        c = self.config
        e = spec.projection_dim or c.embedding_size
        self.actor_projection: nn.Module = Projection(e, spec.feature_dim)
        self.critic_projection: nn.Module = Projection(e, spec.feature_dim)
        self.actor = Actor(e, self.action_dim, c.hidden_dim, c.log_std_min, c.log_std_max)
        self.critic = Critic(e, self.action_dim, c.hidden_dim)
        for m in (*spec.init, self.actor_projection, self.critic_projection, self.actor,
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
                   *spec.critic_trains], lr=c.critic_lr, betas=(c.critic_beta1, 0.999))
        self.actor_optimizer = fused_optimizer(
            adam, [*self.actor.parameters(), *self.actor_projection.parameters()],
            lr=c.actor_lr, betas=(c.actor_beta1, 0.999))
        self.alpha_optimizer = fused_optimizer(adam, [self.log_alpha], lr=c.alpha_lr,
                                               betas=(c.alpha_beta1, 0.999))

    # ------------------------------------------------------------------- core
    def sac_optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"critic": self.critic_optimizer, "actor": self.actor_optimizer,
                "alpha": self.alpha_optimizer}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {**self.sac_optimizers(), **self.representation.optimizers()}

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp()

    def encode(self, batch: Any) -> Any:
        """The representation's once-per-update pass over `batch`."""
        return self.representation.encode(batch)

    @torch.no_grad()
    def act(self, obs: np.ndarray, sample: bool) -> np.ndarray:
        single = obs.ndim == len(self.obs_shape)
        x = torch.as_tensor(obs[None] if single else obs, device=self.device)
        e = self.representation.observation_embedding(x)
        mu, pi, _, _ = self.actor(self.actor_projection(e), sample=sample)
        a = (pi if sample else mu).cpu().numpy()
        return a[0] if single else a

    @torch.no_grad()
    def q_value(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """min(Q1, Q2) of raw observations and actions, (N,)."""
        e = self.representation.observation_embedding(obs)
        q1, q2 = self.critic(self.critic_projection(e), action)
        return torch.min(q1, q2).squeeze(-1)

    @torch.no_grad()
    def td_target(self, batch: Any, encoded: Any) -> torch.Tensor:
        """The soft TD target: a' from the online actor on the next observation, Q' from
        the target critic on the target embedding."""
        rep = self.representation
        _, next_pi, next_log_pi, _ = self.actor(
            self.actor_projection(rep.next_embedding(encoded)))
        e_target = self.critic_projection_target(rep.target_embedding(encoded))
        tq1, tq2 = self.critic_target(e_target, next_pi)
        return soft_td_target(batch.reward, batch.not_done, self.config.discount, tq1, tq2,
                              self.alpha.detach(), next_log_pi)

    def critic_loss(self, batch: Any, encoded: Any
                    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        target_q = self.td_target(batch, encoded)
        return self.representation.critic_loss(
            lambda e: self.critic(self.critic_projection(e), batch.action), encoded, target_q)

    def actor_loss(self, encoded: Any) -> tuple[torch.Tensor, torch.Tensor, dict]:
        # The actor trains only its own head.
        h = self.representation.actor_embedding(encoded).detach()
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
        return self.update_batch(replay.sample(self.batch_size), step)

    def update_batch(self, batch: Any, step: int) -> dict[str, float]:
        """One update on `batch`: critic, actor and temperature, representation, targets."""
        c = self.config
        batch = batch.to(self.device)
        encoded = self.representation.encode(batch)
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

        metrics.update(self.representation.update(batch, encoded, step))

        if step % c.target_update_freq == 0:
            self.update_targets()
        metrics["alpha"] = self.alpha.detach()
        return {k: float(v.detach()) for k, v in metrics.items()}

    def update_targets(self) -> None:
        c = self.config
        soft_update(self.critic, self.critic_target, c.critic_tau)
        for net, target in (*self.representation.targets(),
                            (self.critic_projection, self.critic_projection_target)):
            soft_update(net, target, c.encoder_tau)


class ShowsFrameLatents:
    """An agent whose representation has per-frame latents for `alda analyze`."""

    representation: Any

    def frame_latents(self, obs: torch.Tensor) -> torch.Tensor:
        """uint8 stacks (B, 3k, H, W) -> the representation's latents per frame, (B, k, L),
        oldest frame first (one that encodes the whole stack: (B, 1, L))."""
        return self.representation.frame_latents(obs)


class ShowsLatentModel:
    """An agent whose representation has a latent model between encoder and decoder."""

    representation: Any

    def latent_model(self) -> nn.Module:
        """The module that maps frame latents to what the heads read, per latent vector."""
        return self.representation.latent


class ShowsDecoder:
    """An agent whose representation decodes latents back to frames."""

    representation: Any

    def decode_latents(self, z: torch.Tensor) -> torch.Tensor:
        """(N, L) latents (after the latent model) -> the newest frame, uint8 (N, 3, H, W)."""
        return self.representation.decode_latents(z)
