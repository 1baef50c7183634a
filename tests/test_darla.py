"""DARLA: the beta-VAE's loss against hand-computed values and autograd, the frozen encoder
of stage 2, and a run stopped and resumed in each stage."""

import math
import signal

import numpy as np
import pytest
import torch
from test_train import TINY, rows, stop_after_update

from alda.agents import make
from alda.agents.darla import DARLAConfig, beta_vae_loss, kl_to_standard_normal
from alda.errors import AldaError
from alda.replay import ReplayBuffer
from alda.train import Trainer, make_config

OBS = (9, 32, 32)


def test_kl_against_a_hand_computed_value():
    # KL(N(mu, s^2) || N(0, 1)) = 0.5 (mu^2 + s^2 - 1 - log s^2) per latent.
    mu = torch.tensor([[1.0, 0.0]])
    logvar = torch.tensor([[0.0, math.log(2.0)]])
    expected = 0.5 * ((1 + 1 - 1 - 0) + (0 + 2 - 1 - math.log(2.0)))
    assert kl_to_standard_normal(mu, logvar).item() == pytest.approx(expected, rel=1e-6)
    assert kl_to_standard_normal(torch.zeros(3, 4), torch.zeros(3, 4)).abs().max() == 0


def test_beta_weights_the_kl_and_its_gradient():
    torch.manual_seed(0)
    frames = torch.rand(5, 3, 16, 16)
    logits = torch.randn(5, 3, 16, 16)
    mu = torch.randn(5, 4, requires_grad=True)
    logvar = torch.randn(5, 4, requires_grad=True)
    loss0, m0 = beta_vae_loss(frames, logits, mu, logvar, beta=0.0)
    loss4, m4 = beta_vae_loss(frames, logits, mu, logvar, beta=4.0)
    assert loss0.item() == pytest.approx(m0["reconstruction"].item())
    assert loss4.item() == pytest.approx(m4["reconstruction"].item() + 4 * m4["kl"].item(),
                                         rel=1e-6)
    # Only the KL term depends on mu: d loss / d mu = beta * mu / batch.
    (grad,) = torch.autograd.grad(loss4, mu)
    assert torch.allclose(grad, 4.0 * mu.detach() / 5, atol=1e-6)
    (grad_lv,) = torch.autograd.grad(beta_vae_loss(frames, logits, mu, logvar, 2.0)[0], logvar)
    assert torch.allclose(grad_lv, 2.0 * 0.5 * (logvar.detach().exp() - 1) / 5, atol=1e-6)


def _replay() -> ReplayBuffer:
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(200, (3, 32, 32), 1, 3, seed=0, batch_size=8)
    buf.add_first(rng.integers(0, 256, OBS, dtype=np.uint8))
    for _ in range(50):
        buf.add(rng.uniform(-1, 1, 1), 1.0, rng.integers(0, 256, OBS, dtype=np.uint8), False)
    return buf


def test_stage_one_trains_the_vae_and_stage_two_never_touches_it():
    torch.manual_seed(0)
    agent = make("darla", OBS, 1, DARLAConfig(hidden_dim=32, embedding_size=32, latent_dim=4,
                                              vae_hidden=32, vae_batch_size=8))
    replay = _replay()
    before = {k: v.clone() for k, v in agent.vae.state_dict().items()}
    metrics = agent.pretrain_update(replay, 0, 0)
    assert {"vae_loss", "reconstruction", "kl"} <= set(metrics)
    changed = {k: v.clone() for k, v in agent.vae.state_dict().items()}
    assert any(not torch.equal(before[k], changed[k]) for k in before)
    vae = {id(p) for p in agent.vae.parameters()}
    in_sac = {id(p) for o in agent.sac_optimizers().values()
              for g in o.param_groups for p in g["params"]}
    assert not vae & in_sac  # no stage-2 optimiser holds a beta-VAE parameter
    agent.vae_optimizer.zero_grad(set_to_none=True)
    for step in range(4):
        agent.update(replay, step)
    assert all(p.grad is None for p in agent.vae.parameters())  # no gradient reached it
    assert all(torch.equal(v, changed[k]) for k, v in agent.vae.state_dict().items())


DARLA_RUN = TINY + ["agent_name=darla", "agent.latent_dim=4", "agent.vae_hidden=32",
                    "agent.vae_batch_size=8", "agent.vae_updates=6",
                    "agent.vae_checkpoint_every=2", "train.seed_steps=30",
                    "train.steps=100", "train.checkpoint_every=40", "train.eval_every=50",
                    "train.deterministic=true", "train.log_every=2"]
WALL = {"steps_per_s", "updates_per_s", "elapsed_s"}


def _same(a, b, name):
    ra, rb = rows(a / name), rows(b / name)
    assert [{k: v for k, v in r.items() if k not in WALL} for r in ra] == \
           [{k: v for k, v in r.items() if k not in WALL} for r in rb], name


@pytest.fixture(scope="module")
def full_darla(tmp_path_factory):
    run = tmp_path_factory.mktemp("darla") / "full"
    Trainer(make_config("cpu", DARLA_RUN), run, quiet=True).run()
    return run


class Crash(Exception):
    pass


@pytest.mark.slow
@pytest.mark.parametrize("where", ["stage1-stop", "stage1-crash", "stage2-stop"])
def test_a_run_stopped_or_killed_in_either_stage_resumes_there_exactly(
        tmp_path, full_darla, where):
    t = Trainer(make_config("cpu", DARLA_RUN), tmp_path / "run", quiet=True)
    if where.startswith("stage1"):
        original = t.agent.pretrain_update

        def stop_in_stage_one(replay, step, index):
            if where == "stage1-crash" and index == 5:  # dies after the checkpoint at 4
                raise Crash
            metrics = original(replay, step, index)
            if where == "stage1-stop" and index == 2:
                t._stop_signal = signal.SIGTERM
            return metrics

        t.agent.pretrain_update = stop_in_stage_one
    else:
        stop_after_update(t, 63)
    if where == "stage1-crash":
        with pytest.raises(Crash):
            t.run()
    else:
        assert t.run()["stopped"]
    resumed = Trainer(make_config("cpu", DARLA_RUN), tmp_path / "run", resume=True,
                      quiet=True)
    expected_done = {"stage1-stop": 3, "stage1-crash": 4, "stage2-stop": 6}[where]
    assert resumed.state.pretrain_done == expected_done
    resumed.run()
    for name in ("train.csv", "pretrain.csv", "eval.csv"):
        _same(full_darla, tmp_path / "run", name)


def test_stage_two_from_another_runs_stage_one(tmp_path, full_darla):
    source = sorted((full_darla / "checkpoints").glob("step_*.pt"))[-1]
    cfg = make_config("cpu", DARLA_RUN + ["agent.vae_updates=0", f"agent.vae_from={source}",
                                          "train.steps=40"])
    t = Trainer(cfg, tmp_path / "run", quiet=True)
    saved = torch.load(source, weights_only=True)["agent"]["networks"]
    assert all(torch.equal(v, saved[f"vae.{k}"]) for k, v in t.agent.vae.state_dict().items())
    t.run()
    assert not (tmp_path / "run" / "pretrain.csv").exists()  # no stage 1 of its own


def test_stage_one_settings_are_checked():
    with pytest.raises(AldaError, match="stage 2 needs a stage-1 beta-VAE"):
        make_config("cpu", DARLA_RUN + ["agent.vae_updates=0"])
    with pytest.raises(AldaError, match="multiple of 16"):
        make("darla", (9, 40, 40), 1)


def test_alda_analyze_reads_its_beta_vae(tmp_path, full_darla, capsys):
    from alda.cli import main

    ckpt = sorted((full_darla / "checkpoints").glob("step_*.pt"))[-1]
    assert main(["analyze", str(ckpt), "--out", str(tmp_path / "a"), "--frames", "60"]) == 0
    written = {p.name for p in (tmp_path / "a").iterdir()}
    assert {"reconstructions.png", "disentanglement.csv", "importance.png"} <= written
