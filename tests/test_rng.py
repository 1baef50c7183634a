"""Checkpoint random state across devices: what is restored where (alda/run/rng.py), on any
machine, and a CPU -> CUDA -> CPU resume where CUDA is present."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from alda.run import rng
from alda.run.loop import Trainer, make_config


def test_cpu_state_round_trips_and_continues_the_same_draws():
    gen = np.random.default_rng(5)
    torch.manual_seed(3)
    saved = rng.capture(gen)
    expected = (torch.rand(3), gen.uniform(size=2))
    torch.manual_seed(99)
    other = np.random.default_rng(0)
    assert rng.restore(saved, other, cuda=False) == []
    assert torch.equal(torch.rand(3), expected[0])
    assert np.array_equal(other.uniform(size=2), expected[1])


def test_restore_maps_cuda_states_to_what_the_machine_has(monkeypatch):
    """The device logic without a GPU: CUDA generator states are set one per device, a
    count mismatch or a missing side is a note, never an exception."""
    calls = []
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    monkeypatch.setattr(torch.cuda, "set_rng_state", lambda s, i: calls.append((i, s.dtype)))
    saved = rng.capture(np.random.default_rng(0))
    assert "cuda_rng" not in saved  # this process never used CUDA
    two_gpus = {**saved, "cuda_rng": [torch.zeros(16, dtype=torch.uint8)] * 2}
    notes = rng.restore(two_gpus, np.random.default_rng(0), cuda=True)
    assert calls == [(0, torch.uint8)] and "2 CUDA generator states" in notes[0]
    # A CPU checkpoint resumed on a GPU, and a GPU checkpoint on the CPU: continued, noted.
    assert "written without CUDA" in rng.restore(saved, np.random.default_rng(0), cuda=True)[0]
    assert "resumes on the CPU" in rng.restore(two_gpus, np.random.default_rng(0),
                                               cuda=False)[0]
    # The CPU state is accepted as any integer tensor type a mapping may have produced.
    wide = {**saved, "torch_rng": saved["torch_rng"].to(torch.int64)}
    assert rng.restore(wide, np.random.default_rng(0), cuda=False) == []


TINY = ["env.task=cartpole-balance", "env.action_repeat=25", "env.image_size=32",
        "train.seed_steps=20", "train.seed_updates=2", "train.batch_size=8",
        "train.eval_episodes=1", "train.eval_suites=[train]", "train.eval_every=40",
        "train.log_every=20", "train.threads=1", "train.analysis_frames=0",
        "train.checkpoint_every=20", "agent.hidden_dim=16", "agent.embedding_size=16",
        "train.deterministic=true"]


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_resume_moves_between_cpu_and_cuda(tmp_path):
    run = tmp_path / "run"
    Trainer(make_config("cpu", TINY + ["train.steps=40", "train.device=cpu"]), run,
            quiet=True).run()
    Trainer(make_config("cpu", TINY + ["train.steps=60", "train.device=cuda"]), run,
            resume=True, quiet=True).run()
    Trainer(make_config("cpu", TINY + ["train.steps=80", "train.device=cpu"]), run,
            resume=True, quiet=True).run()
    with open(run / "eval.csv") as f:
        steps = [int(r["step"]) for r in csv.DictReader(f) if r["policy"] == "agent"]
    assert steps == [0, 40, 80]
