"""scripts/state_repo_control.py: its state stream is sampled as the pixel replay samples
frames, its RePo reads states when acting and learning, and a short run writes its
evaluations on the comparison's schedule."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
import pytest
import torch

from alda.agents.repo import RePoConfig
from alda.replay import ReplayBuffer

SMALL = RePoConfig(belief_size=16, state_size=4, hidden_size=16, batch_size=3,
                   sequence_length=6, horizon=4, train_every=10, train_steps=2)


@pytest.fixture(scope="module")
def control(load_script):
    return load_script("state_repo_control")


def test_stretches_are_the_pixel_replays(control):
    # The same stream (episodes of 7 steps) into both stores, each step's index written
    # into its frame and its state; the same seed draws the same stretches, so every field
    # must agree, resets and last frames included.
    frames = ReplayBuffer(200, (3, 4, 4), 1, frame_stack=3, seed=0)
    states = control.StateSequences(200, seed=0)
    rng = np.random.default_rng(1)
    i = 0
    for _ in range(6):
        frames.add_first(np.full((9, 4, 4), i, np.uint8))
        states.add_first(np.full(5, i, np.float32))
        for _ in range(7):
            i += 1
            a, r = rng.uniform(-1, 1, 1).astype(np.float32), float(rng.uniform())
            frames.add(a, r, np.full((9, 4, 4), i, np.uint8), False)
            states.add(a, r, np.full(5, i, np.float32))
        i += 1
    a, b = frames.sample_sequences(20, 5), states.sample_sequences(20, 5)
    assert torch.equal(a.frames[:, :, 0, 0, 0].float(), b.frames[:, :, 0])
    for field in ("action", "reward", "is_first", "has_next"):
        assert torch.equal(getattr(a, field), getattr(b, field)), field
    assert b.is_first.any() and not b.has_next.all()


def test_state_repo_reads_states_when_acting_and_learning(control):
    torch.manual_seed(0)
    agent = control.StateRePo((5,), 1, SMALL)
    assert agent.encoder.fc1.in_features == 5 and agent.rssm.posterior_net[0].in_features \
        == 16 + 1024
    action = agent.act(np.ones(5, np.float32), sample=False)
    assert action.shape == (1,) and abs(float(action[0])) <= 1.0
    states = control.StateSequences(100, seed=0)
    states.add_first(np.zeros(5, np.float32))
    for k in range(30):
        states.add(np.array([0.5], np.float32), 1.0, np.full(5, k / 30, np.float32))
    before = agent.encoder.fc1.weight.clone(), agent.actor.net[0].weight.clone()
    metrics = agent.train_step(states.sample_sequences(3, 6))
    # The reward loss reaches the state encoder; the imagined returns reach the actor.
    assert not torch.equal(before[0], agent.encoder.fc1.weight)
    assert not torch.equal(before[1], agent.actor.net[0].weight)
    assert np.isfinite(metrics["reward_loss"]) and metrics["reward_loss"] > 0


def args_for(control, out: Path, **kw) -> argparse.Namespace:
    base = dict(out=str(out), steps=60, action_repeat=8, seed_steps=20, train_every=10,
                train_steps=2, eval_every=30, eval_episodes=1, checkpoint_every=500, seed=1,
                threads=1)
    return argparse.Namespace(**{**base, **kw})


def test_a_short_run_evaluates_on_its_schedule(control, tmp_path, capsys):
    args = args_for(control, tmp_path / "run")
    rows = control.start(args, SMALL).train()
    # Every burst shows (a burst of the release's size takes minutes).
    bursts = [line.split(" in ")[0] for line in capsys.readouterr().out.splitlines()
              if "burst" in line]
    assert bursts == [f"step {s}/60 | burst to {u} updates"
                      for s, u in ((20, 2), (30, 4), (40, 6), (50, 8))]
    # Bursts of 2 updates at steps 20, 30, 40 and 50: 2 by the evaluation at 30 (the burst
    # at step 30 comes after it), 8 by 60. A return is at most 1,000 (1,000 simulator steps
    # of reward at most 1).
    assert [(r["step"], r["updates"]) for r in rows] == [(0, 0), (30, 2), (60, 8)]
    assert all(0.0 <= r["return"] <= 1000.0 for r in rows)
    with open(tmp_path / "run" / "eval.csv") as f:
        written = list(csv.DictReader(f))
    assert [int(r["step"]) for r in written] == [0, 30, 60]
    assert "reward_loss" in written[-1] and (tmp_path / "run" / "checkpoint.pt").exists()
    with pytest.raises(FileExistsError):
        control.start(args, SMALL)  # an earlier control's directory is never written into


def test_a_stopped_control_resumes_exactly(control, tmp_path):
    # Action repeat 100: episodes of 10 agent steps, so a stop lands on an episode's end
    # between the bursts and the evaluations.
    kw = dict(action_repeat=100)
    whole = control.start(args_for(control, tmp_path / "whole", **kw), SMALL)
    whole.train()
    part = control.start(args_for(control, tmp_path / "part", **kw), SMALL)
    part.train(stop=lambda: part.step >= 30)
    assert part.step == 30 and len(part.rows) == 2
    resumed = control.resume(tmp_path / "part", SMALL)
    assert resumed.step == 30
    resumed.train()
    def strip(rows: list[dict]) -> str:  # repr: exact floats, and NaN equals NaN
        return repr([{k: v for k, v in r.items() if k != "minutes"} for r in rows])

    assert strip(resumed.rows) == strip(whole.rows)
    for (name, a), (_, b) in zip(whole.agent.state_dict().items(),
                                 resumed.agent.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
