"""Agent registry: `make(name, obs_shape, action_dim, config=None)`, `register(cls)`, and
`load_agent(checkpoint)`, the one way an agent is rebuilt from a checkpoint.

A new agent (baseline, ablation) is one file: a subclass of `alda.agents.base.Agent` (or
of the SAC core, `alda.agents.sac.SAC`) with a config dataclass, registered here or by
calling `register` from anywhere. It then shares the training loop, replay buffer,
evaluation, checkpoints, `alda eval`, `alda analyze` and `alda bench`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from alda.agents.alda_cg import ALDACriticGradients
from alda.agents.alda_framestack import ALDAFramestack
from alda.agents.base import Agent
from alda.agents.bioae import SACBioAE
from alda.agents.darla import DARLA
from alda.agents.pixel_sac import PixelSAC
from alda.agents.qlae import SACQLAE
from alda.agents.repo import RePo
from alda.agents.sac import SAC, SACConfig
from alda.agents.sac_ae import SACAE
from alda.agents.sac_alda import SACALDA, ALDAConfig
from alda.agents.svea import SVEA
from alda.config import Config, build_dataclass
from alda.errors import AldaError

AGENTS: dict[str, type[Agent]] = {}


def register(cls: type[Agent]) -> type[Agent]:
    """Make agent class `cls` available as `agent_name=cls.name` (usable as a decorator)."""
    if not getattr(cls, "name", None) or not hasattr(cls, "config_class"):
        raise TypeError(f"{cls.__name__} needs class attributes `name` and `config_class`")
    AGENTS[cls.name] = cls
    return cls


for _cls in (SACALDA, PixelSAC, ALDACriticGradients, ALDAFramestack, SACQLAE, SACBioAE,
             SACAE, SVEA, DARLA, RePo):
    register(_cls)


def agent_class(name: str) -> type[Agent]:
    if name not in AGENTS:
        raise AldaError(f"unknown agent {name!r}; accepted: {', '.join(sorted(AGENTS))}")
    return AGENTS[name]


def ensure_registered(name: str, module: str) -> None:
    """In a fresh process (evaluation workers, bench's default-allocator runs): import the
    module that registers agent `name` if it is not a built-in one."""
    if name not in AGENTS:
        import importlib

        importlib.import_module(module)


def config_classes() -> dict[str, type]:
    """{agent name: its config dataclass}, what `alda.config` validates agent keys with."""
    return {name: cls.config_class for name, cls in AGENTS.items()}


def make(name: str, obs_shape: tuple[int, ...], action_dim: int, config: Any = None) -> Agent:
    """Build agent `name`. `config` is its config dataclass, a dict of overrides, or None."""
    cls = agent_class(name)
    if config is None or isinstance(config, dict):
        config = build_dataclass(cls.config_class, config or {}, prefix="agent")
    return cls(obs_shape, action_dim, config)


@dataclass
class LoadedAgent:
    agent: Agent
    config: Config  # the run's whole config
    state: dict[str, Any]  # the checkpoint's raw state (step, rng states, ...)

    @property
    def step(self) -> int:
        return int(self.state["step"])


def load_agent(checkpoint: str | Path | dict[str, Any],
               device: str | torch.device = "cpu") -> LoadedAgent:
    """The agent of a checkpoint (a path, or a state already loaded), with its weights and
    optimiser states, on `device`, and the run's config."""
    from alda.checkpoint import load_checkpoint

    state = checkpoint if isinstance(checkpoint, dict) else load_checkpoint(checkpoint, device)
    cfg = build_dataclass(Config, state["config"])
    cls = agent_class(state["agent_name"])
    agent = cls(tuple(state["obs_shape"]), state["action_dim"],
                build_dataclass(cls.config_class, cfg.agent, prefix="agent"))
    agent.to(device)
    try:
        agent.load_train_state(state["agent"])
    except (KeyError, RuntimeError, ValueError) as exc:
        where = checkpoint if not isinstance(checkpoint, dict) else "checkpoint"
        raise AldaError(f"{where} does not fit a {state['agent_name']} agent: "
                        f"{str(exc).splitlines()[0][:200]}") from None
    return LoadedAgent(agent, cfg, state)


__all__ = ["AGENTS", "Agent", "ALDAConfig", "LoadedAgent", "SAC", "SACALDA", "SACConfig",
           "agent_class", "config_classes", "ensure_registered", "load_agent", "make", "register"]
