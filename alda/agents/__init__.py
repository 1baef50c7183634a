"""Agent registry: `make(name, obs_shape, action_dim, config=None)`, `register(cls)`, and
`load_agent(checkpoint)`, the one way an agent is rebuilt from a checkpoint.

A new agent (baseline, ablation, your own) is one file: a subclass of
`alda.agents.base.Agent` (or of the SAC core, `alda.agents.sac.SAC`) with a config
dataclass. It then shares the training loop, replay buffer, evaluation, checkpoints,
`alda eval`, `alda analyze`, `alda bench` and `alda sweep`. The harness finds it in one of
three ways (docs/agents.md, "Write your own agent"):

- built in: registered below;
- an installed package that declares it in the entry-point group `alda.agents`
  (`toy = "mypkg.toy:ToyAgent"` under `[project.entry-points."alda.agents"]`): found by
  name on first use, no flag needed;
- a module that calls `register` when imported: `--import mypkg.toy` on any command (or
  `imports:` in a sweep file).

A checkpoint records the agent's module and class, so `alda eval CKPT` and `--resume`
import it again without flags where it is importable, and say what to install or import
where it is not.
"""

from __future__ import annotations

import contextlib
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
from alda.config import Config, SpeedConfig, build_dataclass
from alda.errors import AldaError

AGENTS: dict[str, type[Agent]] = {}


def register(cls: type[Agent]) -> type[Agent]:
    """Make agent class `cls` available as `agent_name=cls.name` (usable as a decorator)."""
    if not getattr(cls, "name", None) or not hasattr(cls, "config_class"):
        raise TypeError(f"{cls.__name__} needs class attributes `name` and `config_class`")
    AGENTS[cls.name] = cls
    return cls


# The built-in agents: name -> file. Two files are named for the paper's rows rather than
# for the agent name: `alda` is "SAC+ALDA" (sac_alda.py; `alda` alone is the package), and
# `sac` is "pixel SAC" (pixel_sac.py; sac.py is the SAC core every agent here builds on).
#   alda: sac_alda.py     alda_cg: alda_cg.py     alda_framestack: alda_framestack.py
#   sac: pixel_sac.py     qlae: qlae.py           bioae: bioae.py      sac_ae: sac_ae.py
#   svea: svea.py         darla: darla.py         repo: repo.py
for _cls in (SACALDA, PixelSAC, ALDACriticGradients, ALDAFramestack, SACQLAE, SACBioAE,
             SACAE, SVEA, DARLA, RePo):
    register(_cls)


ENTRY_POINT_GROUP = "alda.agents"


def _from_entry_points(name: str) -> type[Agent] | None:
    """The agent an installed package declares as `name` in the `alda.agents` group."""
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name != name:
            continue
        try:
            cls = ep.load()
        except Exception as exc:  # the package's import failed: say which and why
            raise AldaError(f"agent {name!r} is declared by entry point {ep.value!r} (group "
                            f"{ENTRY_POINT_GROUP}), which fails to import: "
                            f"{type(exc).__name__}: {exc}") from None
        if not (isinstance(cls, type) and issubclass(cls, Agent)):
            raise AldaError(f"entry point {name} = {ep.value!r} (group {ENTRY_POINT_GROUP}) "
                            "is not an alda Agent subclass")
        if getattr(cls, "name", None) != name:
            raise AldaError(f"entry point {name} = {ep.value!r} names a class whose `name` is "
                            f"{getattr(cls, 'name', None)!r}; the two must agree")
        return register(cls)
    return None


def import_agent_modules(modules: list[str] | tuple[str, ...]) -> None:
    """Import the modules that register agents (`--import MODULE`), one clear error for a
    module that cannot be imported."""
    import importlib

    for module in modules:
        try:
            importlib.import_module(module)
        except Exception as exc:
            raise AldaError(f"--import {module}: cannot import it ({type(exc).__name__}: "
                            f"{exc}); is it on PYTHONPATH or installed?") from None


def entry_point_names() -> list[str]:
    """Agent names installed packages declare (not yet imported)."""
    from importlib.metadata import entry_points

    return sorted(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP))


def agent_class(name: str) -> type[Agent]:
    if name not in AGENTS:
        cls = _from_entry_points(name)
        if cls is not None:
            return cls
        accepted = sorted(set(AGENTS) | set(entry_point_names()))
        raise AldaError(f"unknown agent {name!r}; accepted: {', '.join(accepted)} (an agent "
                        f"of another package: install it with an entry point in group "
                        f"{ENTRY_POINT_GROUP}, or --import the module that registers it)")
    return AGENTS[name]


def ensure_registered(name: str, module: str) -> None:
    """In a fresh process (evaluation workers, bench's default-allocator runs, Ray
    workers): import the module that registers agent `name` if it is not known yet."""
    if name not in AGENTS and _from_entry_points(name) is None:
        import importlib

        importlib.import_module(module)


def agent_origin(cls: type[Agent]) -> dict[str, str]:
    """What a checkpoint records of where its agent lives."""
    return {"agent_module": cls.__module__, "agent_class": cls.__qualname__}


def ensure_from_record(record: dict[str, Any], where: str) -> None:
    """Make the agent a checkpoint (or run) recorded importable again: by name, by entry
    point, else by importing its recorded module; one error saying what to install or
    import when none works."""
    name = str(record.get("agent_name"))
    if name in AGENTS or _from_entry_points(name) is not None:
        return
    module, cls_name = record.get("agent_module"), record.get("agent_class")
    if module:
        import importlib

        try:
            importlib.import_module(module)
        except Exception as exc:
            raise AldaError(f"{where} was written by agent {name!r} (class {cls_name} in "
                            f"module {module}), which cannot be imported here "
                            f"({type(exc).__name__}: {exc}): install the package that "
                            f"provides it, or put it on PYTHONPATH and pass --import "
                            f"{module}") from None
        if name in AGENTS:
            return
    hint = (f" (class {cls_name} in module {module}, which registers no agent of that "
            "name)" if module else "")
    raise AldaError(f"{where} was written by agent {name!r}{hint}, which is not registered "
                    "here: install the package that provides it (entry point group "
                    f"{ENTRY_POINT_GROUP}) or pass --import MODULE")


def config_classes() -> dict[str, type]:
    """{agent name: its config dataclass}, what `alda.config` validates agent keys with:
    the registered agents and those installed packages declare (an entry point that fails
    to import is left out here; naming that agent gives its error)."""
    for name in entry_point_names():
        if name not in AGENTS:
            with contextlib.suppress(AldaError):
                _from_entry_points(name)
    return {name: cls.config_class for name, cls in AGENTS.items()}


def make(name: str, obs_shape: tuple[int, ...], action_dim: int, config: Any = None,
         speed: SpeedConfig | dict[str, Any] | None = None) -> Agent:
    """Build agent `name`. `config` is its config dataclass, a dict of overrides, or None;
    `speed` the speed section (a SpeedConfig or a dict; None: fp32 eager)."""
    cls = agent_class(name)
    if config is None or isinstance(config, dict):
        config = build_dataclass(cls.config_class, config or {}, prefix="agent")
    agent = cls(obs_shape, action_dim, config)
    if speed is not None:
        agent.use_speed(speed if isinstance(speed, SpeedConfig) else
                        build_dataclass(SpeedConfig, speed, prefix="speed"))
    return agent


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
    ensure_from_record(state, str(checkpoint) if not isinstance(checkpoint, dict)
                       else "checkpoint")
    cfg = build_dataclass(Config, state["config"])
    cls = agent_class(state["agent_name"])
    agent = cls(tuple(state["obs_shape"]), state["action_dim"],
                build_dataclass(cls.config_class, cfg.agent, prefix="agent"))
    agent.use_speed(cfg.speed)
    agent.to(device)
    try:
        agent.load_train_state(state["agent"])
    except (KeyError, RuntimeError, ValueError) as exc:
        where = checkpoint if not isinstance(checkpoint, dict) else "checkpoint"
        raise AldaError(f"{where} does not fit a {state['agent_name']} agent: "
                        f"{str(exc).splitlines()[0][:200]}") from None
    return LoadedAgent(agent, cfg, state)


__all__ = ["AGENTS", "ENTRY_POINT_GROUP", "Agent", "ALDAConfig", "LoadedAgent", "SAC",
           "SACALDA", "SACConfig", "agent_class", "agent_origin", "config_classes",
           "ensure_from_record", "ensure_registered", "import_agent_modules", "load_agent",
           "make", "register"]
