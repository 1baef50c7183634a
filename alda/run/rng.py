"""The random-number state a checkpoint carries, independent of the device it ran on.

A checkpoint is always read onto the CPU (the agent's `load_train_state` then copies each
tensor into its parameter's device), so one written on a GPU resumes on the CPU and back.
The CPU generator, the seed-phase action generator and, when the run used CUDA, every
CUDA generator are saved; each is restored where the resuming machine has it. Bit-identical
continuation needs the same device kind (and `train.deterministic=true`); across devices
the run continues correctly but not bit for bit, and `restore` says so.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import torch


def capture(action_rng: np.random.Generator) -> dict[str, Any]:
    state: dict[str, Any] = {"torch_rng": torch.get_rng_state(),
                             "action_rng": json.dumps(action_rng.bit_generator.state)}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda_rng"] = [s.cpu() for s in torch.cuda.get_rng_state_all()]
    return state


def restore(saved: dict[str, Any], action_rng: np.random.Generator,
            cuda: bool | None = None) -> list[str]:
    """Restore what `capture` saved; returns notes on what could not be restored
    exactly. `cuda`: whether this process uses CUDA (default: whether it is available)."""
    cuda = torch.cuda.is_available() if cuda is None else cuda
    # set_rng_state takes a CPU ByteTensor whatever device the checkpoint was mapped to.
    torch.set_rng_state(saved["torch_rng"].to("cpu", torch.uint8))
    action_rng.bit_generator.state = json.loads(saved["action_rng"])
    states = saved.get("cuda_rng")
    notes = []
    if cuda and states:
        count = torch.cuda.device_count()
        for i, s in enumerate(states[:count]):
            torch.cuda.set_rng_state(s.to("cpu", torch.uint8), i)
        if len(states) != count:
            notes.append(f"the checkpoint has {len(states)} CUDA generator states and this "
                         f"machine {count} GPUs: {min(len(states), count)} restored")
    elif cuda:
        notes.append("the checkpoint was written without CUDA: the GPU's generators start "
                     "from the run's seed, so the run continues correctly but not bit for "
                     "bit as it would have on the CPU")
    elif states:
        notes.append("the checkpoint was written on a GPU and resumes on the CPU: the run "
                     "continues correctly but not bit for bit as it would have on the GPU")
    return notes


class Generators:
    """The run's random generators as one part of its checkpoint: torch's (the CPU's and,
    where the run uses CUDA, every GPU's) and the seed phase's action generator."""

    def __init__(self, action_rng: np.random.Generator, cuda: bool):
        self.action_rng, self.cuda = action_rng, cuda

    def state_dict(self) -> dict[str, Any]:
        return capture(self.action_rng)

    def load_state_dict(self, saved: dict[str, Any]) -> list[str]:
        """Restore them from a checkpoint; returns notes on what could not be restored
        exactly (`restore`)."""
        return restore(saved, self.action_rng, cuda=self.cuda)
