"""The agents beside ALDA: what makes each that agent, and that every registered agent
trains end to end, checkpoints and resumes through the shared harness."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import yaml
from test_train import same_agent, stop_after_update

from alda.agents import AGENTS, load_agent, make
from alda.analysis.analyze import analyze
from alda.envs import make_env
from alda.errors import AldaError
from alda.replay import Batch
from alda.run.loop import Trainer, make_config

OBS = (9, 64, 64)
SMALL = {"hidden_dim": 32, "embedding_size": 32}
# Every agent the project registers: a new built-in agent is tested here by adding its file
# (and its `tiny_settings`, the overrides that make its run take seconds).
BUILT_IN = tuple(n for n, cls in AGENTS.items() if cls.__module__.startswith("alda.agents."))


# The observation an agent reads (pixels unless its class says otherwise): its runs and
# environments here are of that kind; the conv-stack tests are of the pixel agents.
def observation_of(name: str) -> str:
    return getattr(AGENTS[name], "observation", "pixels")


PIXEL_AGENTS = tuple(n for n in BUILT_IN if observation_of(n) == "pixels")


def random_batch(b: int = 4, action_dim: int = 2, seed: int = 0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(obs=torch.randint(0, 256, (b, *OBS), generator=g, dtype=torch.uint8),
                 next_frame=torch.randint(0, 256, (b, 3, 64, 64), generator=g,
                                          dtype=torch.uint8),
                 action=torch.rand(b, action_dim, generator=g) * 2 - 1,
                 reward=torch.rand(b, 1, generator=g), not_done=torch.ones(b, 1))


def trained_by(agent, loss: torch.Tensor) -> set[str]:
    agent.zero_grad(set_to_none=True)
    loss.backward()
    return {n.split(".")[0] for n, p in agent.named_parameters()
            if p.grad is not None and p.grad.abs().sum() > 0}


def test_pixel_sac_has_no_decoder_and_its_critic_trains_the_encoder():
    torch.manual_seed(0)
    agent = make("sac", OBS, 2, SMALL)
    assert not hasattr(agent, "decoder") and not hasattr(agent, "latent")
    batch = random_batch()
    loss, _ = agent.critic_loss(batch, agent.encode(batch))
    assert trained_by(agent, loss) == {"encoder", "history_encoder", "critic",
                                       "critic_projection"}
    loss, _, _ = agent.actor_loss(agent.encode(batch))
    assert trained_by(agent, loss) == {"actor", "actor_projection"}
    critic_params = {id(p) for g in agent.critic_optimizer.param_groups for p in g["params"]}
    assert {id(p) for p in agent.encoder.parameters()} <= critic_params


def test_critic_gradient_reaches_the_encoder_in_alda_cg_and_not_in_alda():
    batch = random_batch()
    torch.manual_seed(0)
    alda = make("alda", OBS, 2, SMALL)
    torch.manual_seed(0)
    cg = make("alda_cg", OBS, 2, SMALL)
    loss, _ = alda.critic_loss(batch, alda.encode(batch))
    assert "encoder" not in trained_by(alda, loss)
    loss, _ = cg.critic_loss(batch, cg.encode(batch))
    assert {"encoder", "history_encoder", "critic"} <= trained_by(cg, loss)
    critic_params = {id(p) for g in cg.critic_optimizer.param_groups for p in g["params"]}
    assert {id(p) for p in cg.encoder.parameters()} <= critic_params
    # Whole updates run (the ALDA loss re-encodes after the critic has stepped the
    # encoder), and the encoder moves under both losses.
    before = [p.clone() for p in cg.encoder.parameters()]
    for step in range(2):
        m = cg.update_batch(random_batch(seed=step), step)
        assert np.isfinite(list(m.values())).all() and m["bce"] > 0
    assert not all(torch.equal(a, b) for a, b in zip(before, cg.encoder.parameters()))


def tiny_run(name: str, *extra: str) -> list[str]:
    """A run of agent `name` in seconds: 40 agent steps an episode, a checkpoint every 20."""
    return [f"agent_name={name}", "env.action_repeat=25", "train.seed_steps=20",
            "train.seed_updates=1", "train.batch_size=4", "train.eval_episodes=0",
            "train.log_every=10", "train.threads=1", "train.checkpoint_every=20",
            "train.analysis_frames=0", *AGENTS[name].tiny_settings, *extra]


@pytest.mark.parametrize("name", BUILT_IN)
def test_every_agent_trains_checkpoints_and_resumes(tmp_path, name):
    assert name in AGENTS
    common = tiny_run(name)
    run = tmp_path / name
    Trainer(make_config("cpu", common + ["train.steps=21"]), run, quiet=True).run()
    cfg = make_config("cpu", common + ["train.steps=22"])
    Trainer(cfg, run, resume=True, quiet=True).run()
    ckpt = sorted((run / "checkpoints").glob("step_*.pt"))[-1]
    state = torch.load(ckpt, weights_only=True)
    assert state["agent_name"] == name and state["step"] == 22 and state["updates"] == 2
    # Every agent with an encoder of frames: alda analyze scores its latents against the
    # state (RePo's latent is its filter's belief over an episode: not a frame encoder).
    if name == "repo":
        return
    loaded = load_agent(ckpt)
    env = make_env("cartpole-balance", image_size=obs_side(name), action_repeat=25,
                   observation=observation_of(name))
    if observation_of(name) == "state":  # no frames: one clear reason, nothing analysed
        with pytest.raises(AldaError, match="reads the task's state vector, not frames"):
            analyze(loaded.agent.eval(), env, tmp_path / "analysis", frames=50, quiet=True)
        return
    summary = analyze(loaded.agent.eval(), env, tmp_path / "analysis", frames=50, quiet=True)
    assert "disentanglement.csv" in summary["files"], summary["skipped"]
    assert set(summary["disentanglement"]) >= {"train/encoder_output"}


@pytest.mark.slow
@pytest.mark.parametrize("name", BUILT_IN)
def test_every_agent_stopped_mid_episode_resumes_bit_for_bit(tmp_path, name):
    # The stop at step 25 is 5 steps into the second episode, after the checkpoint at 20,
    # so the resumed run first acts on an observation restored from its checkpoint.
    common = tiny_run(name, "train.steps=30", "train.deterministic=true")
    Trainer(make_config("cpu", common), tmp_path / "full", quiet=True).run()
    t = Trainer(make_config("cpu", common), tmp_path / "run", quiet=True)
    stop_after_update(t, 25)
    assert t.run()["stopped"]
    Trainer(make_config("cpu", common), tmp_path / "run", resume=True, quiet=True).run()
    same_agent(tmp_path / "full", tmp_path / "run")


def test_qlae_quantises_by_argmin_and_its_two_losses_train_codebook_and_encoder():
    from alda.agents.qlae import QuantizedLatent

    q = QuantizedLatent(num_latents=2, values_per_latent=5)  # codebook -1, -0.5, 0, 0.5, 1
    z = torch.tensor([[0.2, -0.8], [0.3, 0.9]], requires_grad=True)
    assert torch.equal(q(z), torch.tensor([[0.0, -1.0], [0.5, 1.0]]))
    assert torch.equal(q.weights(z)[0, 0], torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0]))
    # Straight-through: the value of z_q, the gradient of z.
    zq = q(z)
    out = q.straight_through(z, zq)
    assert torch.equal(out, zq)
    (out * torch.tensor([[1.0, 2.0], [3.0, 4.0]])).sum().backward()
    assert torch.equal(z.grad, torch.tensor([[1.0, 2.0], [3.0, 4.0]]))

    torch.manual_seed(0)
    agent = make("qlae", OBS, 2, SMALL)
    assert agent.config.quantization_weight == 0.01 and agent.config.commitment_weight == 0.01
    batch = random_batch()
    z_new = agent.encode(batch).z_new
    loss, metrics = agent.representation.autoencoder_loss(batch, z_new)
    assert {"quantization", "commitment", "bce"} <= set(metrics)
    assert trained_by(agent, loss) == {"encoder", "decoder", "latent"}  # codebook moves
    # A zero quantisation weight would leave the codebook fixed: refused.
    from alda.errors import AldaError

    with pytest.raises(AldaError, match="codebook never moves"):
        make("qlae", OBS, 2, {"quantization_weight": 0.0})


def test_bioae_latents_are_non_negative_and_its_energies_are_the_papers():
    torch.manual_seed(0)
    agent = make("bioae", OBS, 2, SMALL)
    assert not list(agent.latent.parameters()) and "latent" not in agent.optimizers()
    z = torch.tensor([[-1.0, 2.0, 0.5]])
    assert torch.equal(agent.latent(z), torch.tensor([[0.0, 2.0, 0.5]]))
    batch = random_batch()
    z_new = agent.encode(batch).z_new
    loss, m = agent.representation.autoencoder_loss(batch, z_new)
    # Activity energy: 0.5 * sum of squared rectified latents, mean over frames.
    expected = (0.5 * torch.relu(z_new).pow(2)).sum(-1).mean()
    assert m["activity_energy"].item() == pytest.approx(expected.item(), rel=1e-6)
    linear = [mod for mod in agent.decoder.modules() if isinstance(mod, torch.nn.Linear)]
    assert m["weight_energy"].item() == pytest.approx(
        sum(float(mod.weight.detach().pow(2).sum()) for mod in linear), rel=1e-6)
    # BCE is summed over the 3x64x64 pixels of a frame (mean over frames).
    assert m["bce"].item() > 64 * 64 * 3 * 0.1
    assert trained_by(agent, loss) == {"encoder", "decoder"}
    # The critic reads the rectified latents detached: no gradient into the encoder.
    c_loss, _ = agent.critic_loss(batch, agent.encode(batch))
    assert "encoder" not in trained_by(agent, c_loss)
    assert agent.optimizers()["autoencoder"].param_groups[0]["weight_decay"] == 0.0


def test_framestack_encodes_and_reconstructs_the_9_channel_stack_without_history_encoder():
    torch.manual_seed(0)
    agent = make("alda_framestack", OBS, 2, SMALL)
    assert agent.encoder.convs[0].in_channels == 9
    assert agent.decoder.deconvs[-1].out_channels == 9
    assert not hasattr(agent, "history_encoder")
    assert agent.critic_projection.net[0].in_features == 12  # the associated latents
    batch = random_batch()
    encoded = agent.encode(batch)
    assert encoded.z_new.shape == (4, 12) and encoded.z_obs.shape == (4, 1, 12)
    logits = agent.fast.decode(agent.decoder, encoded.z_new)
    assert logits.shape == batch.obs.shape  # the whole stack is reconstructed
    loss, _ = agent.representation.autoencoder_loss(batch, encoded.z_new)
    assert trained_by(agent, loss) == {"encoder", "decoder"}
    c_loss, _ = agent.critic_loss(batch, agent.encode(batch))
    assert trained_by(agent, c_loss) == {"critic", "critic_projection", "latent"}
    m = agent.update_batch(batch, 0)
    assert np.isfinite(list(m.values())).all()


@pytest.mark.parametrize("num_latents,width", [(12, 64), (20, 96), (32, 144), (64, 272)])
def test_latent_count_study_history_encoder_width_follows(num_latents, width):
    # The flattened widths are those of the release's table for these latent counts.
    torch.manual_seed(0)
    agent = make("alda", OBS, 2, {**SMALL, "num_latents": num_latents, "beta": 10.0})
    assert agent.history_encoder.linear.in_features == width
    m = agent.update_batch(random_batch(), 0)
    assert np.isfinite(list(m.values())).all()


def test_any_agent_can_collect_its_training_episodes_in_another_suite(tmp_path):
    cfg = make_config("cpu", ["agent_name=sac", "env.train_suite=color_easy",
                              "env.image_size=32", "train.eval_suites=[train,color_hard]",
                              "agent.hidden_dim=16", "agent.embedding_size=16"])
    trainer = Trainer(cfg, tmp_path / "run", quiet=True)
    assert trainer.env.unwrapped.suite == "color_easy"
    assert trainer.evaluator.suites == ["train", "color_hard"]  # evaluation unchanged
    trainer.evaluator.close()


def test_sac_ae_autoencoder_losses_and_what_trains_what():
    from alda.agents.sac_ae import dequantised_target

    # 5-bit dequantisation: 255 -> floor(255 / 8) / 32 - 0.5 = 0.46875, plus noise < 1/32.
    t = dequantised_target(torch.tensor([0, 8, 255], dtype=torch.uint8))
    assert torch.all(t >= torch.tensor([-0.5, -0.46875, 0.46875]))
    assert torch.all(t < torch.tensor([-0.5, -0.46875, 0.46875]) + 1 / 32)

    torch.manual_seed(0)
    agent = make("sac_ae", OBS, 2, {"hidden_dim": 32})
    assert agent.encoder.side == 25 and agent.encoder.out_dim == 32 * 25 * 25
    # Each head has its own readout (Linear + LayerNorm + tanh to 50) of the shared convs.
    for readout in (agent.critic_projection, agent.actor_projection):
        assert readout.net[0].in_features == 32 * 25 * 25
        assert readout.net[0].out_features == 50
    assert agent.actor_projection.net[0].weight.data_ptr() != \
        agent.critic_projection.net[0].weight.data_ptr()
    batch = random_batch()
    assert agent.decoder(agent.representation.feature(batch.obs)).shape == batch.obs.shape
    loss, m = agent.representation.reconstruction_loss(batch)
    h = agent.representation.feature(batch.obs)
    assert m["latent_l2"].item() == pytest.approx((0.5 * h.pow(2).sum(1)).mean().item(),
                                                  rel=1e-5)
    assert loss.item() == pytest.approx(m["reconstruction_mse"].item()
                                        + 1e-6 * m["latent_l2"].item(), rel=1e-6)
    # The autoencoder trains the convs, the critic's readout and the decoder.
    assert trained_by(agent, loss) == {"encoder", "critic_projection", "decoder"}
    c_loss, _ = agent.critic_loss(batch, agent.encode(batch))
    assert trained_by(agent, c_loss) == {"encoder", "critic_projection", "critic"}
    a_loss, _, _ = agent.actor_loss(agent.encode(batch))
    # The actor's loss trains its own readout and MLP, never the shared convolutions.
    assert trained_by(agent, a_loss) == {"actor", "actor_projection"}
    owned = {id(p) for g in agent.actor_optimizer.param_groups for p in g["params"]}
    assert {id(p) for p in agent.actor_projection.parameters()} <= owned
    assert not owned & {id(p) for p in agent.encoder.parameters()}
    enc = {id(p) for g in agent.optimizers()["encoder"].param_groups for p in g["params"]}
    assert enc == {id(p) for m in (agent.encoder, agent.critic_projection)
                   for p in m.parameters()}
    # An actor step moves the actor's readout and leaves the convolutions as they were.
    convs = [p.detach().clone() for p in agent.encoder.parameters()]
    readout = [p.detach().clone() for p in agent.actor_projection.parameters()]
    agent.actor_optimizer.zero_grad(set_to_none=True)
    agent.actor_loss(agent.encode(batch))[0].backward()
    agent.actor_optimizer.step()
    assert all(torch.equal(a, b) for a, b in zip(convs, agent.encoder.parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(readout,
                                                     agent.actor_projection.parameters()))
    assert agent.optimizers()["decoder"].param_groups[0]["weight_decay"] == pytest.approx(1e-7)
    assert agent.optimizers()["encoder"].param_groups[0]["weight_decay"] == 0
    m = agent.update_batch(batch, 0)
    assert "reconstruction_mse" in m and np.isfinite(list(m.values())).all()


def test_svea_trains_the_critic_on_two_views_with_one_clean_target():
    from alda.agents.svea import Views

    torch.manual_seed(0)
    agent = make("svea", OBS, 2, {"hidden_dim": 32, "augmentation": "conv"})
    assert agent.cnn.out_dim == 32 * 11 * 11 and agent.critic_projection.net[0].out_features == 100
    batch = random_batch()
    views = agent.encode(batch)
    assert views.obs.shape == views.augmented.shape == batch.obs.shape
    other = Views(views.obs, views.next_obs, torch.rand_like(views.augmented) * 255)
    torch.manual_seed(5)
    loss, m = agent.critic_loss(batch, views)
    torch.manual_seed(5)
    _, m_other = agent.critic_loss(batch, other)
    # The target and the clean view's loss do not see the augmented view.
    assert m["target_q"] == m_other["target_q"]
    assert m["critic_loss_clean"] == m_other["critic_loss_clean"]
    assert m["critic_loss_augmented"] != m_other["critic_loss_augmented"]
    assert loss.item() == pytest.approx(0.5 * m["critic_loss_clean"].item()
                                        + 0.5 * m["critic_loss_augmented"].item(), rel=1e-6)
    # The augmented view's loss alone trains the shared CNN.
    agent.zero_grad(set_to_none=True)
    m["critic_loss_augmented"].backward()
    assert agent.cnn.convs[0].weight.grad.abs().sum() > 0
    m = agent.update_batch(batch, 0)
    assert np.isfinite(list(m.values())).all()


def test_svea_without_augmentation_trains_on_the_shifted_clean_view_only():
    """SVEA (color easy): agent.augmentation=none, no augmented view, no image folder."""
    torch.manual_seed(0)
    agent = make("svea", OBS, 2, {"hidden_dim": 32, "augmentation": "none"})
    batch = random_batch()
    views = agent.encode(batch)
    assert views.augmented is None and agent.representation.overlay is None
    loss, m = agent.critic_loss(batch, views)
    assert "critic_loss_augmented" not in m
    assert loss.item() == pytest.approx(1.0 * m["critic_loss_clean"].item(), rel=1e-6)
    assert np.isfinite(list(agent.update_batch(batch, 0).values())).all()


def test_svea_overlay_without_images_names_the_two_ways_out():
    from alda.errors import AldaError

    with pytest.raises(AldaError, match="agent.overlay_images=PATH.*agent.augmentation=conv"):
        make_config("cpu", ["agent_name=svea"])


def test_each_agent_declares_what_alda_analyze_reads():
    from alda.agents.base import ANALYSIS_PARTS, DecodesLatents, FrameLatents, LatentModel

    capabilities = {"frame_latents": FrameLatents, "latent_model": LatentModel,
                    "decode_latents": DecodesLatents}
    assert set(capabilities.values()) == set(ANALYSIS_PARTS)
    full = set(capabilities)
    expected = {"alda": full, "alda_cg": full, "alda_framestack": full, "qlae": full,
                "bioae": full, "sac": {"frame_latents"}, "svea": {"frame_latents"},
                "sac_ae": {"frame_latents", "decode_latents"},
                "darla": {"frame_latents", "decode_latents"}, "repo": set(),
                "sac_state": set(), "repo_state": set()}
    for name, parts in expected.items():
        agent_cls = AGENTS[name]
        declared = {p for p, capability in capabilities.items()
                    if issubclass(agent_cls, capability)}
        assert declared == parts, name


def test_decoded_frames_are_images_and_darla_stores_its_decoder_once():
    torch.manual_seed(0)
    batch = random_batch()
    for name, settings in (("sac_ae", {"hidden_dim": 32}),
                           ("darla", {"hidden_dim": 32, "latent_dim": 4})):
        agent = make(name, OBS, 2, settings)
        z = agent.frame_latents(batch.obs)[:, -1]
        frames = agent.decode_latents(z)
        assert frames.dtype == torch.uint8 and frames.shape == (4, 3, 64, 64), name
    keys = agent.state_dict().keys()
    assert not any(k.startswith("decoder.") for k in keys)  # once, as vae.decoder.*
    # A checkpoint of the old layout (the decoder also as `decoder.*`) still loads.
    state = agent.train_state()
    state["networks"] = {**state["networks"], **{
        "decoder." + k[len("vae.decoder."):]: v for k, v in state["networks"].items()
        if k.startswith("vae.decoder.")}}
    make("darla", OBS, 2, {"hidden_dim": 32, "latent_dim": 4}).load_train_state(state)


# ------------------------------------------------------- every agent on the fast path
def tiny_agent_settings(name: str) -> tuple[int, dict]:
    """(frame side, agent settings) from an agent's `tiny_settings`."""
    side, settings = 64, {}
    for item in AGENTS[name].tiny_settings:
        key, value = item.split("=", 1)
        if key == "env.image_size":
            side = int(value)
        elif key.startswith("agent."):
            settings[key[len("agent."):]] = yaml.safe_load(value)
    return side, settings


def obs_side(name: str) -> int:
    return tiny_agent_settings(name)[0]


def tiny_pair(name: str, speed: dict) -> tuple:
    """Agent `name` at its tiny settings twice with the same weights: fp32 eager, and
    with the speed section `speed`."""
    side, settings = tiny_agent_settings(name)
    torch.manual_seed(0)
    ref = make(name, (9, side, side), 2, settings)
    other = make(name, (9, side, side), 2, settings, speed)
    other.load_state_dict(ref.state_dict())
    return ref, other


def tiny_batches(agent, n: int = 2) -> list:
    """Batches of random frames of the kind the agent samples (transitions or sequences)."""
    from alda.perf.bench import _filled_replay

    buf = _filled_replay(agent.action_dim, n=150, side=agent.obs_shape[-1])
    c = agent.config
    if hasattr(c, "sequence_length"):
        return [buf.sample_sequences(c.batch_size, c.sequence_length) for _ in range(n)]
    return [buf.sample(8) for _ in range(n)]


def paired_steps(ref, other, steps: int = 2) -> list[tuple[dict, dict]]:
    """The pre-training update, then ordinary updates (with and without the actor step),
    of both agents on the same batches with the same sampling noise, each from the same
    weights and optimiser states (the reference's), so that each update's metrics differ
    only by how that update computes."""
    from alda.agents.base import pretrain_update
    from alda.perf.bench import OneBatch

    out = []
    for step, batch in enumerate(tiny_batches(ref, steps + 1)):
        pair = []
        other.load_train_state(copy.deepcopy(ref.train_state()))
        for agent in (ref, other):
            torch.manual_seed(10 + step)
            replay = OneBatch(batch)
            pair.append(pretrain_update(agent, replay, step, 0) if step == 0
                        else agent.update(replay, step))
        out.append(tuple(pair))
    return out


# Metrics an update computes before its first optimiser step (the critic's, RePo's model's,
# DARLA's stage-1 beta-VAE's): from the same weights they differ only by rounding. Later
# metrics read weights an Adam step has moved, and Adam moves a weight by about its
# learning rate whatever its gradient's size, so in these tiny networks rounding noise on
# near-zero gradients moves them by up to ~10%: they are only checked to be there.
FIRST_COMPUTED = {"critic_loss", "q1", "q2", "target_q", "critic_loss_clean",
                  "critic_loss_augmented", "reward_loss", "kl", "vae_loss", "reconstruction"}


def assert_same_update(m_ref: dict, m_other: dict, rel: float, abs: float) -> None:
    assert m_ref.keys() == m_other.keys() and m_ref.keys() & FIRST_COMPUTED
    for k, v in m_ref.items():
        if k in FIRST_COMPUTED:
            assert m_other[k] == pytest.approx(v, rel=rel, abs=abs), k
        assert np.isfinite(m_other[k]), k


def conv_calls(agent) -> list[tuple[bool, bool]]:
    """(autocast on, input channels-last) of every conv call from now on."""
    seen: list[tuple[bool, bool]] = []
    for _, module in agent.named_modules():
        if isinstance(module, (torch.nn.Conv2d, torch.nn.ConvTranspose2d)):
            module.register_forward_pre_hook(lambda m, args: seen.append((
                torch.is_autocast_enabled("cpu"),
                args[0].is_contiguous(memory_format=torch.channels_last))))
    return seen


@pytest.mark.parametrize("name", PIXEL_AGENTS)
def test_every_agent_runs_its_conv_stacks_in_bf16_and_matches_fp32(name):
    ref, bf16 = tiny_pair(name, {"precision": "bf16"})
    assert ref.conv_stacks and bf16.fast.precision(torch.device("cpu")) == "bf16"
    seen = conv_calls(bf16)
    for m32, m16 in paired_steps(ref, bf16):
        # bfloat16 keeps ~3 significant digits: the losses agree to a few percent.
        assert m32.keys() == m16.keys()
        for k, v in m32.items():
            assert m16[k] == pytest.approx(v, rel=0.05, abs=0.05), k
    obs = np.random.default_rng(1).integers(0, 256, ref.obs_shape, dtype=np.uint8)
    bf16.act(obs, sample=False)
    # Every convolution of the updates and of acting ran under bf16 autocast: no conv
    # stack of the agent bypasses the fast path.
    assert seen and all(autocast for autocast, _ in seen)


@pytest.mark.parametrize("name", PIXEL_AGENTS)
def test_every_agent_takes_channels_last_layers_with_the_same_numbers(name):
    side, settings = tiny_agent_settings(name)
    layers = list(make(name, (9, side, side), 2, settings).conv_layers())
    ref, mixed = tiny_pair(name, {"channels_last_layers": layers})
    seen = conv_calls(mixed)
    for m_ref, m_mixed in paired_steps(ref, mixed):  # only the memory layout differs
        assert_same_update(m_ref, m_mixed, rel=1e-4, abs=1e-5)
    assert seen and all(channels_last for _, channels_last in seen)
    assert ref.state_dict().keys() == mixed.state_dict().keys()


@pytest.mark.slow
@pytest.mark.parametrize("name", PIXEL_AGENTS)
def test_every_agent_compiles_its_conv_stacks_with_the_same_numbers(name):
    ref, compiled = tiny_pair(name, {"compile": "default"})
    for m_ref, m_compiled in paired_steps(ref, compiled):
        # Compiled kernels fuse and reorder float sums: equal up to float rounding.
        assert_same_update(m_ref, m_compiled, rel=1e-3, abs=1e-4)
    # The compiled views were used, and stay out of the module tree: checkpoints of
    # compiled and eager agents are interchangeable.
    assert compiled.fast._compiled
    ref.load_state_dict(compiled.state_dict())


def test_speed_settings_an_agent_cannot_apply_are_one_clear_error():
    from alda.agents.base import Agent
    from alda.config import SpeedConfig

    class Stackless(AGENTS["alda"]):  # as an agent of another package that names none
        name = "stackless"
        conv_stacks = ()

    agent = Stackless((9, 32, 32), 2, AGENTS["alda"].config_class(hidden_dim=16))
    assert isinstance(agent, Agent)
    agent.use_speed(SpeedConfig(precision="auto"))  # auto: fp32 where nothing can take bf16
    for bad in ({"precision": "bf16"}, {"compile": "default"},
                {"channels_last_layers": ["encoder.convs.0"]}):
        with pytest.raises(AldaError, match="stackless runs no conv stack through the fast "
                                            "path"):
            agent.use_speed(SpeedConfig(**bad))



class CountingReplay:
    """A run's replay that records how many transitions each draw asks for."""

    def __init__(self, replay):
        self.replay, self.asked = replay, []

    def sample(self, batch_size: int) -> Batch:
        self.asked.append(batch_size)
        return self.replay.sample(batch_size)


@pytest.mark.parametrize("name", [n for n in BUILT_IN if AGENTS[n].samples == "transitions"])
def test_an_agent_of_transitions_draws_the_run_batch_at_every_update(tmp_path, name):
    # The run's train.batch_size reaches the agent (the replay holds no batch size), and
    # the agent asks the replay for exactly that many at every update.
    t = Trainer(make_config("cpu", tiny_run(name, "train.batch_size=6", "train.steps=21")),
                tmp_path / "run", quiet=True)
    t.run()
    replay = CountingReplay(t.replay)
    t.agent.update(replay, 22)
    assert t.agent.batch_size == 6 and replay.asked == [6]


def test_an_agent_of_sequences_keeps_its_own_batch_and_refuses_one_of_transitions(
        tmp_path, capsys):
    with pytest.raises(AldaError, match="repo samples sequences, its own batch"):
        make("repo", OBS, 2, batch_size=64)
    cfg = make_config("cpu", tiny_run("repo", "train.batch_size=7"))
    agent = Trainer(cfg, tmp_path / "run", quiet=True).agent
    assert not hasattr(agent, "batch_size") and agent.config.batch_size == 2
    assert "train.batch_size (7) does not apply to repo" in capsys.readouterr().err
