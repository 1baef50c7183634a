"""One harness for many agents: a new agent is one file. A toy agent, registered here,
goes through every public command; `alda eval` reproduces a run's eval.csv; the
pre-training phase stops and resumes exactly."""

from __future__ import annotations

import csv
import signal
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from alda.agents import AGENTS, register
from alda.agents.base import Agent
from alda.cli import main
from alda.config import option
from alda.replay import ReplayBuffer
from alda.run import loop
from alda.run.loop import Trainer, make_config

TINY = ["env.task=cartpole-balance", "env.action_repeat=25", "env.image_size=32",
        "train.seed_steps=20", "train.seed_updates=4", "train.batch_size=8",
        "train.eval_episodes=2", "train.eval_suites=[train,color_hard]", "train.log_every=20",
        "train.threads=1", "train.analysis_frames=0"]


# ---------------------------------------------------------------- the toy agent
@dataclass
class ToyConfig:
    lr: float = option(1e-2, "Adam learning rate of the linear policy")


class ToyAgent(Agent):
    """Mean colour of each channel -> tanh(linear) action; trained to predict reward."""

    name = "toy"
    config_class = ToyConfig

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int, config: ToyConfig):
        super().__init__(obs_shape, action_dim, config)
        self.policy = nn.Linear(obs_shape[0], action_dim)
        self.value = nn.Linear(obs_shape[0], 1)
        self.optimizer = torch.optim.Adam(self.parameters(), lr=config.lr)
        self.resets = 0

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.float().mean((-2, -1)) / 255.0

    @torch.no_grad()
    def act(self, obs: np.ndarray, sample: bool) -> np.ndarray:
        a = torch.tanh(self.policy(self.features(torch.as_tensor(obs))))
        if sample:
            a = (a + 0.3 * torch.randn_like(a)).clamp(-1, 1)
        return a.numpy()

    def update(self, replay: ReplayBuffer, step: int) -> dict[str, float]:
        batch = replay.sample(self.batch_size)  # the run's train.batch_size, set by make
        loss = (self.value(self.features(batch.obs)) - batch.reward).pow(2).mean()
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return {"value_loss": float(loss.detach())}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"toy": self.optimizer}

    # Recurrent (alda.agents.base): state kept while acting, here only the count of resets.
    def reset(self) -> None:
        self.resets += 1

    def episode_state(self) -> dict[str, torch.Tensor]:
        return {}

    def load_episode_state(self, state: dict[str, torch.Tensor]) -> None:
        pass


register(ToyAgent)


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def eval_row(run: Path, step: int, suite: str) -> float:
    (row,) = [r for r in rows(run / "eval.csv") if r["policy"] == "agent"
              and int(r["step"]) == step and r["suite"] == suite]
    return float(row["return_mean"])


def printed_return(out: str) -> float:
    line = next(x for x in out.splitlines() if ": return " in x)
    return float(line.split(": return ")[1].split()[0])


@pytest.mark.slow
def test_a_new_agent_is_one_file_through_every_public_command(tmp_path, capsys):
    assert "toy" in AGENTS
    run = tmp_path / "toy"
    assert main(["train", "--agent", "toy", "--out", str(run), *TINY, "train.steps=80",
                 "train.eval_every=40", "train.checkpoint_every=40"]) == 0
    train = rows(run / "train.csv")
    assert [int(r["step"]) for r in train] == [20, 40, 60, 80]
    assert all(float(r["value_loss"]) >= 0 for r in train[1:])
    assert (run / "pretrain.csv").is_file()  # the seed-update burst, logged on its own
    # Extend the finished run by resuming it.
    assert main(["train", "--resume", str(run), "train.steps=120"]) == 0
    assert int(rows(run / "train.csv")[-1]["step"]) == 120
    ckpt = sorted((run / "checkpoints").glob("step_*.pt"))[-1]
    assert ckpt.name == "step_000000120.pt"
    capsys.readouterr()
    # alda eval: the run's own protocol reproduces its eval.csv value.
    assert main(["eval", str(ckpt), "--suite", "color_hard"]) == 0
    assert printed_return(capsys.readouterr().out) == pytest.approx(
        eval_row(run, 120, "color_hard"), abs=0.05)
    # alda analyze reads latents: the toy has no per-frame latent, one clear error says so.
    assert main(["analyze", str(ckpt), "--out", str(tmp_path / "analysis"),
                 "--frames", "20"]) == 2
    assert "toy has no per-frame latent" in capsys.readouterr().err
    # alda bench: the toy's update timed in the same table (one in a fresh process).
    assert main(["bench", "--agent", "toy", "--quick", "--batch-size", "8"]) == 0
    out = capsys.readouterr().out
    assert "toy update, batch 8" in out and "| fp32 |" in out
    assert "| fp32_default_allocator |" in out
    # An agent's own settings are checked like any config key.
    assert main(["bench", "--agent", "toy", "agent.lrr=1"]) == 2
    assert "unknown config key 'agent.lrr'" in capsys.readouterr().err
    # Its keys are listed with a description each.
    assert main(["train", "--help-config", "--agent", "toy"]) == 0
    out = capsys.readouterr().out
    assert "agent.lr = 0.01  # Adam learning rate of the linear policy" in out


def test_reset_is_called_at_every_episode_start_in_training_and_evaluation(tmp_path):
    cfg = make_config("cpu", ["agent_name=toy", *TINY, "train.steps=80", "train.eval_every=40",
                              "train.eval_suites=[train]"])
    trainer = Trainer(cfg, tmp_path / "run", quiet=True)
    trainer.run()
    # Training: episodes start at steps 0, 40 and 80 (the last one as the run ends);
    # evaluation: 2 episodes at each of steps 0, 40 and 80.
    assert trainer.agent.resets == 3 + 2 * 3


@pytest.mark.slow
def test_alda_eval_reproduces_the_runs_eval_csv(tmp_path, capsys):
    run = tmp_path / "alda"
    assert main(["train", "--out", str(run), *TINY, "train.steps=40", "train.eval_every=40",
                 "agent.hidden_dim=32", "agent.embedding_size=32"]) == 0
    ckpt = run / "checkpoints" / "step_000000040.pt"
    capsys.readouterr()
    for suite in ("train", "color_hard"):
        assert main(["eval", str(ckpt), "--suite", suite]) == 0
        assert printed_return(capsys.readouterr().out) == pytest.approx(
            eval_row(run, 40, suite), abs=0.05)
    # Another seed plays other episodes.
    assert main(["eval", str(ckpt), "--suite", "train", "--seed", "123"]) == 0
    assert "seed 123" in capsys.readouterr().out


@pytest.mark.slow
def test_pretraining_phase_stopped_midway_resumes_exactly(tmp_path, monkeypatch):
    common = ["agent_name=alda", *TINY, "train.steps=60", "train.seed_updates=6",
              "train.eval_episodes=0", "train.deterministic=true", "train.log_every=2",
              "agent.hidden_dim=32", "agent.embedding_size=32"]
    # seed_steps 40 is an episode start (40 steps per episode), so the stop is exact.
    common.append("train.seed_steps=40")
    Trainer(make_config("cpu", common), tmp_path / "full", quiet=True).run()

    stopped = Trainer(make_config("cpu", common), tmp_path / "stopped", quiet=True)
    original = loop.pretrain_update

    def stop_after_three(agent, replay, step, index):
        metrics = original(agent, replay, step, index)
        if index == 2:
            stopped._stop_signal = signal.SIGTERM
        return metrics

    monkeypatch.setattr(loop, "pretrain_update", stop_after_three)
    assert stopped.run()["stopped"]
    state = torch.load(sorted((tmp_path / "stopped" / "checkpoints").glob("*.pt"))[-1],
                       weights_only=True)
    assert (state["step"], state["pretrain_done"]) == (40, 3)
    cfg = make_config("cpu", common)
    Trainer(cfg, tmp_path / "stopped", resume=True, quiet=True).run()
    for name in ("train.csv", "pretrain.csv"):
        a, b = rows(tmp_path / "full" / name), rows(tmp_path / "stopped" / name)
        drop = {"steps_per_s", "updates_per_s", "elapsed_s"}
        assert [{k: v for k, v in r.items() if k not in drop} for r in a] == \
               [{k: v for k, v in r.items() if k not in drop} for r in b], name
    assert [int(r["update"]) for r in rows(tmp_path / "full" / "pretrain.csv")] == [2, 4, 6]


def test_help_config_lists_every_key_with_its_default_and_description(capsys):
    assert main(["train", "--help-config"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "speed.channels_last_layers = []  # conv layers run in NHWC inside the NCHW " \
           "stacks (alda bench --tune-layers says which)" in out
    assert any(line.startswith("train.eval_suites = ['train', 'color_hard', 'distracting_cs']")
               for line in out)
    keys = [line.split(" = ")[0] for line in out]
    assert len(keys) == len(set(keys)) and all("#" in line for line in out[1:])
    assert not any("MISSING" in line for line in out)


def test_layering_config_imports_no_agents_and_nothing_probes_gl_at_import():
    import subprocess
    import sys

    code = ("import sys, alda.config; bad = [m for m in ('alda.agents', 'alda.envs') "
            "if m in sys.modules]; assert not bad, bad; import alda.run.loop, alda.cli; "
            "assert 'dm_control' not in sys.modules and 'OpenGL' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
