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
from alda.config import build_dataclass
from alda.errors import AldaError
from alda.replay import ReplayBuffer
from alda.run.loop import Trainer, make_config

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
    buf = ReplayBuffer(200, (3, 32, 32), 1, 3, seed=0)
    buf.add_first(rng.integers(0, 256, OBS, dtype=np.uint8))
    for _ in range(50):
        buf.add(rng.uniform(-1, 1, 1), 1.0, rng.integers(0, 256, OBS, dtype=np.uint8), False)
    return buf


def test_stage_one_trains_the_vae_and_stage_two_never_touches_it():
    torch.manual_seed(0)
    agent = make("darla", OBS, 1, DARLAConfig(hidden_dim=32, embedding_size=32, latent_dim=4,
                                              vae_hidden=32, vae_batch_size=8),
                 batch_size=8)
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
    agent.optimizers()["vae"].zero_grad(set_to_none=True)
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


# ------------------------------------------- DARLA's own stage 1: the DAE and beta-VAE_DAE
DAE_SMALL = dict(hidden_dim=32, embedding_size=32, latent_dim=4, vae_hidden=32,
                 vae_batch_size=8, dae_bottleneck=6)


def _dae_agent(**settings):
    return make("darla", OBS, 1, DARLAConfig(**{**DAE_SMALL, "reconstruction": "dae",
                                                 **settings}))


@pytest.mark.parametrize("fraction", [0.0, 0.25, 0.5])
def test_masking_noise_masks_the_stated_fraction_of_pixels_in_every_channel(fraction):
    from alda.agents.darla_dae import mask_pixels

    frames = torch.rand(16, 3, 64, 64) + 0.5  # no pixel is 0 before the noise
    masked = mask_pixels(frames, fraction, torch.Generator().manual_seed(0))
    zero = masked == 0
    assert torch.equal(zero[:, 0], zero[:, 1]) and torch.equal(zero[:, 0], zero[:, 2])
    assert zero[:, 0].float().mean().item() == pytest.approx(fraction, abs=0.01)
    assert torch.equal(masked[~zero], frames[~zero])  # the rest untouched
    # The agent's DAE update masks with its setting.
    agent = _dae_agent(dae_mask=0.25)
    seen = []
    original = agent.dae.encoder.forward
    agent.dae.encoder.forward = lambda x: (seen.append(x.detach()), original(x))[1]
    agent.representation.dae_update(torch.full((8, 3, 32, 32), 200, dtype=torch.uint8))
    assert (seen[0][:, 0] == 0).float().mean().item() == pytest.approx(0.25, abs=0.05)


def test_beta_vae_dae_loss_against_a_hand_computation():
    from alda.agents.darla_dae import beta_vae_dae_loss

    # Two frames; J(x) and J(x_hat) of two units each.
    target = torch.tensor([[1.0, 2.0], [0.0, 0.0]])
    reconstructed = torch.tensor([[0.0, 4.0], [3.0, 0.0]])
    # ||J(x) - J(x_hat)||^2: (1 + 4) and 9 -> mean 7.
    mu = torch.tensor([[1.0, 0.0], [0.0, 0.0]])
    logvar = torch.tensor([[0.0, math.log(2.0)], [0.0, 0.0]])
    # KL(N(mu, s^2) || N(0, 1)) per latent = 0.5 (mu^2 + s^2 - 1 - log s^2):
    # frame 1: 0.5 (1 + 1 - 1 - 0) + 0.5 (0 + 2 - 1 - log 2) = 1 - 0.5 log 2; frame 2: 0.
    kl = (1.0 - 0.5 * math.log(2.0)) / 2
    loss, m = beta_vae_dae_loss(target, reconstructed, mu, logvar, beta=4.0)
    assert m["reconstruction"].item() == pytest.approx(7.0)
    assert m["kl"].item() == pytest.approx(kl, rel=1e-6)
    assert loss.item() == pytest.approx(7.0 + 4.0 * kl, rel=1e-6)


def reconstruct_by_hand(agent, x: torch.Tensor, seed: int):
    """mu, logvar and x_hat = sigmoid(decoder(mu + eps sigma)) of the agent's beta-VAE,
    eps drawn after manual_seed(seed), as the agent's vae_loss draws it."""
    torch.manual_seed(seed)
    with torch.no_grad():
        mu, logvar = agent.vae.encoder(x).chunk(2, dim=-1)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
        return mu, logvar, torch.sigmoid(agent.vae.decoder(z))


def test_the_agents_dae_target_is_the_l2_between_j_of_frame_and_of_its_reconstruction():
    torch.manual_seed(0)
    agent = _dae_agent(beta=2.0)
    x = torch.rand(5, 3, 32, 32)
    torch.manual_seed(1)
    loss, m = agent.representation.vae_loss(x)
    # By hand, with the same noise; J = the DAE's encoder (its bottleneck code).
    mu, logvar, x_hat = reconstruct_by_hand(agent, x, seed=1)
    with torch.no_grad():
        j, j_hat = agent.dae.encoder(x), agent.dae.encoder(x_hat)
    assert j.shape == (5, 6)  # J is the code: dae_bottleneck units
    l2 = ((j - j_hat) ** 2).sum(-1).mean()
    kl = kl_to_standard_normal(mu, logvar).mean()
    assert m["reconstruction"].item() == pytest.approx(l2.item(), rel=1e-5)
    assert m["kl"].item() == pytest.approx(kl.item(), rel=1e-5)
    assert loss.item() == pytest.approx(l2.item() + 2.0 * kl.item(), rel=1e-5)


@pytest.mark.parametrize("layer, shape", [("conv1", (32, 16, 16)), ("conv3", (64, 4, 4)),
                                          ("conv4", (64, 2, 2))])
def test_j_at_a_convolution_is_that_layers_relu_map_flattened(layer, shape):
    # dae_features=convk: J(x) is the encoder's output after its k-th convolution and ReLU
    # (32x32 frames: each stride-2 convolution halves the side), by hand from its layers.
    torch.manual_seed(0)
    agent = _dae_agent(beta=0.5, dae_features=layer)
    x = torch.rand(3, 3, 32, 32)
    convs = [m for m in agent.dae.encoder if isinstance(m, torch.nn.Conv2d)]
    with torch.no_grad():
        h = x
        for conv in convs[:int(layer[-1])]:
            h = torch.relu(conv(h))
    j = agent.representation.dae_j(x)
    assert h.shape[1:] == shape and torch.allclose(j, h.flatten(1), atol=1e-6)
    # the loss is the squared L2 in that map, and J adds no weights to the checkpoint
    torch.manual_seed(1)
    loss, m = agent.representation.vae_loss(x)
    _, _, x_hat = reconstruct_by_hand(agent, x, seed=1)
    with torch.no_grad():
        j_hat = agent.representation.dae_j(x_hat)
    assert m["reconstruction"].item() == pytest.approx(
        ((j - j_hat) ** 2).sum(-1).mean().item(), rel=1e-5)
    assert sorted(agent.state_dict()) == sorted(_dae_agent().state_dict())
    with pytest.raises(AldaError, match=r"agent.dae_features: expected 'code' \| 'conv1'.*"
                                        r"got 'conv5'"):
        build_dataclass(DARLAConfig, {"reconstruction": "dae", "dae_features": "conv5"},
                        prefix="agent")


def test_the_beta_vae_loss_trains_the_beta_vae_through_the_frozen_dae_never_the_dae():
    torch.manual_seed(0)
    agent = _dae_agent()
    loss, _ = agent.representation.vae_loss(torch.rand(4, 3, 32, 32))
    dae = list(agent.dae.parameters())
    grads = torch.autograd.grad(loss, dae + list(agent.vae.decoder.parameters()),
                                allow_unused=True, retain_graph=True)
    assert all(g is None for g in grads[:len(dae)])  # no path into the DAE's weights
    assert all(g is not None and g.abs().sum() > 0 for g in grads[len(dae):])  # via J(x_hat)
    assert all(p.requires_grad for p in dae)  # frozen only while the loss is built
    loss.backward()
    assert all(p.grad is None for p in dae)
    before = {k: v.clone() for k, v in agent.dae.state_dict().items()}
    agent.representation.vae_update(torch.randint(0, 256, (8, 3, 32, 32), dtype=torch.uint8))
    assert all(torch.equal(v, before[k]) for k, v in agent.dae.state_dict().items())
    vae = {id(p) for p in agent.vae.parameters()}
    assert not vae & {id(p) for g in agent.optimizers()["dae"].param_groups for p in g["params"]}


def test_the_pixel_target_is_the_old_loss_and_has_no_dae():
    pixel = make("darla", OBS, 1, DARLAConfig(**DAE_SMALL))  # the default target
    assert pixel.config.reconstruction == "pixel" and pixel.representation.dae is None
    assert "dae" not in pixel.optimizers()
    assert not any(k.startswith("dae.") for k in pixel.state_dict())
    assert pixel.conv_stacks == ("vae.encoder", "vae.decoder")
    assert pixel.pretrain_length(0, 30) == pixel.representation.dae_length(30) + 30 * 64 // 8
    assert pixel.representation.dae_length(30) == 0
    torch.manual_seed(0)
    x = torch.rand(5, 3, 32, 32)
    torch.manual_seed(1)
    loss, m = pixel.representation.vae_loss(x)
    torch.manual_seed(1)
    with torch.no_grad():  # the loss as DARLA computed it before the DAE target
        mu, logvar = pixel.vae.encoder(x).chunk(2, dim=-1)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
        old, old_m = beta_vae_loss(x, pixel.vae.decoder(z), mu, logvar, pixel.config.beta)
    assert loss.item() == pytest.approx(old.item(), rel=1e-6)
    assert m["reconstruction"].item() == pytest.approx(old_m["reconstruction"].item())
    with pytest.raises(AldaError, match="with agent.reconstruction=pixel there is none"):
        make_config("cpu", DARLA_RUN + ["agent.dae_updates=3"])
    with pytest.raises(AldaError, match="agent.dae_updates > 0"):
        make_config("cpu", DARLA_RUN + ["agent.reconstruction=dae", "agent.dae_updates=0"])


def test_a_config_written_before_the_dae_target_loads_as_the_pixel_target():
    from pathlib import Path

    from alda.config import build_dataclass, load_yaml
    from alda.run.directory import normalized_config

    # The comparison's DARLA run, committed before the key existed.
    run = Path(__file__).parents[1] / "docs/results/comparison_cartpole/" \
        "cartpole-balance__darla__seed1"
    recorded = load_yaml((run / "config.yaml").read_text(), "config.yaml")
    assert "reconstruction" not in recorded["agent"]
    agent_cfg = build_dataclass(DARLAConfig, recorded["agent"], prefix="agent")
    assert agent_cfg.reconstruction == "pixel" and agent_cfg.dae_updates is None
    # ... and means the same run as the same config with the pixel target written out.
    explicit = {**recorded, "agent": {**recorded["agent"], "reconstruction": "pixel"}}
    assert normalized_config(recorded) == normalized_config(explicit)
    # An old checkpoint's networks and optimisers: exactly a pixel agent's.
    old = make("darla", OBS, 1, DARLAConfig(**DAE_SMALL))
    make("darla", OBS, 1, {k: v for k, v in DAE_SMALL.items()}).load_train_state(
        old.train_state())
    # The presets, in contrast, run DARLA's own target.
    assert make_config("darla_cartpole_balance").agent.reconstruction == "dae"


DAE_RUN = DARLA_RUN + ["agent.reconstruction=dae", "agent.dae_bottleneck=6",
                       "agent.dae_updates=4"]


@pytest.fixture(scope="module")
def full_dae_darla(tmp_path_factory):
    """The tiny DAE-target run, and the DAE's weights after each stage-1 update."""
    run = tmp_path_factory.mktemp("darla_dae") / "full"
    t = Trainer(make_config("cpu", DAE_RUN), run, quiet=True)
    original, dae_after = t.agent.pretrain_update, []

    def recorded(replay, step, index):
        metrics = original(replay, step, index)
        dae_after.append({k: v.clone() for k, v in t.agent.dae.state_dict().items()})
        return metrics

    t.agent.pretrain_update = recorded
    t.run()
    return run, dae_after


def test_a_tiny_run_with_the_dae_target_trains_the_dae_then_the_beta_vae(full_dae_darla):
    run, dae_after = full_dae_darla
    pre = rows(run / "pretrain.csv")
    assert [int(float(r["update"])) for r in pre] == [2, 4, 6, 8, 10]
    assert all(r["dae_loss"] and not r["kl"] for r in pre[:2])  # the DAE's 4 updates
    assert all(r["kl"] and r["reconstruction"] and not r["dae_loss"] for r in pre[2:])
    # The DAE learns in its 4 updates and is frozen through the beta-VAE's 6.
    assert len(dae_after) == 10
    assert any(not torch.equal(dae_after[0][k], dae_after[3][k]) for k in dae_after[0])
    assert all(torch.equal(dae_after[3][k], d[k]) for d in dae_after[4:] for k in d)
    ckpt = sorted((run / "checkpoints").glob("step_*.pt"))[-1]
    state = torch.load(ckpt, weights_only=True)
    assert state["pretrain_done"] == 10 and state["step"] == 100
    assert all(torch.equal(v, state["agent"]["networks"][f"dae.{k}"])
               for k, v in dae_after[-1].items())
    assert "dae" in state["agent"]["optimizers"]
    evals = rows(run / "eval.csv")
    assert evals and all(math.isfinite(float(r["return_mean"])) for r in evals)


@pytest.mark.slow
def test_a_dae_target_run_stopped_in_the_daes_part_resumes_there_exactly(
        tmp_path, full_dae_darla):
    t = Trainer(make_config("cpu", DAE_RUN), tmp_path / "run", quiet=True)
    original = t.agent.pretrain_update

    def stop_in_the_dae(replay, step, index):
        metrics = original(replay, step, index)
        if index == 2:
            t._stop_signal = signal.SIGTERM
        return metrics

    t.agent.pretrain_update = stop_in_the_dae
    assert t.run()["stopped"]
    resumed = Trainer(make_config("cpu", DAE_RUN), tmp_path / "run", resume=True,
                      quiet=True)
    assert resumed.state.pretrain_done == 3
    resumed.run()
    for name in ("train.csv", "pretrain.csv", "eval.csv"):
        _same(full_dae_darla[0], tmp_path / "run", name)


def test_the_daes_budget_follows_the_beta_vaes_with_a_floor():
    from alda.agents.darla import DAE_MIN_UPDATES, stage_one_dae_updates

    dae = DARLAConfig(reconstruction="dae")
    assert DAE_MIN_UPDATES == 4_800
    assert stage_one_dae_updates(dae, 1_600) == 4_800  # the comparison's 1,600 frames
    assert stage_one_dae_updates(dae, 50_000) == 50_000  # the paper-scale preset's
    assert stage_one_dae_updates(DARLAConfig(reconstruction="dae", dae_updates=7), 10) == 7
    assert stage_one_dae_updates(DARLAConfig(), 1_600) == 0  # the pixel target: no DAE
    agent = _dae_agent(dae_updates=3, vae_updates=5)
    assert agent.pretrain_length(0, 30) == 8 and agent.representation.dae_length(30) == 3


def test_stage_two_from_a_dae_target_runs_stage_one(tmp_path, full_dae_darla):
    source = sorted((full_dae_darla[0] / "checkpoints").glob("step_*.pt"))[-1]
    cfg = make_config("cpu", DAE_RUN[:-1] + ["agent.vae_updates=0",
                                             f"agent.vae_from={source}", "train.steps=40"])
    t = Trainer(cfg, tmp_path / "run", quiet=True)
    assert t.agent.representation.dae is None  # stage 1 is the other run's: no DAE to train here
    saved = torch.load(source, weights_only=True)["agent"]["networks"]
    assert all(torch.equal(v, saved[f"vae.{k}"]) for k, v in t.agent.vae.state_dict().items())
    t.run()
    assert not (tmp_path / "run" / "pretrain.csv").exists()
