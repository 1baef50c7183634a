"""Run configuration: dataclasses, YAML presets, `key=value` overrides, validation.

Everything is checked before a run starts: unknown keys (with the closest valid name),
wrong types, impossible values. Errors are `AldaError`s with one clear message.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml

from alda.errors import AldaError


@dataclass
class EnvConfig:
    task: str = "cartpole-balance"
    action_repeat: int | None = None  # None: the paper's per-task default
    frame_stack: int = 3
    image_size: int = 64
    colors: str | None = None  # colour presets file for color_easy / color_hard
    videos: str | None = None  # mp4 folder or DAVIS tree for the video suites / distracting_cs
    intensity: float = 0.025  # distracting_cs difficulty


@dataclass
class TrainConfig:
    steps: int = 500_000  # agent steps
    seed_steps: int = 1000  # random actions before learning
    seed_updates: int | None = None  # updates run at once when seeding ends (None: seed_steps)
    batch_size: int = 128
    buffer_capacity: int = 1_000_000
    eval_every: int = 10_000
    eval_episodes: int = 10
    eval_suites: list[str] = field(default_factory=lambda: ["train", "color_hard",
                                                            "distracting_cs"])
    eval_workers: int = 0  # 0: evaluate in this process; N: N worker processes
    eval_video: bool = False
    checkpoint_every: int = 50_000
    keep_checkpoints: int = 2
    save_buffer: bool = True  # save the replay buffer with checkpoints (exact resume)
    log_every: int = 1000
    seed: int = 0
    device: str = "auto"
    deterministic: bool = False
    threads: int = 0  # torch intra-op threads; 0: leave torch's default
    # Stop training at the first episode end after this many minutes of the run's training
    # wall-clock (summed over resumes), then evaluate, checkpoint and summarise as at the
    # last step; 0: no limit. The final evaluation comes on top of the limit.
    time_limit_min: float = 0.0


@dataclass
class Config:
    agent_name: str = "alda"
    env: EnvConfig = field(default_factory=EnvConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    agent: dict[str, Any] = field(default_factory=dict)  # validated by the agent's config class


# ------------------------------------------------------------------ type checking


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is list:
        return f"list[{_type_name(typing.get_args(tp)[0])}]"
    if tp is type(None):
        return "null"
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Return `value` as type `tp`, or raise AldaError naming the key and expected type."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        if value in typing.get_args(tp):
            return value
    elif origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(tp):
            try:
                return _coerce(value, arg, key)
            except AldaError:
                continue
    elif origin is list:
        if isinstance(value, str):
            value = [v for v in value.split(",") if v]
        if isinstance(value, (list, tuple)):
            (item,) = typing.get_args(tp)
            return [_coerce(v, item, key) for v in value]
    elif tp is type(None):
        if value is None:
            return None
    elif tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif tp is str:
        if isinstance(value, (str, Path)):
            return str(value)
    elif dataclasses.is_dataclass(tp):
        if isinstance(value, dict):
            return build_dataclass(tp, value, prefix=key)
    elif tp is dict or typing.get_origin(tp) is dict:
        if isinstance(value, dict):
            return dict(value)
    raise AldaError(f"{key}: expected {_type_name(tp)}, got {value!r}")


def build_dataclass(cls: type, values: dict[str, Any], prefix: str = "") -> Any:
    """Instantiate dataclass `cls` from `values`, checking keys and types; runs the
    class's `validate()` if it has one."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    for key, value in values.items():
        full = f"{prefix}.{key}" if prefix else key
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1)
            hint = f" (did you mean {prefix + '.' if prefix else ''}{close[0]}?)" if close else ""
            raise AldaError(f"unknown config key {full!r}{hint}; valid keys under "
                            f"{prefix or 'the top level'}: {', '.join(names)}")
        kwargs[key] = _coerce(value, hints[key], full)
    obj = cls(**kwargs)
    if hasattr(obj, "validate"):
        try:
            obj.validate()
        except ValueError as exc:
            raise AldaError(str(exc)) from None
    return obj


def to_dict(cfg: Any) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


# ----------------------------------------------------------------- presets, overrides


def preset_names() -> list[str]:
    files = resources.files("alda") / "configs"
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".yaml"))


def load_preset(name_or_path: str) -> dict[str, Any]:
    """A built-in preset by name (e.g. `walker_walk`, `cpu`) or a YAML file path."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise AldaError(f"config file not found: {path}")
        text = path.read_text()
    else:
        name = name_or_path.replace("-", "_")
        if name not in preset_names():
            raise AldaError(f"unknown config {name_or_path!r}; built-in presets: "
                            f"{', '.join(preset_names())} (or a path to a .yaml file)")
        text = (resources.files("alda") / "configs" / f"{name}.yaml").read_text()
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise AldaError(f"config {name_or_path} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise AldaError(f"config {name_or_path} must be a mapping of sections")
    return data


def set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node = data
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise AldaError(f"override {dotted!r}: {p} is not a section")
    node[parts[-1]] = value


def _resolve_key(key: str, agent_keys: list[str]) -> str:
    """Allow a bare leaf name (`steps=1000`) when exactly one section has it."""
    if "." in key or key == "agent_name":
        return key
    owners = [s for s, cls in (("env", EnvConfig), ("train", TrainConfig))
              if key in {f.name for f in dataclasses.fields(cls)}]
    if key in agent_keys:
        owners.append("agent")
    if len(owners) == 1:
        return f"{owners[0]}.{key}"
    if len(owners) > 1:
        raise AldaError(f"override {key!r} is ambiguous; write one of "
                        f"{', '.join(o + '.' + key for o in owners)}")
    every = ([f"env.{f.name}" for f in dataclasses.fields(EnvConfig)]
             + [f"train.{f.name}" for f in dataclasses.fields(TrainConfig)]
             + [f"agent.{k}" for k in agent_keys])
    close = difflib.get_close_matches(key, [e.split(".")[1] for e in every], n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    raise AldaError(f"unknown config key {key!r}{hint}; run `alda train --help-config` "
                    "for the list")


def parse_overrides(items: list[str], agent_keys: list[str]) -> list[tuple[str, Any]]:
    out = []
    for item in items:
        if "=" not in item:
            raise AldaError(f"override {item!r} is not of the form key=value")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw) if raw != "" else None
        except yaml.YAMLError:
            value = raw
        out.append((_resolve_key(key.strip(), agent_keys), value))
    return out


def make_config(preset: str | None = "cpu", overrides: list[str] | None = None) -> Config:
    """Resolve a preset plus `key=value` overrides into a validated `Config`."""
    from alda.agents import agent_class

    data = load_preset(preset) if preset else {}
    name = data.get("agent_name", "alda")
    for item in overrides or []:  # the agent's own keys depend on which agent is chosen
        if item.startswith("agent_name="):
            name = item.split("=", 1)[1]
    agent_keys = [f.name for f in dataclasses.fields(agent_class(str(name)).config_class)]
    for key, value in parse_overrides(overrides or [], agent_keys):
        set_dotted(data, key, value)
    cfg = build_dataclass(Config, data)
    agent_cls = agent_class(cfg.agent_name)
    agent_cfg = build_dataclass(agent_cls.config_class, cfg.agent, prefix="agent")
    cfg.agent = dataclasses.asdict(agent_cfg)
    validate(cfg)
    return cfg


def validate(cfg: Config) -> None:
    t, e = cfg.train, cfg.env
    from alda.envs import SUITES, TASKS  # noqa: F401  (imports are cheap; no rendering)

    problems = []
    if e.frame_stack < 1:
        problems.append(f"env.frame_stack must be >= 1, got {e.frame_stack}")
    if e.image_size < 16 or e.image_size % 16:
        problems.append(f"env.image_size must be a multiple of 16 (>= 16), got {e.image_size}")
    if e.action_repeat is not None and e.action_repeat < 1:
        problems.append(f"env.action_repeat must be >= 1, got {e.action_repeat}")
    for key in ("steps", "batch_size", "buffer_capacity", "eval_every", "checkpoint_every",
                "log_every", "keep_checkpoints"):
        if getattr(t, key) < 1:
            problems.append(f"train.{key} must be >= 1, got {getattr(t, key)}")
    if t.seed_steps < 0 or t.eval_episodes < 0 or t.eval_workers < 0:
        problems.append("train.seed_steps, eval_episodes and eval_workers must be >= 0")
    if t.batch_size > t.buffer_capacity:
        problems.append(f"train.batch_size ({t.batch_size}) is larger than "
                        f"train.buffer_capacity ({t.buffer_capacity})")
    if t.time_limit_min < 0:
        problems.append(f"train.time_limit_min must be >= 0 (0: no limit), got {t.time_limit_min}")
    if t.seed_steps < 1 and t.steps > 0:
        problems.append("train.seed_steps must be >= 1 (the buffer needs data before updates)")
    bad_suites = [s for s in t.eval_suites if s not in SUITES]
    if bad_suites:
        problems.append(f"train.eval_suites: unknown suite {bad_suites[0]!r}; accepted: "
                        f"{', '.join(SUITES)}")
    if t.device not in ("auto", "cpu", "cuda") and not t.device.startswith("cuda:"):
        problems.append(f"train.device must be auto, cpu, cuda or cuda:N, got {t.device!r}")
    for key in ("colors", "videos"):
        path = getattr(e, key)
        if path is not None and not Path(path).exists():
            problems.append(f"env.{key}: path does not exist: {path}")
    if problems:
        raise AldaError(problems[0] if len(problems) == 1 else
                        "invalid config:\n  " + "\n  ".join(problems))
