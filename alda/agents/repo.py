"""RePo (Zhu et al. 2023, "RePo: Resilient Model-Based Reinforcement Learning by
Regularizing Posterior Predictability"), the paper's model-based baseline.

A recurrent state-space model (RSSM) learns from sequences without reconstructing pixels:
its latent must predict the reward, and the posterior (which sees the frame) is kept
predictable from the prior (which does not) by a constraint KL(posterior || prior) <= 3
nats, enforced with a Lagrange multiplier learned by dual ascent. An actor and a value
function are trained on 15-step rollouts imagined by the model from the posterior states,
the actor by backpropagating lambda-returns through the model. While acting, the filter
(belief, state, last action) runs over the episode and restarts at every reset.

Every value, and each difference from the authors' release (`zchuning/repo`:
algorithms/repo/repo.py, dreamer.py, models/rssm.py, experiments/train_repo.py), is in
alda/configs/repo_walker_walk.yaml. The structure:
- encoder: 4 convolutions (32, 64, 128, 256 filters, kernel 4, stride 2, ReLU) of the
  newest frame scaled to [-1, 1], flattened (1024 at 64x64);
- RSSM: belief b (GRU, 200), state s (diagonal Gaussian, 30, std = softplus + 0.1);
  b' = GRU(ELU(W[s, a]), b), prior from b', posterior from [b', embedding];
- reward, value: MLPs of [b, s] (3 x 200, ELU); actor: 4 x 200, ELU, a tanh-Gaussian
  with mean 5 tanh(m / 5) and std softplus + 0.1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.distributions import Normal, kl_divergence
from torch.nn import functional as F

from alda.agents.base import Agent, frozen
from alda.config import option
from alda.errors import AldaError
from alda.replay import ReplayBuffer, SequenceBatch


def mlp(inp: int, hidden: int, out: int, layers: int) -> nn.Sequential:
    mods: list[nn.Module] = []
    for i in range(layers):
        mods += [nn.Linear(inp if i == 0 else hidden, hidden), nn.ELU()]
    return nn.Sequential(*mods, nn.Linear(hidden, out))


class FrameEncoder(nn.Module):
    def __init__(self, image_size: int):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(3, 32, 4, 2), nn.ReLU(), nn.Conv2d(32, 64, 4, 2), nn.ReLU(),
            nn.Conv2d(64, 128, 4, 2), nn.ReLU(), nn.Conv2d(128, 256, 4, 2), nn.ReLU(),
            nn.Flatten())
        if image_size < 46:  # four unpadded 4x4 stride-2 convolutions need 46 pixels
            raise AldaError(f"RePo's encoder needs frames of at least 46 pixels: "
                            f"env.image_size={image_size}")
        with torch.no_grad():
            self.dim = int(self.net(torch.zeros(1, 3, image_size, image_size)).shape[1])

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 frames (N, 3, H, W) -> embeddings (N, dim)."""
        return self.net(frames.float() / 255.0 * 2.0 - 1.0)


class RSSM(nn.Module):
    """Belief (deterministic, GRU) and state (stochastic, Gaussian) of the world model."""

    def __init__(self, action_dim: int, embed_dim: int, belief: int = 200, state: int = 30,
                 hidden: int = 200, min_std: float = 0.1):
        super().__init__()
        self.belief_size, self.state_size, self.min_std = belief, state, min_std
        self.fc_input = nn.Linear(state + action_dim, belief)
        self.gru = nn.GRUCell(belief, belief)
        self.prior_net = nn.Sequential(nn.Linear(belief, hidden), nn.ELU(),
                                       nn.Linear(hidden, 2 * state))
        self.posterior_net = nn.Sequential(nn.Linear(belief + embed_dim, hidden), nn.ELU(),
                                           nn.Linear(hidden, 2 * state))

    def _gaussian(self, out: torch.Tensor) -> Normal:
        mean, std = out.float().chunk(2, dim=-1)  # fp32 distributions under bf16 autocast
        return Normal(mean, F.softplus(std) + self.min_std)

    def next_belief(self, belief: torch.Tensor, state: torch.Tensor,
                    action: torch.Tensor) -> torch.Tensor:
        # fp32 between steps: under bf16 autocast only the products are rounded
        return self.gru(F.elu(self.fc_input(torch.cat([state, action], -1))), belief).float()

    def prior(self, belief: torch.Tensor) -> Normal:
        return self._gaussian(self.prior_net(belief))

    def posterior(self, belief: torch.Tensor, embed: torch.Tensor) -> Normal:
        return self._gaussian(self.posterior_net(torch.cat([belief, embed], -1)))

    def zeros(self, n: int, action_dim: int, device: torch.device
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return (torch.zeros(n, self.belief_size, device=device),
                torch.zeros(n, self.state_size, device=device),
                torch.zeros(n, action_dim, device=device))


class TanhGaussianActor(nn.Module):
    def __init__(self, feature: int, action_dim: int, hidden: int = 200, layers: int = 4):
        super().__init__()
        self.net = mlp(feature, hidden, 2 * action_dim, layers)

    def forward(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, std = self.net(feature).float().chunk(2, dim=-1)
        return 5.0 * torch.tanh(mean / 5.0), F.softplus(std) + 0.1

    def sample(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised tanh-Gaussian action and its log-probability."""
        mean, std = self(feature)
        u = mean + std * torch.randn_like(mean)
        action = torch.tanh(u)
        log_prob = Normal(mean, std).log_prob(u) - 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
        return action, log_prob.sum(-1)


def balanced_kl(post: Normal, prior: Normal, alpha: float) -> torch.Tensor:
    """KL(post || prior) per sample (summed over the state), with gradients balanced:
    alpha of them train the prior towards the posterior, 1 - alpha the posterior."""
    sg_post = Normal(post.mean.detach(), post.stddev.detach())
    sg_prior = Normal(prior.mean.detach(), prior.stddev.detach())
    return (alpha * kl_divergence(sg_post, prior).sum(-1)
            + (1 - alpha) * kl_divergence(post, sg_prior).sum(-1))


def dual_losses(kl: torch.Tensor, log_beta: torch.Tensor, target_kl: float
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """The constraint KL <= target_kl by a Lagrange multiplier beta = exp(log_beta):
    the model minimises beta (KL - target) with beta fixed; the multiplier minimises
    -log_beta (KL - target) with the KL fixed, so beta grows while the KL is above the
    target and shrinks below it."""
    violation = kl - target_kl
    return log_beta.exp().detach() * violation, -log_beta * violation.detach()


def lambda_return(reward: torch.Tensor, value: torch.Tensor, bootstrap: torch.Tensor,
                  discount: float, lam: float) -> torch.Tensor:
    """R_t = r_t + discount ((1 - lam) V_{t+1} + lam R_{t+1}), R_{T-1} from `bootstrap`
    (time first: reward and value (T, N), bootstrap (N,))."""
    next_values = torch.cat([value[1:], bootstrap[None]], 0)
    out, last = [], bootstrap
    for t in reversed(range(reward.shape[0])):
        last = reward[t] + discount * ((1 - lam) * next_values[t] + lam * last)
        out.append(last)
    return torch.stack(out[::-1], 0)


@dataclass
class RePoConfig:
    belief_size: int = option(200, "GRU belief width (belief_size)")
    state_size: int = option(30, "Gaussian state width (state_size)")
    hidden_size: int = option(200, "hidden width of every MLP (hidden_size)")
    batch_size: int = option(50, "sequences per update (batch_size)")
    sequence_length: int = option(50, "frames per sequence (chunk_size)")
    horizon: int = option(15, "imagination horizon, start state included (horizon)")
    discount: float = option(0.99, "discount of imagined returns (gamma)")
    lam: float = option(0.95, "lambda of the lambda-returns (gae_lambda)")
    model_lr: float = option(3e-4, "Adam learning rate of encoder, RSSM and reward model")
    actor_lr: float = option(8e-5, "Adam learning rate of the actor")
    value_lr: float = option(8e-5, "Adam learning rate of the value function")
    beta_lr: float = option(1e-4, "Adam learning rate of the Lagrange multiplier")
    init_beta: float = option(1e-5, "initial Lagrange multiplier")
    target_kl: float = option(3.0, "the constraint: KL(posterior || prior) <= target_kl")
    kl_balance: float = option(5.0 / 6.0, "share of the KL's gradient that trains the prior")
    grad_clip: float = option(100.0, "gradient-norm clip of each optimiser")
    action_entropy: float = option(3e-4, "weight of the action entropy in the actor loss")
    train_every: int = option(500, "agent steps between update bursts")
    train_steps: int = option(100, "updates per burst")

    def validate(self) -> None:
        ints = (self.belief_size, self.state_size, self.hidden_size, self.batch_size,
                self.train_every, self.train_steps)
        if min(ints) < 1 or self.sequence_length < 2 or self.horizon < 2:
            raise ValueError("agent sizes, batch_size, train_every and train_steps must be "
                             ">= 1, sequence_length and horizon >= 2")
        if not (0 < self.discount <= 1 and 0 <= self.lam <= 1 and 0 <= self.kl_balance <= 1):
            raise ValueError("agent.discount must be in (0, 1], lam and kl_balance in [0, 1]")
        if self.init_beta <= 0 or self.target_kl < 0:
            raise ValueError("agent.init_beta must be > 0 and target_kl >= 0")


class RePo(Agent):
    name = "repo"
    config_class = RePoConfig
    config: RePoConfig
    conv_stacks = ("encoder",)
    # 79% of a state-RePo update is matrix products (RSSM, heads): bf16 reaches them all.
    autocast_update = True
    samples = "sequences"  # agent.batch_size of them, the release's 50
    # 64px (its unpadded encoder), short sequences, one update a step.
    tiny_settings = ("agent.belief_size=16", "agent.state_size=4", "agent.hidden_size=16",
                     "agent.batch_size=2", "agent.sequence_length=4", "agent.horizon=3",
                     "agent.train_every=1", "agent.train_steps=1")

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int,
                 config: RePoConfig | None = None):
        super().__init__(obs_shape, action_dim, config or RePoConfig())
        c = self.config
        self.encoder = self.make_encoder(obs_shape)
        self.rssm = RSSM(action_dim, self.encoder.dim, c.belief_size, c.state_size,
                         c.hidden_size)
        feature = c.belief_size + c.state_size
        self.reward_model = mlp(feature, c.hidden_size, 1, 3)
        self.value = mlp(feature, c.hidden_size, 1, 3)
        self.actor = TanhGaussianActor(feature, action_dim, c.hidden_size, 4)
        self.log_beta = nn.Parameter(torch.tensor(math.log(c.init_beta)))
        self.model_params = [*self.encoder.parameters(), *self.rssm.parameters(),
                             *self.reward_model.parameters()]
        self.model_optimizer = torch.optim.Adam(self.model_params, lr=c.model_lr)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr)
        self.value_optimizer = torch.optim.Adam(self.value.parameters(), lr=c.value_lr)
        self.beta_optimizer = torch.optim.Adam([self.log_beta], lr=c.beta_lr)
        self._filter: tuple[torch.Tensor, ...] | None = None

    def make_encoder(self, obs_shape: tuple[int, ...]) -> nn.Module:
        """The observation encoder (a module with its output width as `dim`): the
        release's frame encoder; the state control replaces it, as `embed`."""
        return FrameEncoder(obs_shape[-1])

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"model": self.model_optimizer, "actor": self.actor_optimizer,
                "value": self.value_optimizer, "beta": self.beta_optimizer}

    # A pre-training phase of none (`Pretrains`): the first burst comes at the seed phase's
    # end, on the schedule.
    def pretrain_length(self, seed_updates: int, seed_steps: int) -> int:
        return 0

    def pretrain_update(self, replay: ReplayBuffer, step: int, index: int) -> dict[str, float]:
        return self.update(replay, step)

    def pretrain_checkpoint_every(self) -> int:
        return 0

    def check_episode_length(self, agent_steps: int) -> None:
        if self.config.sequence_length > agent_steps:
            raise AldaError(f"agent.sequence_length={self.config.sequence_length} is longer "
                            f"than an episode ({agent_steps} agent steps at this action "
                            "repeat); sequences are stretches of one episode's steps")

    # ------------------------------------------------------------------ acting
    # The filter's belief while acting (`Recurrent`).
    def reset(self) -> None:
        self._filter = None

    def episode_state(self) -> dict[str, torch.Tensor]:
        if self._filter is None:
            return {}
        return dict(zip(("belief", "state", "action"), (t.clone() for t in self._filter)))

    def load_episode_state(self, state: dict[str, torch.Tensor]) -> None:
        self._filter = (tuple(state[k].to(self.device) for k in ("belief", "state", "action"))
                        if state else None)

    @torch.no_grad()
    def act(self, obs: np.ndarray, sample: bool) -> np.ndarray:
        single = obs.ndim == len(self.obs_shape)
        x = torch.as_tensor(obs[None] if single else obs, device=self.device)
        if self._filter is None or self._filter[0].shape[0] != x.shape[0]:
            self._filter = self.rssm.zeros(x.shape[0], self.action_dim, self.device)
        belief, state, action = self._filter
        with self.fast.autocast(self.device):  # the arithmetic of the training filter
            belief = self.rssm.next_belief(belief, state, action)
            post = self.rssm.posterior(belief, self.embed(x, compiled=False))
            state = post.rsample() if sample else post.mean
            feature = torch.cat([belief, state], -1)
            if sample:
                action, _ = self.actor.sample(feature)
            else:
                action = torch.tanh(self.actor(feature)[0])
        self._filter = (belief, state, action)
        a = action.cpu().numpy()
        return a[0] if single else a

    def embed(self, obs: torch.Tensor, compiled: bool = True) -> torch.Tensor:
        """Embeddings (N, dim) of the newest frame of each observation (N, 3k, H, W), or
        of single frames (N, 3, H, W). With `make_encoder`, the one place that reads
        observations: the state control (alda/agents/repo_state.py) replaces both."""
        return self.fast.run(self.encoder, obs[:, -3:], compiled=compiled)

    # ---------------------------------------------------------------- learning
    def observe(self, seq: SequenceBatch) -> dict[str, torch.Tensor]:
        """Run the filter over sequences (time first inside): beliefs, posterior samples,
        priors and posteriors at every frame. The filter restarts from zeros at the
        stretch's start and at every reset frame."""
        frames = seq.frames.transpose(0, 1)  # (L, B, 3, H, W)
        length, b = frames.shape[:2]
        embed = self.embed(frames.flatten(0, 1)).view(length, b, -1)
        is_first = seq.is_first.transpose(0, 1).float()[..., None]
        actions = seq.action.transpose(0, 1)
        belief, state, prev_action = self.rssm.zeros(b, self.action_dim, self.device)
        out: dict[str, list] = {k: [] for k in ("belief", "state", "prior", "post")}
        for t in range(length):
            keep = 1.0 - is_first[t]
            belief, state, prev_action = belief * keep, state * keep, prev_action * keep
            belief = self.rssm.next_belief(belief, state, prev_action)
            prior, post = self.rssm.prior(belief), self.rssm.posterior(belief, embed[t])
            state = post.rsample()
            for k, v in (("belief", belief), ("state", state), ("prior", prior),
                         ("post", post)):
                out[k].append(v)
            prev_action = actions[t]
        return {"belief": torch.stack(out["belief"]), "state": torch.stack(out["state"]),
                "prior": Normal(torch.stack([p.mean for p in out["prior"]]),
                                torch.stack([p.stddev for p in out["prior"]])),
                "post": Normal(torch.stack([p.mean for p in out["post"]]),
                               torch.stack([p.stddev for p in out["post"]]))}

    def model_losses(self, seq: SequenceBatch) -> tuple[torch.Tensor, torch.Tensor, dict]:
        """The model's loss (reward prediction + beta (KL - target)) and the multiplier's."""
        c = self.config
        filt = self.observe(seq)
        kl = balanced_kl(filt["post"], filt["prior"], c.kl_balance).mean()
        # The latent at t + 1 predicts the reward of the transition t -> t + 1, where the
        # frame has one (has_next) and t + 1 is the same episode.
        feature = torch.cat([filt["belief"], filt["state"]], -1)[1:]
        mask = seq.has_next.transpose(0, 1)[:-1].float()
        predicted = self.reward_model(feature).float().squeeze(-1)
        reward_loss = (0.5 * (predicted - seq.reward.transpose(0, 1)[:-1]) ** 2 * mask).sum() \
            / mask.sum().clamp(min=1)
        kl_loss, beta_loss = dual_losses(kl, self.log_beta, c.target_kl)
        return reward_loss + kl_loss, beta_loss, {
            "reward_loss": reward_loss, "kl": kl, "beta": self.log_beta.exp().detach(),
            "filter": filt}

    def imagine(self, belief: torch.Tensor, state: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """`horizon - 1` steps of the prior from the given states under the actor:
        features (H, N, b + s) start state included, and the actions' log-probabilities
        (H - 1, N). Model parameters get no gradient; the states carry the actions'."""
        feats, log_probs = [torch.cat([belief, state], -1)], []
        with frozen(self.encoder, self.rssm, self.reward_model):
            for _ in range(self.config.horizon - 1):
                action, log_prob = self.actor.sample(torch.cat([belief, state], -1).detach())
                belief = self.rssm.next_belief(belief, state, action)
                state = self.rssm.prior(belief).rsample()
                feats.append(torch.cat([belief, state], -1))
                log_probs.append(log_prob)
        return torch.stack(feats), torch.stack(log_probs), belief

    def actor_value_losses(self, filt: dict[str, torch.Tensor]
                           ) -> tuple[torch.Tensor, torch.Tensor, dict]:
        c = self.config
        belief = filt["belief"].detach().flatten(0, 1)
        state = filt["state"].detach().flatten(0, 1)
        feats, log_probs, _ = self.imagine(belief, state)
        imagined = feats[1:]  # the states the actions led to
        with frozen(self.reward_model, self.value):
            reward = self.reward_model(imagined).float().squeeze(-1)
            value = self.value(imagined).float().squeeze(-1)
        returns = lambda_return(reward[:-1], value[:-1], value[-1], c.discount, c.lam)
        entropy = -log_probs.mean()
        actor_loss = -returns.mean() - c.action_entropy * entropy
        v = self.value(imagined[:-1].detach()).float().squeeze(-1)
        value_loss = 0.5 * F.mse_loss(v, returns.detach())
        return actor_loss, value_loss, {"actor_loss": actor_loss, "value_loss": value_loss,
                                        "imagined_return": returns.mean(),
                                        "entropy": entropy}

    def train_step(self, seq: SequenceBatch) -> dict[str, float]:
        """One update: model, multiplier, then actor and value on imagined rollouts."""
        c = self.config
        seq = seq.to(self.device)
        # The forward passes in the run's precision (`autocast_update`); the backward
        # passes follow the forward's dtypes, parameters and optimiser state stay fp32.
        with self.fast.autocast(self.device):
            model_loss, beta_loss, m = self.model_losses(seq)
        filt = m.pop("filter")
        self.model_optimizer.zero_grad(set_to_none=True)
        model_loss.backward()
        nn.utils.clip_grad_norm_(self.model_params, c.grad_clip)
        self.model_optimizer.step()
        self.beta_optimizer.zero_grad(set_to_none=True)
        beta_loss.backward()
        self.beta_optimizer.step()

        with self.fast.autocast(self.device):
            actor_loss, value_loss, am = self.actor_value_losses(filt)
        self.actor_optimizer.zero_grad(set_to_none=True)
        actor_loss.backward()  # reaches the actor only: model and value were frozen
        nn.utils.clip_grad_norm_(self.actor.parameters(), c.grad_clip)
        self.actor_optimizer.step()
        self.value_optimizer.zero_grad(set_to_none=True)
        value_loss.backward()
        nn.utils.clip_grad_norm_(self.value.parameters(), c.grad_clip)
        self.value_optimizer.step()
        return {k: float(v.detach()) for k, v in {**m, **am}.items()}

    def update(self, replay: ReplayBuffer, step: int) -> dict[str, float]:
        """A burst of `train_steps` updates every `train_every` agent steps (the
        release's schedule: 0.2 updates per step); nothing in between."""
        c = self.config
        metrics: list[dict[str, float]] = []
        for _ in range(self.updates_at(step)):
            metrics.append(self.train_step(replay.sample_sequences(c.batch_size,
                                                                   c.sequence_length)))
        return {k: float(np.mean([m[k] for m in metrics])) for k in metrics[0]} if metrics else {}

    def updates_at(self, step: int) -> int:
        return 0 if step % self.config.train_every else self.config.train_steps


__all__ = ["RePo", "RePoConfig", "balanced_kl", "dual_losses", "lambda_return"]
