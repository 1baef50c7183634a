"""The divergence guard: every update's metrics and, before each checkpoint, every
parameter must be finite. A run that diverges stops with the step, the value and the
checkpoint to resume from; a checkpoint is never written from non-finite weights."""

from __future__ import annotations

import math
from pathlib import Path

import torch

from alda.errors import AldaError, resume_command


class DivergenceError(AldaError):
    """A loss, Q-value or parameter became non-finite."""


def check_metrics(metrics: dict[str, float], step: int, updates: int, checkpoint_dir: Path,
                  run_dir: Path) -> None:
    """DivergenceError naming the first non-finite metric of the update at `step`."""
    for key, value in metrics.items():
        if not math.isfinite(value):
            raise DivergenceError(
                f"training diverged at step {step} (update "
                f"{updates}): {key} = {value}. The last good checkpoint is "
                f"kept in {checkpoint_dir}; resume from it with a lower learning "
                f"rate ({resume_command(run_dir, 'agent.critic_lr=0.0003')}, say) "
                "or check the inputs")


def check_parameters(agent: torch.nn.Module, step: int) -> None:
    """DivergenceError naming the first parameter of `agent` holding a nan or inf."""
    for name, p in agent.named_parameters():
        if not torch.isfinite(p).all():
            raise DivergenceError(f"training diverged at step {step}: "
                                  f"parameter {name} has non-finite values; checkpoint "
                                  "not written")
