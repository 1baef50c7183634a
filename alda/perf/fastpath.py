"""The speed switches of an agent's convolutional stacks (the `speed` section of a run's
config, `alda.config.SpeedConfig`), in one place so that agent files read like the
method: bfloat16 autocast and torch.compile (per-layer channels-last lives with the
layers, `alda.networks.run_in_channels_last`). Every agent runs its conv stacks through
`agent.fast` (`Agent.use_speed` sets it), so each switch applies to every agent. Each
computes the same mathematics as fp32 eager (tested per agent); what each buys on which
machine is in docs/benchmarks.md. A whole-network channels-last switch was dropped: it was slower on
CPU (PyTorch's GroupNorm on NHWC) and never measured faster anywhere.

`precision="auto"` takes bf16 only where the hardware computes it natively (CUDA, or a
CPU with AVX512-BF16, AMX-BF16 or Arm's BF16 instructions) and fp32 elsewhere: a CPU
without them emulates bfloat16, and an update there took 28x the fp32 time (AMD EPYC with
AVX2, docs/benchmarks.md)."""

from __future__ import annotations

import contextlib
import functools
import platform
from pathlib import Path
from typing import Literal

import torch
from torch import nn

Precision = Literal["fp32", "bf16", "auto"]
CompileMode = Literal["off", "default", "reduce-overhead"]

# CPU feature flags (Linux /proc/cpuinfo) of native bfloat16 arithmetic.
NATIVE_BF16_FLAGS = ("avx512_bf16", "amx_bf16", "bf16")


@functools.lru_cache(maxsize=1)
def cpu_bf16_flags(cpuinfo: str | None = None) -> tuple[str, ...]:
    """The native-bf16 flags this CPU reports (empty where it has none, or off Linux)."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return ()
    flags: set[str] = set()
    for line in cpuinfo.splitlines():
        if line.split(":", 1)[0].strip() in ("flags", "Features"):
            flags.update(line.split(":", 1)[1].split())
    return tuple(f for f in NATIVE_BF16_FLAGS if f in flags)


def resolve_precision(setting: str, device: torch.device | str) -> tuple[str, str]:
    """(fp32 or bf16, why) for a precision setting on `device`."""
    device = torch.device(device)
    if setting != "auto":
        return setting, f"speed.precision={setting} as set"
    if device.type == "cuda":
        return "bf16", "auto: CUDA computes bfloat16 natively"
    flags = cpu_bf16_flags()
    if flags:
        return "bf16", f"auto: the CPU has native bfloat16 ({', '.join(flags)})"
    return "fp32", (f"auto: the CPU ({platform.machine()}) has no native bfloat16 "
                    f"instructions ({' / '.join(NATIVE_BF16_FLAGS[:2])}), where bf16 "
                    "is emulated and many times slower than fp32")


class FastPath:
    def __init__(self, precision: Precision = "fp32", compile: CompileMode = "off"):
        self.setting, self.mode = precision, compile
        self._resolved: dict[str, str] = {}  # device type -> fp32 | bf16 (for "auto")
        # Compiled views, built on first use. A plain dict on a plain object keeps them
        # out of the agent's module tree: parameters, state_dict and checkpoints are the
        # same with and without compilation.
        self._compiled: dict[int, nn.Module] = {}

    def precision(self, device: torch.device) -> str:
        """The precision used on `device`: the setting, or what "auto" chose there."""
        if device.type not in self._resolved:
            self._resolved[device.type] = resolve_precision(self.setting, device)[0]
        return self._resolved[device.type]

    def autocast(self, device: torch.device) -> contextlib.AbstractContextManager:
        return torch.autocast(device.type, dtype=torch.bfloat16,
                              enabled=self.precision(device) == "bf16")

    def images(self, frames: torch.Tensor, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """uint8 (N, 3, H, W) -> float in [0, 1]."""
        return frames.to(dtype).div_(255.0)

    def compiled(self, module: nn.Module) -> nn.Module:
        """The module itself, or its torch.compile'd view when compilation is on."""
        if self.mode == "off":
            return module
        if id(module) not in self._compiled:
            self._compiled[id(module)] = torch.compile(module, mode=self.mode, dynamic=False)
        return self._compiled[id(module)]

    def run(self, module: nn.Module, x: torch.Tensor, compiled: bool = True) -> torch.Tensor:
        """module(x) in the configured precision (its compiled view when compilation is on
        and `compiled`), returned as float32. Updates run compiled; acting, on one
        observation at a time, runs eager (a compiled view is specialised to one shape)."""
        net = self.compiled(module) if compiled else module
        with self.autocast(x.device):
            return net(x).float()

    def encode(self, encoder: nn.Module, frames: torch.Tensor, compiled: bool = True
               ) -> torch.Tensor:
        """encoder(frames / 255) of uint8 frames in the configured precision, as float32."""
        # In bf16 the pixels go straight to bfloat16 (k/255 rounds the same as via fp32).
        dtype = torch.bfloat16 if self.precision(frames.device) == "bf16" else torch.float32
        return self.run(encoder, self.images(frames, dtype), compiled)

    def decode(self, decoder: nn.Module, z: torch.Tensor) -> torch.Tensor:
        """decoder(z) logits in the configured precision (compiled when on), as float32."""
        return self.run(decoder, z)
