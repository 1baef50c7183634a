"""SAC+ALDA: which loss trains which part, the TD target, targets, and the fast path."""

import copy

import numpy as np
import pytest
import torch

from alda.agents import ALDAConfig, make
from alda.agents.base import soft_update
from alda.agents.sac import soft_td_target
from alda.networks import HistoryEncoder, fold_frames, unfold_latents
from alda.replay import Batch

OBS = (9, 64, 64)


def random_batch(b: int = 4, action_dim: int = 2, seed: int = 0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(
        obs=torch.randint(0, 256, (b, *OBS), generator=g, dtype=torch.uint8),
        next_frame=torch.randint(0, 256, (b, 3, 64, 64), generator=g, dtype=torch.uint8),
        action=torch.rand(b, action_dim, generator=g) * 2 - 1,
        reward=torch.rand(b, 1, generator=g),
        not_done=torch.ones(b, 1),
    )


@pytest.fixture(scope="module")
def agent():
    torch.manual_seed(0)
    return make("alda", OBS, 2)


def grads_of(module):
    return [p.grad for p in module.parameters()]


def has_grad(module) -> bool:
    return any(g is not None and g.abs().sum() > 0 for g in grads_of(module))


def test_parts_have_the_papers_names(agent):
    for name in ("encoder", "latent", "history_encoder", "decoder", "actor", "critic",
                 "actor_projection", "critic_projection", "encoder_target", "latent_target",
                 "critic_target"):
        assert hasattr(agent, name)
    assert agent.latent.beta == 100.0 and agent.latent.codebook.shape == (12, 12)


def test_initialisation_follows_the_spec():
    torch.manual_seed(0)
    a = make("alda", OBS, 2)
    # Every Linear, the history encoder's included, is orthogonal with zero bias.
    for part in (a.encoder, a.decoder, a.history_encoder, a.actor_projection,
                 a.critic_projection, a.actor, a.critic):
        for m in part.modules():
            if isinstance(m, torch.nn.Linear):
                w = m.weight
                gram = w @ w.T if w.shape[0] <= w.shape[1] else w.T @ w
                assert torch.allclose(gram, torch.eye(len(gram)), atol=1e-4)
                assert torch.count_nonzero(m.bias) == 0
    # Delta-orthogonal 2D (transposed) convolutions: only the centre tap is non-zero.
    for part in (a.encoder, a.decoder):
        for m in part.modules():
            if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d)):
                c = m.kernel_size[0] // 2
                w = m.weight.clone()
                centre = w[:, :, c, c].clone()
                w[:, :, c, c] = 0
                assert torch.count_nonzero(w) == 0 and torch.count_nonzero(centre) > 0
                assert torch.count_nonzero(m.bias) == 0
    # The history encoder's Conv1d layers keep PyTorch's default (non-zero bias).
    conv1d = [m for m in a.history_encoder.modules() if isinstance(m, torch.nn.Conv1d)]
    assert len(conv1d) == 2 and all(torch.count_nonzero(m.bias) > 0 for m in conv1d)


def test_frame_folding_and_unfolding_keeps_frames_in_order():
    b, k = 2, 3
    obs = torch.zeros(b, 3 * k, 4, 4)
    for i in range(b):
        for j in range(k):
            obs[i, 3 * j:3 * j + 3] = 10 * i + j
    folded = fold_frames(obs)
    assert folded.shape == (b * k, 3, 4, 4)
    assert [folded[n, 0, 0, 0].item() for n in range(b * k)] == [0, 1, 2, 10, 11, 12]
    z = folded[:, 0, 0, :1].repeat(1, 12)  # a "latent" that remembers the frame id
    un = unfold_latents(z, k)
    assert un.shape == (b, k, 12)
    assert un[1, :, 0].tolist() == [10, 11, 12]


def test_history_encoder_shapes():
    h = HistoryEncoder(12, 3, 256)
    assert h(torch.zeros(5, 3, 12)).shape == (5, 256)
    assert h.linear.in_features == 64  # 16 channels x 4


def test_critic_loss_sends_no_gradient_into_the_encoder(agent):
    agent.zero_grad(set_to_none=True)
    batch = random_batch()
    loss, _ = agent.critic_loss(batch, agent.encode(batch))
    loss.backward()
    assert not has_grad(agent.encoder)
    assert has_grad(agent.critic) and has_grad(agent.critic_projection)
    assert has_grad(agent.history_encoder)
    assert not has_grad(agent.actor) and not has_grad(agent.actor_projection)


def test_actor_loss_trains_only_actor_and_its_projection(agent):
    agent.zero_grad(set_to_none=True)
    loss, alpha_loss, _ = agent.actor_loss(agent.encode(random_batch()))
    loss.backward()
    trained = {n.split(".")[0] for n, p in agent.named_parameters()
               if p.grad is not None and p.grad.abs().sum() > 0}
    assert trained == {"actor", "actor_projection"}


def test_alda_loss_trains_encoder_and_decoder_not_codebook(agent):
    agent.zero_grad(set_to_none=True)
    batch = random_batch()
    loss, metrics = agent.representation.autoencoder_loss(batch, agent.encode(batch).z_new)
    loss.backward()
    trained = {n.split(".")[0] for n, p in agent.named_parameters()
               if p.grad is not None and p.grad.abs().sum() > 0}
    assert trained == {"encoder", "decoder"}
    assert 0 < metrics["bce"] < 1.0 and metrics["psnr"] > 0


def test_codebook_fixed_without_quantisation_and_moves_with_it():
    torch.manual_seed(0)
    plain = make("alda", OBS, 2)
    before = plain.latent.codebook.detach().clone()
    for step in range(2):
        plain.update_batch(random_batch(seed=step), step)
    assert torch.equal(plain.latent.codebook, before)  # the critic's gradient was cleared

    torch.manual_seed(0)
    quant = make("alda", OBS, 2, {"quantization_weight": 0.01})
    for step in range(2):
        quant.update_batch(random_batch(seed=step), step)
    assert not torch.equal(quant.latent.codebook, before)


def test_weight_decay_reaches_only_encoder_and_decoder(agent):
    decayed = set()
    for opt in agent.optimizers().values():
        for group in opt.param_groups:
            if group["weight_decay"]:
                assert group["weight_decay"] == pytest.approx(0.1)
                assert isinstance(opt, torch.optim.AdamW)
                decayed |= {id(p) for p in group["params"]}
    expected = {id(p) for m in (agent.encoder, agent.decoder) for p in m.parameters()}
    assert decayed == expected


def test_optimisers_match_the_spec(agent):
    opts = agent.optimizers()
    assert opts["alpha"].param_groups[0]["lr"] == pytest.approx(1e-4)
    assert opts["alpha"].param_groups[0]["betas"] == (0.5, 0.999)
    assert opts["latent"].param_groups[0]["lr"] == pytest.approx(1e-3)
    assert agent.alpha.item() == pytest.approx(0.1)
    assert agent.target_entropy == -2.0


def test_soft_td_target_hand_worked_with_time_limit_bootstrap():
    r = torch.tensor([[1.0], [1.0]])
    not_done = torch.tensor([[1.0], [0.0]])  # time-limit end bootstraps; termination does not
    q1, q2 = torch.tensor([[10.0], [10.0]]), torch.tensor([[12.0], [12.0]])
    y = soft_td_target(r, not_done, 0.99, q1, q2, torch.tensor(0.1), torch.tensor([[-2.0]] * 2))
    # min Q = 10; soft V = 10 - 0.1 * (-2) = 10.2; y = 1 + 0.99 * 10.2
    assert y[0].item() == pytest.approx(11.098)
    assert y[1].item() == pytest.approx(1.0)


def test_target_networks_move_with_their_taus():
    torch.manual_seed(0)
    a = make("alda", OBS, 2, {"critic_tau": 0.25, "encoder_tau": 0.5})
    with torch.no_grad():
        for m in (a.critic, a.encoder):
            for p in m.parameters():
                p.add_(1.0)  # online nets now differ from their targets by exactly 1
    old_critic_t = [p.clone() for p in a.critic_target.parameters()]
    old_enc_t = [p.clone() for p in a.encoder_target.parameters()]
    a.update_targets()
    for p, old in zip(a.critic_target.parameters(), old_critic_t):
        assert torch.allclose(p, old + 0.25, atol=1e-6)
    for p, old in zip(a.encoder_target.parameters(), old_enc_t):
        assert torch.allclose(p, old + 0.5, atol=1e-6)


def test_soft_update_formula():
    net, target = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
    expected = [0.3 * p + 0.7 * t for p, t in zip(net.parameters(), target.parameters())]
    soft_update(net, target, 0.3)
    for p, e in zip(target.parameters(), expected):
        assert torch.allclose(p, e)


def test_update_schedule_actor_and_targets_every_second_step():
    torch.manual_seed(0)
    a = make("alda", OBS, 2)
    actor_before = [p.clone() for p in a.actor.parameters()]
    target_before = [p.clone() for p in a.critic_target.parameters()]
    m = a.update_batch(random_batch(), step=1)  # odd step: critic and ALDA only
    assert "actor_loss" not in m
    assert all(torch.equal(p, q) for p, q in zip(a.actor.parameters(), actor_before))
    assert all(torch.equal(p, q) for p, q in zip(a.critic_target.parameters(), target_before))
    m = a.update_batch(random_batch(), step=2)
    assert "actor_loss" in m
    assert not all(torch.equal(p, q) for p, q in zip(a.actor.parameters(), actor_before))


@pytest.mark.slow
def test_one_encoder_pass_equals_separate_passes():
    """The fast path gives every loss and every parameter's update of the straightforward
    computation (each loss encoding its own full stacks)."""
    from alda.agents.sac_alda import SeparatePassesALDA

    torch.manual_seed(0)
    fast = make("alda", OBS, 2)
    slow = SeparatePassesALDA(OBS, 2, ALDAConfig())
    slow.load_state_dict(fast.state_dict())
    batch = random_batch(b=6)
    # Gradients at the same parameters: critic (with the TD target) and ALDA losses.
    for agent in (fast, slow):
        agent.zero_grad(set_to_none=True)
    grads = []
    for agent in (fast, slow):
        torch.manual_seed(1)
        encoded = agent.encode(batch)
        c_loss, _ = agent.critic_loss(batch, encoded)
        a_loss, _ = agent.representation.autoencoder_loss(batch, encoded.z_new)
        (c_loss + a_loss).backward()
        grads.append({n: p.grad.clone() for n, p in agent.named_parameters()
                      if p.grad is not None})
    assert grads[0].keys() == grads[1].keys()
    for n in grads[0]:
        torch.testing.assert_close(grads[0][n], grads[1][n], rtol=1e-4, atol=1e-6)
    # Whole updates (actor step included): same metrics, same parameters after.
    for step in range(2):
        torch.manual_seed(10 + step)
        m_fast = fast.update_batch(batch, step)
        torch.manual_seed(10 + step)
        m_slow = slow.update_batch(batch, step)
        assert m_fast.keys() == m_slow.keys()
        for k in m_fast:
            assert m_fast[k] == pytest.approx(m_slow[k], rel=1e-4, abs=1e-6), k
    # Adam's first steps move every weight by about lr = 1e-3 whatever the gradient's size,
    # so float noise on near-zero gradients shows up at ~1e-4; a wrong update would differ
    # by ~1e-3 across whole tensors.
    for (n, p), q in zip(fast.named_parameters(), slow.parameters()):
        torch.testing.assert_close(p, q, rtol=0, atol=2e-4, msg=n)


def test_act_returns_actions_in_range(agent):
    obs = np.random.default_rng(0).integers(0, 256, OBS, dtype=np.uint8)
    a = agent.act(obs, sample=False)
    assert a.shape == (2,) and np.all(np.abs(a) <= 1)
    assert np.array_equal(a, agent.act(obs, sample=False))  # the mean action is deterministic
    batch = agent.act(np.stack([obs, obs]), sample=True)
    assert batch.shape == (2, 2)


def test_config_defaults_match_spec():
    c = ALDAConfig()
    assert (c.beta, c.num_latents, c.values_per_latent) == (100.0, 12, 12)
    assert (c.critic_tau, c.encoder_tau, c.actor_update_freq, c.target_update_freq) == (
        0.01, 0.05, 2, 2)
    assert (c.commitment_weight, c.quantization_weight, c.encoder_weight_decay) == (
        0.01, 0.0, 0.1)


def paired_agents(speed: dict) -> tuple:
    """A default (fp32, eager) agent and one with the `speed` section, holding the same
    weights."""
    torch.manual_seed(0)
    ref = make("alda", OBS, 2)
    fast = make("alda", OBS, 2, speed=speed)
    fast.load_state_dict(ref.state_dict())
    return ref, fast


def paired_updates(ref, fast, batch: Batch, step: int) -> tuple[dict, dict]:
    """One update of each agent on the same batch with the same sampling noise."""
    torch.manual_seed(3 + step)
    m_ref = ref.update_batch(copy.deepcopy(batch), step)
    torch.manual_seed(3 + step)
    return m_ref, fast.update_batch(copy.deepcopy(batch), step)


def test_bf16_autocast_matches_fp32_losses():
    fp32, bf16 = paired_agents({"precision": "bf16"})
    m32, m16 = paired_updates(fp32, bf16, random_batch(b=8), 0)
    # bfloat16 keeps ~3 significant digits: the losses agree to a few percent.
    for k in ("critic_loss", "bce", "actor_loss"):
        assert m16[k] == pytest.approx(m32[k], rel=0.05, abs=0.02), k


@pytest.mark.slow
def test_bf16_compiled_matches_fp32_losses():
    # The fastest setting on CPU (docs/benchmarks.md): compiled bf16 stacks, in which the
    # custom bf16 GroupNorm runs inside the compiled graphs.
    fp32, fast = paired_agents({"precision": "bf16", "compile": "default"})
    m32, m16 = paired_updates(fp32, fast, random_batch(b=8), 0)
    for k in ("critic_loss", "bce", "actor_loss"):
        assert m16[k] == pytest.approx(m32[k], rel=0.05, abs=0.02), k
    assert len(fast.fast._compiled) == 3


@pytest.mark.slow
def test_channels_last_layers_match_fp32_and_run_in_channels_last():
    from alda.agents.sac_alda import CONV_LAYER_NAMES

    ref, mixed = paired_agents({"channels_last_layers": list(CONV_LAYER_NAMES)})
    assert list(mixed.conv_layers()) == list(CONV_LAYER_NAMES)
    seen = []  # (layer input channels-last?, output back in NCHW?) of every conv call
    for m in [*mixed.conv_layers().values(), mixed.encoder_target.convs[0]]:
        m.register_forward_hook(lambda mod, args, out: seen.append(
            (args[0].is_contiguous(memory_format=torch.channels_last), out.is_contiguous())))
    batch = random_batch(b=8)
    for step in range(2):
        m_ref, m_mixed = paired_updates(ref, mixed, batch, step)
        for k in m_ref:  # only the memory layout differs
            assert m_mixed[k] == pytest.approx(m_ref[k], rel=1e-4, abs=1e-5), (step, k)
    # Hooks registered later run after the layer's own: the input was NHWC, and the
    # output handed on is NCHW again (the target encoder's copy included).
    assert seen and all(cl for cl, _ in seen) and all(nchw for _, nchw in seen)
    assert mixed.decoder.deconvs[12].weight.is_contiguous(memory_format=torch.channels_last)
    assert ref.state_dict().keys() == mixed.state_dict().keys()


def test_unknown_channels_last_layer_is_one_clear_error():
    from alda.errors import AldaError

    with pytest.raises(AldaError, match="no conv layer 'encoder.conv.0'; its layers: "
                                        "encoder.convs.0"):
        make("alda", OBS, 2, speed={"channels_last_layers": ["encoder.conv.0"]})


@pytest.mark.slow
def test_torch_compile_matches_eager_and_keeps_the_state_dict():
    ref, fast = paired_agents({"compile": "default"})
    batch = random_batch(b=4)
    for step in range(2):  # a step with the actor update and one without
        m_ref, m_fast = paired_updates(ref, fast, batch, step)
        # Compiled kernels fuse and reorder float sums: equal up to float rounding.
        for k in m_ref:
            assert m_fast[k] == pytest.approx(m_ref[k], rel=1e-3, abs=1e-4), (step, k)
    # The compiled views were used (online encoder, target encoder, decoder) and stay out of
    # the module tree: checkpoints of compiled and eager agents are interchangeable.
    assert len(fast.fast._compiled) == 3
    assert fast.state_dict().keys() == ref.state_dict().keys()
    ref.load_state_dict(fast.state_dict())  # strict: same names, same shapes
