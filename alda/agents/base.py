"""The interface every agent implements, so ALDA, its ablations and the baselines share
one training loop, one replay buffer and one evaluation."""

from __future__ import annotations

import abc
import contextlib
from collections.abc import Iterator
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
import torch
from torch import nn

from alda.config import SpeedConfig
from alda.errors import AldaError
from alda.networks import conv_layers, run_in_channels_last
from alda.perf.fastpath import FastPath
from alda.replay import ReplayBuffer


class Agent(nn.Module, abc.ABC):
    """An off-policy pixel agent.

    Subclasses define `name`, `config_class` (a dataclass validated by `alda.config`),
    build their networks and optimisers in `__init__`, and implement `act`, `update` and
    `optimizers`. An agent with convolutional stacks names them in `conv_stacks` and runs
    them through `self.fast` (`self.fast.encode(self.encoder, frames)`): the run's `speed`
    section (bf16, torch.compile, channels-last layers) then applies to it. The module's
    `state_dict` holds every network; `optimizers()` names every optimiser, so checkpoints
    and resume need nothing agent-specific. Register a new agent with
    `alda.agents.register`.

    The training loop calls `act` every step, the pre-training phase once when the random
    seed phase ends, then `update(replay, step)` once per agent step; the agent pulls what
    it needs from the replay buffer, in batches of its own size (`samples`). Optional
    capabilities are small protocols below, checked by type: `Recurrent` (state while
    acting), `Pretrains` (a pre-training phase of its own), and what `alda analyze` reads
    (`FrameLatents`, `LatentModel`, `DecodesLatents`).
    """

    name: ClassVar[str]
    config_class: ClassVar[type]
    # Attribute paths of the conv stacks `self.fast` runs (e.g. ("encoder", "decoder")):
    # what the speed section applies to. An agent without any takes fp32 eager only.
    conv_stacks: ClassVar[tuple[str, ...]] = ()
    # True for an agent whose update runs whole in the speed section's precision
    # (torch.autocast around it, fp32 parameters, losses and distributions): one whose
    # cost is dense layers rather than conv stacks (RePo's recurrent model).
    autocast_update: ClassVar[bool] = False
    # What the agent reads from the environment (env.observation): "pixels", or "state"
    # for the state-based controls (sac_state, repo_state) on the task's state vector.
    observation: ClassVar[str] = "pixels"
    # What `update` draws from the replay: "transitions" (the run's train.batch_size of
    # them, a protocol setting the same for every agent, which `make(..., batch_size=)`
    # hands to the agent as `self.batch_size`) or "sequences" (an agent's own batch of
    # them, RePo's agent.batch_size; train.batch_size does not apply).
    samples: ClassVar[str] = "transitions"
    # Overrides that make a run of this agent take seconds (small frames and networks):
    # the per-agent tests run every registered agent with them (tests/test_agents.py).
    tiny_settings: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def report_label(cls, agent_config: dict[str, Any]) -> str:
        """How `alda report` names a run of this agent, from its config.yaml's `agent`
        section: the agent's name, unless a setting makes it another variant of the
        method (SVEA's augmentation)."""
        return cls.name

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int, config: Any):
        super().__init__()
        self.obs_shape = tuple(obs_shape)
        self.action_dim = int(action_dim)
        self.config = config
        # fp32 eager until the harness applies the run's speed section (`use_speed`).
        self.speed, self.fast = SpeedConfig(), FastPath()

    def conv_layers(self) -> dict[str, nn.Module]:
        """The convolutions of the conv stacks by name ("encoder.convs.0"): the names
        `speed.channels_last_layers` takes."""
        return {f"{stack}.{name}": m for stack in self.conv_stacks
                for name, m in conv_layers(self.get_submodule(stack)).items()}

    def use_speed(self, speed: SpeedConfig) -> Agent:
        """Apply a run's speed section: its precision and compilation to `self.fast`, and
        channels-last to the named conv layers and to their twins in a target stack
        (`encoder_target.convs.0` for `encoder.convs.0`). Same mathematics (tested per
        agent); refused where it cannot apply."""
        if not self.conv_stacks:
            inapplicable = [name for name, set_ in (
                (f"speed.precision={speed.precision}",
                 speed.precision == "bf16" and not self.takes_precision()),
                (f"speed.compile={speed.compile}", speed.compile != "off"),
                ("speed.channels_last_layers", bool(speed.channels_last_layers))) if set_]
            if inapplicable:
                raise AldaError(f"agent {self.name} runs no conv stack through the fast "
                                f"path (its class names no conv_stacks): "
                                f"{', '.join(inapplicable)} would do nothing for it; leave "
                                "speed.compile off and speed.channels_last_layers empty"
                                + ("" if self.takes_precision()
                                   else ", speed.precision at auto or fp32"))
        layers = self.conv_layers()
        unknown = [n for n in speed.channels_last_layers if n not in layers]
        if unknown:
            raise AldaError(f"speed.channels_last_layers: {self.name} has no conv layer "
                            f"{unknown[0]!r}; its layers: {', '.join(layers)}")
        for name in speed.channels_last_layers:
            run_in_channels_last(layers[name])
            stack, _, rest = name.partition(".")
            twin = f"{stack}_target.{rest}"
            with contextlib.suppress(AttributeError):
                run_in_channels_last(self.get_submodule(twin))
        self.speed, self.fast = speed, FastPath(speed.precision, speed.compile)
        return self

    @classmethod
    def takes_precision(cls) -> bool:
        """Whether speed.precision reaches any of the agent's arithmetic: through its
        conv stacks, or its whole update (`autocast_update`). A class's answer: an
        instance may add conv stacks (DARLA's DAE), never remove them."""
        return bool(cls.conv_stacks) or cls.autocast_update

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    @abc.abstractmethod
    def act(self, obs: np.ndarray, sample: bool) -> np.ndarray:
        """Action(s) in [-1, 1] for uint8 observation(s) (3k, H, W) or (N, 3k, H, W):
        a policy sample when `sample`, else the mean action (evaluation)."""

    def check_episode_length(self, agent_steps: int) -> None:
        """Raise AldaError when the agent's settings do not fit episodes of this many agent
        steps (a sequence longer than an episode, say). Default: anything fits."""

    @abc.abstractmethod
    def update(self, replay: ReplayBuffer, step: int) -> dict[str, float]:
        """One gradient update at agent step `step`, on data the agent samples from
        `replay` (transitions, sequences, several views...); returns scalar metrics."""

    def updates_at(self, step: int) -> int:
        """Model updates the call to `update` at agent step `step` makes: train.csv's
        `updates` column counts these. Default: one per call; an agent that updates in
        bursts (RePo) overrides it."""
        return 1

    @abc.abstractmethod
    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Every optimiser by name (for checkpoints)."""

    def train_state(self) -> dict[str, Any]:
        return {"networks": self.state_dict(),
                "optimizers": {k: o.state_dict() for k, o in self.optimizers().items()}}

    def load_train_state(self, state: dict[str, Any]) -> None:
        self.load_state_dict(state["networks"])
        for k, opt in self.optimizers().items():
            opt.load_state_dict(state["optimizers"][k])


# ------------------------------------------------------- optional capabilities, by type
# An agent has a capability when its class implements the protocol's methods; the loop and
# `alda analyze` check with isinstance (issubclass for a class), and what lacks one takes
# the default below or is skipped, with the reason `lacks` gives.
@runtime_checkable
class FrameLatents(Protocol):
    """Latents `alda analyze` reads."""

    def frame_latents(self, obs: torch.Tensor) -> torch.Tensor:
        """uint8 stacks (B, 3k, H, W) -> the latents the agent computes per frame,
        (B, k, L), oldest frame first (an agent that encodes the whole stack: (B, 1, L))."""


@runtime_checkable
class LatentModel(Protocol):
    """A latent model between the frame latents and what the heads read."""

    def latent_model(self) -> nn.Module:
        """The module that maps those latents to what the heads read (ALDA's association,
        QLAE's quantisation, BioAE's rectification), applied per latent vector."""


@runtime_checkable
class DecodesLatents(Protocol):
    """A decoder of latents back to frames."""

    def decode_latents(self, z: torch.Tensor) -> torch.Tensor:
        """(N, L) latents (after the latent model, where there is one) -> the newest
        frame they decode to, uint8 (N, 3, H, W)."""


@runtime_checkable
class Pretrains(Protocol):
    """A pre-training phase of its own, run once when the seed phase ends (the loop logs,
    checkpoints and resumes it by index). Without one, the phase is the seed-update
    burst: `train.seed_updates` ordinary updates at the seed phase's last step."""

    def pretrain_length(self, seed_updates: int, seed_steps: int) -> int:
        """Updates of the phase (`seed_steps` random-action steps are in the replay)."""

    def pretrain_update(self, replay: ReplayBuffer, step: int, index: int
                        ) -> dict[str, float]:
        """Update `index` of the phase."""

    def pretrain_checkpoint_every(self) -> int:
        """Updates between the phase's checkpoints (0: only when the run is stopped)."""


@runtime_checkable
class Recurrent(Protocol):
    """State kept while acting (a recurrent filter's belief)."""

    def reset(self) -> None:
        """Clear it: called at every episode start, in training and evaluation."""

    def episode_state(self) -> dict[str, torch.Tensor]:
        """It, for a checkpoint taken mid-episode and around an evaluation inside a
        training episode."""

    def load_episode_state(self, state: dict[str, torch.Tensor]) -> None:
        """Restore what `episode_state` returned."""


# What `alda analyze` reads, and how it says an agent has not got it.
ANALYSIS_PARTS: dict[type, str] = {FrameLatents: "has no per-frame latent",
                                   LatentModel: "has no latent model",
                                   DecodesLatents: "has no decoder"}


def lacks(agent: Agent | type[Agent], capability: type) -> str | None:
    """Why `agent` (an agent or its class) has not the analysis part `capability`, or
    None where it has it."""
    cls = agent if isinstance(agent, type) else type(agent)
    if issubclass(cls, capability):
        return None
    if cls.observation == "state":  # the state-based controls
        return (f"{cls.name} reads the task's state vector, not frames: it "
                f"{ANALYSIS_PARTS[capability]}")
    return f"{cls.name} {ANALYSIS_PARTS[capability]}"


def reset_episode(agent: Agent) -> None:
    """An episode starts: a recurrent agent clears its state."""
    if isinstance(agent, Recurrent):
        agent.reset()


def episode_state(agent: Agent) -> dict[str, torch.Tensor]:
    """What a recurrent agent keeps across an episode's steps; nothing for others."""
    return agent.episode_state() if isinstance(agent, Recurrent) else {}


def load_episode_state(agent: Agent, state: dict[str, torch.Tensor]) -> None:
    if isinstance(agent, Recurrent):
        agent.load_episode_state(state)


def pretrain_length(agent: Agent, seed_updates: int, seed_steps: int) -> int:
    """Updates of the pre-training phase: the agent's own, or the seed-update burst."""
    if isinstance(agent, Pretrains):
        return agent.pretrain_length(seed_updates, seed_steps)
    return seed_updates


def pretrain_update(agent: Agent, replay: ReplayBuffer, step: int, index: int
                    ) -> dict[str, float]:
    """Update `index` of the pre-training phase: the agent's own, or an ordinary update."""
    if isinstance(agent, Pretrains):
        return agent.pretrain_update(replay, step, index)
    return agent.update(replay, step)


def pretrain_checkpoint_every(agent: Agent) -> int:
    """Pre-training updates between checkpoints (0: only when the run is stopped)."""
    return agent.pretrain_checkpoint_every() if isinstance(agent, Pretrains) else 0


@contextlib.contextmanager
def frozen(*modules: nn.Module) -> Iterator[None]:
    """Temporarily stop parameters from collecting gradient (saves the backward work
    through, e.g., the critic when only the actor is trained)."""
    params = [p for m in modules for p in m.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


def soft_update(net: nn.Module, target: nn.Module, tau: float) -> None:
    """target <- tau * net + (1 - tau) * target, parameters and buffers."""
    with torch.no_grad():
        for p, tp in zip(net.parameters(), target.parameters()):
            tp.lerp_(p, tau)
        for b, tb in zip(net.buffers(), target.buffers()):
            tb.copy_(b)


def fused_optimizer(cls: type[torch.optim.Optimizer], params: Any, **kwargs: Any
                    ) -> torch.optim.Optimizer:
    """`cls(params, fused=True, ...)`: Adam/AdamW's single-kernel step (the same
    algorithm, fewer passes over the weights; on CPU since PyTorch 2.4), else the default."""
    params = list(params)
    try:
        return cls(params, fused=True, **kwargs)
    except (RuntimeError, TypeError, ValueError):
        return cls(params, **kwargs)
