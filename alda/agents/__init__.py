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

A checkpoint (and a run's meta.json) records the agent's module and class. alda never
imports a module named in a checkpoint or run directory (those come from anyone: importing
one runs its code): `alda eval CKPT`, `alda analyze CKPT` and `--resume` find the agent by
name (built in, entry point, or `--import`ed), check that its class is the one recorded,
and otherwise say which module the run used and that `--import MODULE` loads it. A name is
registered once: a second class under a taken name is refused, so a module cannot replace
a built-in agent (or another package's) behind a run's config.
"""

from __future__ import annotations

import contextlib
import re
import sys
from collections.abc import Sequence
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
from alda.agents.repo_state import StateRePo
from alda.agents.sac import SAC, SACConfig
from alda.agents.sac_ae import SACAE
from alda.agents.sac_alda import SACALDA, ALDAConfig
from alda.agents.sac_state import StateSAC
from alda.agents.svea import SVEA
from alda.config import Config, SpeedConfig, agent_config, build_dataclass
from alda.errors import AldaError
from alda.run.checkpoint_files import load_checkpoint

AGENTS: dict[str, type[Agent]] = {}
# The modules imported because the user named them (`--import`, a sweep file's
# `imports:`), in order: what a worker process imports again (`worker_imports`).
USER_IMPORTS: list[str] = []


def _class_path(cls: Any) -> str:
    return f"{getattr(cls, '__module__', '?')}.{getattr(cls, '__qualname__', repr(cls))}"


def _shown(value: Any) -> str:
    """A value read from a file, fit for a one-line message: a dotted name as it is,
    anything else quoted (control characters escaped) and cut short."""
    if isinstance(value, str) and re.fullmatch(r"[A-Za-z_][\w.]{0,199}", value):
        return value
    text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


def register(cls: type[Agent]) -> type[Agent]:
    """Make agent class `cls` available as `agent_name=cls.name` (usable as a decorator).

    A name is taken once: the same class again is a no-op (a module imported twice, or
    reloaded), another class under a taken name is refused, so that no module replaces a
    built-in agent (or another package's) behind a run's config.yaml."""
    if not (isinstance(cls, type) and issubclass(cls, Agent)):
        raise AldaError(f"register({_class_path(cls)}): an agent is a subclass of "
                        "alda.agents.base.Agent (or of the SAC core, alda.agents.sac.SAC), "
                        f"got {type(cls).__name__} {_class_path(cls)}")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name or not hasattr(cls, "config_class"):
        raise AldaError(f"register({_class_path(cls)}): an agent class needs class "
                        "attributes `name` (a non-empty string) and `config_class`")
    taken = AGENTS.get(name)
    if taken is not None and taken is not cls and _class_path(taken) != _class_path(cls):
        raise AldaError(f"register({_class_path(cls)}): agent name {name!r} is taken by "
                        f"{_class_path(taken)}; give the new class another `name` (a run's "
                        "config.yaml names only the agent, so the two would be confused)")
    AGENTS[name] = cls
    return cls


# The built-in agents: name -> file. Two files are named for the paper's rows rather than
# for the agent name: `alda` is "SAC+ALDA" (sac_alda.py; `alda` alone is the package), and
# `sac` is "pixel SAC" (pixel_sac.py; sac.py is the SAC core every agent here builds on).
#   alda: sac_alda.py     alda_cg: alda_cg.py     alda_framestack: alda_framestack.py
#   sac: pixel_sac.py     qlae: qlae.py           bioae: bioae.py      sac_ae: sac_ae.py
#   svea: svea.py         darla: darla.py         repo: repo.py
# and the state-based controls (env.observation=state): sac_state: sac_state.py,
# repo_state: repo_state.py.
for _cls in (SACALDA, PixelSAC, ALDACriticGradients, ALDAFramestack, SACQLAE, SACBioAE,
             SACAE, SVEA, DARLA, RePo, StateSAC, StateRePo):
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
        except AldaError as exc:  # e.g. its register() refused a taken name
            raise AldaError(f"--import {module}: {exc}") from None
        except Exception as exc:
            raise AldaError(f"--import {module}: cannot import it ({type(exc).__name__}: "
                            f"{exc}); is it on PYTHONPATH or installed?") from None
        if module not in USER_IMPORTS:
            USER_IMPORTS.append(module)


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


def worker_imports(cls: type[Agent]) -> list[str]:
    """The modules a fresh process (evaluation workers, bench's default-allocator runs)
    imports to know agent `cls` as this process does: the ones the user named
    (`--import`, `imports:`), then the class's own module, which this process has
    imported already (a class registered here comes from alda, an installed entry point
    or code the user imported, never from a checkpoint)."""
    module = cls.__module__
    own = [module] if module in sys.modules and module != "__main__" else []
    return list(dict.fromkeys([*USER_IMPORTS, *own]))


def ensure_registered(name: str, modules: Sequence[str] | str = ()) -> type[Agent]:
    """In a fresh process: agent `name`'s class, after importing `modules` (what the parent
    process passes from `worker_imports`) when the name is neither registered nor an
    installed entry point. Never give it a module read from a file."""
    if name not in AGENTS and _from_entry_points(name) is None:
        import_agent_modules([modules] if isinstance(modules, str) else list(modules))
    return agent_class(name)


def agent_origin(cls: type[Agent]) -> dict[str, str]:
    """What a checkpoint records of where its agent lives."""
    return {"agent_module": cls.__module__, "agent_class": cls.__qualname__}


def ensure_from_record(record: dict[str, Any], where: str) -> type[Agent]:
    """The registered class of the agent a checkpoint (or a run's meta.json) recorded.

    Nothing the record names is imported: the agent must be known already, built in, by an
    installed package's entry point, or by a module the user imported (`--import`). Else
    one error naming the agent, class and module the run used and `--import MODULE`. The
    recorded module and class, where there are (older checkpoints have none), must be the
    registered class's: another class under the same name is refused, naming both."""
    name = str(record.get("agent_name"))
    module, cls_name = record.get("agent_module"), record.get("agent_class")
    used = (f" (class {_shown(cls_name)} in module {_shown(module)})"
            if module or cls_name else "")
    cls = AGENTS.get(name) or _from_entry_points(name)  # an entry point's failure: its own
    if cls is None:
        how = (f"--import {_shown(module)}" if module else "--import MODULE (the module that "
               "registers it)")
        raise AldaError(f"{where} was written by agent {name!r}{used}, which is not "
                        "registered here. alda does not import a module that a checkpoint "
                        f"or run directory names (that would run its code): if you trust "
                        f"that code, pass {how} to load it, or install the package that "
                        f"declares the agent (entry point group {ENTRY_POINT_GROUP})")
    if (module and module != cls.__module__) or (cls_name and cls_name != cls.__qualname__):
        raise AldaError(f"{where} was written by agent {name!r} of class {_shown(cls_name)} "
                        f"in module {_shown(module)}, but {name!r} here is "
                        f"{_class_path(cls)}; refusing to load its weights into another "
                        f"class (load it where {name!r} is the class that wrote it)")
    return cls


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
         speed: SpeedConfig | dict[str, Any] | None = None,
         batch_size: int | None = None) -> Agent:
    """Build agent `name`. `config` is its config dataclass (used as it is), a dict of
    overrides (checked and built once), or None; `speed` the speed section (a SpeedConfig
    or a dict; None: fp32 eager); `batch_size` the transitions per update of an agent that
    samples transitions (None: its default, 128; an agent of sequences takes its own from
    its config, and refuses one here)."""
    cls = agent_class(name)
    if batch_size is not None and cls.samples != "transitions":
        raise AldaError(f"agent {name} samples {cls.samples}, its own batch of them "
                        "(agent.batch_size): it takes no batch of transitions")
    agent = cls(obs_shape, action_dim, agent_config(cls.config_class, config))
    if batch_size is not None:
        set_batch_size(agent, batch_size)
    if speed is not None:
        agent.use_speed(speed if isinstance(speed, SpeedConfig) else
                        build_dataclass(SpeedConfig, speed, prefix="speed"))
    return agent


def transition_batch(cfg: Config) -> int | None:
    """A run's train.batch_size, the protocol's transitions per update, for an agent that
    samples transitions; None for one that samples its own batch of sequences (RePo)."""
    return cfg.train.batch_size if agent_class(cfg.agent_name).samples == "transitions" \
        else None


def set_batch_size(agent: Agent, batch_size: int) -> None:
    """The transitions per update of an agent that samples transitions (`self.batch_size`,
    what the SAC core draws)."""
    if int(batch_size) < 1:
        raise AldaError(f"the batch size must be >= 1, got {batch_size}")
    agent.batch_size = int(batch_size)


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
    state = checkpoint if isinstance(checkpoint, dict) else load_checkpoint(checkpoint, device)
    cls = ensure_from_record(state, f"checkpoint {checkpoint}"
                             if not isinstance(checkpoint, dict) else "checkpoint")
    cfg = build_dataclass(Config, state["config"])
    cfg.agent = agent_config(cls.config_class, cfg.agent)  # built once, kept in the config
    agent = cls(tuple(state["obs_shape"]), state["action_dim"], cfg.agent)
    batch = transition_batch(cfg)
    if batch is not None:  # it goes on with its run's batch
        set_batch_size(agent, batch)
    agent.use_speed(cfg.speed)
    agent.to(device)
    try:
        agent.load_train_state(state["agent"])
    except (KeyError, RuntimeError, ValueError) as exc:
        where = checkpoint if not isinstance(checkpoint, dict) else "checkpoint"
        raise AldaError(f"{where} does not fit a {state['agent_name']} agent: "
                        f"{str(exc).splitlines()[0][:200]}") from None
    return LoadedAgent(agent, cfg, state)


__all__ = ["AGENTS", "ENTRY_POINT_GROUP", "USER_IMPORTS", "Agent", "ALDAConfig",
           "LoadedAgent", "SAC", "SACALDA", "SACConfig", "agent_class", "agent_origin",
           "config_classes", "ensure_from_record", "ensure_registered",
           "import_agent_modules", "load_agent", "make", "register", "set_batch_size",
           "transition_batch", "worker_imports"]
