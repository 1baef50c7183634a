"""Agent registry: `make(name, obs_shape, action_dim, config=None)`.

New agents (baselines, ablations) subclass `alda.agents.base.Agent` and register here;
they then share the training loop, replay buffer and evaluation.
"""

from __future__ import annotations

from typing import Any

from alda.agents.base import Agent, Batch
from alda.agents.sac_alda import SACALDA, ALDAConfig
from alda.errors import AldaError

AGENTS: dict[str, type[Agent]] = {SACALDA.name: SACALDA}


def agent_class(name: str) -> type[Agent]:
    if name not in AGENTS:
        raise AldaError(f"unknown agent {name!r}; accepted: {', '.join(sorted(AGENTS))}")
    return AGENTS[name]


def make(name: str, obs_shape: tuple[int, ...], action_dim: int, config: Any = None) -> Agent:
    """Build agent `name`. `config` is its config dataclass, a dict of overrides, or None."""
    from alda.config import build_dataclass

    cls = agent_class(name)
    if config is None or isinstance(config, dict):
        config = build_dataclass(cls.config_class, config or {}, prefix="agent")
    return cls(obs_shape, action_dim, config)


__all__ = ["AGENTS", "Agent", "Batch", "ALDAConfig", "SACALDA", "agent_class", "make"]
