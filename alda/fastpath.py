"""The speed switches of an agent's convolutional stacks, in one place so that agent files
read like the method: bfloat16 autocast and torch.compile (per-layer channels-last lives
with the layers, `alda.networks.run_in_channels_last`). Each computes the same
mathematics as fp32 eager (tested); what each buys on which machine is in
docs/benchmarks.md. A whole-network channels-last switch was dropped: it was slower on
CPU (PyTorch's GroupNorm on NHWC) and never measured faster anywhere."""

from __future__ import annotations

import contextlib
from typing import Literal

import torch
from torch import nn

Precision = Literal["fp32", "bf16"]
CompileMode = Literal["off", "default", "reduce-overhead"]


class FastPath:
    def __init__(self, precision: Precision = "fp32", compile: CompileMode = "off"):
        self.precision, self.mode = precision, compile
        # Compiled views, built on first use. A plain dict on a plain object keeps them
        # out of the agent's module tree: parameters, state_dict and checkpoints are the
        # same with and without compilation.
        self._compiled: dict[int, nn.Module] = {}

    def autocast(self, device: torch.device) -> contextlib.AbstractContextManager:
        return torch.autocast(device.type, dtype=torch.bfloat16,
                              enabled=self.precision == "bf16")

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

    def encode(self, encoder: nn.Module, frames: torch.Tensor, compiled: bool = True
               ) -> torch.Tensor:
        """encoder(frames / 255) in the configured precision, returned as float32."""
        net = self.compiled(encoder) if compiled else encoder
        # In bf16 the pixels go straight to bfloat16 (k/255 rounds the same as via fp32).
        dtype = torch.bfloat16 if self.precision == "bf16" else torch.float32
        with self.autocast(frames.device):
            return net(self.images(frames, dtype)).float()

    def decode(self, decoder: nn.Module, z: torch.Tensor) -> torch.Tensor:
        """decoder(z) logits in the configured precision (compiled when on), as float32."""
        with self.autocast(z.device):
            return self.compiled(decoder)(z).float()
