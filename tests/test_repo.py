"""RePo: the KL constraint's dual update and the lambda-returns on hand-worked examples,
KL balancing and imagination with autograd, the sequence filter's resets, and a run
stopped mid-episode resuming exactly (the filter's belief included)."""

import math

import numpy as np
import pytest
import torch
from test_train import TINY, rows, same_agent, stop_after_update
from torch.distributions import Normal, kl_divergence

from alda.agents import make
from alda.agents.repo import RePoConfig, balanced_kl, dual_losses, lambda_return
from alda.errors import AldaError
from alda.replay import ReplayBuffer
from alda.run.loop import Trainer, make_config

SMALL = RePoConfig(belief_size=16, state_size=4, hidden_size=16, batch_size=3,
                   sequence_length=6, horizon=4, train_every=10, train_steps=2)


def test_dual_update_on_a_hand_worked_example():
    # KL 5 against a target of 3, beta = 2: the model's loss is beta (KL - 3) = 4 with
    # beta held fixed; the multiplier's gradient is -(KL - 3) = -2, so one SGD step of
    # 0.1 raises log beta by 0.2 (beta grows while the KL is above the target).
    kl = torch.tensor(5.0, requires_grad=True)
    log_beta = torch.tensor(math.log(2.0), requires_grad=True)
    model_loss, beta_loss = dual_losses(kl, log_beta, 3.0)
    assert model_loss.item() == pytest.approx(4.0)
    (d_kl,) = torch.autograd.grad(model_loss, kl, retain_graph=True)
    assert d_kl.item() == pytest.approx(2.0)
    assert torch.autograd.grad(model_loss, log_beta, allow_unused=True)[0] is None
    (d_beta,) = torch.autograd.grad(beta_loss, log_beta)
    assert d_beta.item() == pytest.approx(-2.0)
    assert (log_beta - 0.1 * d_beta).exp().item() == pytest.approx(2.0 * math.exp(0.2))
    # Below the target the multiplier shrinks.
    (d_below,) = torch.autograd.grad(dual_losses(torch.tensor(1.0), log_beta, 3.0)[1], log_beta)
    assert d_below.item() == pytest.approx(2.0)


def test_lambda_return_on_a_hand_worked_example():
    # R_1 = 2 + 0.5 (0.5 * 30 + 0.5 * 30) = 17;  R_0 = 1 + 0.5 (0.5 * 20 + 0.5 * 17) = 10.25
    r = torch.tensor([[1.0], [2.0]])
    v = torch.tensor([[10.0], [20.0]])
    out = lambda_return(r, v, torch.tensor([30.0]), discount=0.5, lam=0.5)
    assert out.squeeze(-1).tolist() == pytest.approx([10.25, 17.0])
    # lam = 0: one-step targets r_t + discount V_{t+1}.
    one = lambda_return(r, v, torch.tensor([30.0]), discount=0.5, lam=0.0)
    assert one.squeeze(-1).tolist() == pytest.approx([1 + 0.5 * 20, 2 + 0.5 * 30])


def test_kl_balancing_keeps_the_value_and_splits_the_gradient():
    pm = torch.tensor([[0.3, -1.0]], requires_grad=True)
    qm = torch.tensor([[0.0, 0.5]], requires_grad=True)
    post, prior = Normal(pm, torch.tensor([[0.5, 1.0]])), Normal(qm, torch.tensor([[1.0, 2.0]]))
    full = kl_divergence(post, prior).sum(-1)
    balanced = balanced_kl(post, prior, alpha=0.8)
    assert balanced.item() == pytest.approx(full.item())
    g_post, g_prior = torch.autograd.grad(full.sum(), (pm, qm))
    b_post, b_prior = torch.autograd.grad(balanced.sum(), (pm, qm))
    assert torch.allclose(b_prior, 0.8 * g_prior) and torch.allclose(b_post, 0.2 * g_post)


def _filled(n: int = 40, episode: int = 10) -> ReplayBuffer:
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(100, (3, 64, 64), 1, 3, seed=0)
    for i in range(n):
        if i % episode == 0:
            buf.add_first(rng.integers(0, 256, (9, 64, 64), dtype=np.uint8))
        buf.add(rng.uniform(-1, 1, 1), 1.0, rng.integers(0, 256, (9, 64, 64), dtype=np.uint8),
                False)
    return buf


def test_imagination_has_the_horizon_and_trains_only_the_actor():
    torch.manual_seed(0)
    agent = make("repo", (9, 64, 64), 1, SMALL)
    b, s = torch.randn(5, 16), torch.randn(5, 4)
    feats, log_probs, _ = agent.imagine(b, s)
    assert feats.shape == (4, 5, 20) and log_probs.shape == (3, 5)
    assert torch.equal(feats[0], torch.cat([b, s], -1))  # the start state comes first
    actor_loss, value_loss, _ = agent.actor_value_losses(
        {"belief": b[None], "state": s[None]})
    agent.zero_grad(set_to_none=True)
    actor_loss.backward()
    assert all(p.grad is None for m in (agent.encoder, agent.rssm, agent.reward_model,
                                        agent.value) for p in m.parameters())
    assert all(p.grad is not None for p in agent.actor.parameters())


def test_the_filter_restarts_at_every_reset_frame():
    torch.manual_seed(0)
    agent = make("repo", (9, 64, 64), 1, SMALL)
    seq = _filled().sample_sequences(8, 12)  # episodes of 11 frames: every stretch has one
    firsts = seq.is_first.nonzero().tolist()
    assert firsts
    filt = agent.observe(seq)
    zeros = agent.rssm.zeros(1, 1, agent.device)
    fresh = agent.rssm.next_belief(*zeros)[0]
    for i, t in firsts:  # the belief at a reset frame is a fresh filter's, whatever came before
        assert torch.allclose(filt["belief"][t, i], fresh, atol=1e-6)


def test_an_update_moves_the_multiplier_the_right_way():
    torch.manual_seed(0)
    agent = make("repo", (9, 64, 64), 1, SMALL)
    before = agent.log_beta.item()
    m = agent.update(_filled(), 0)
    assert {"reward_loss", "kl", "beta", "actor_loss", "value_loss"} <= set(m)
    assert (agent.log_beta.item() > before) == (m["kl"] > SMALL.target_kl)
    assert agent.update(_filled(), 3) == {}  # between bursts: nothing
    assert (agent.updates_at(0), agent.updates_at(3)) == (SMALL.train_steps, 0)


REPO_RUN = TINY + ["agent_name=repo", "env.image_size=64", "agent.belief_size=16",
                   "agent.state_size=4", "agent.hidden_size=16", "agent.batch_size=3",
                   "agent.sequence_length=8", "agent.horizon=4", "agent.train_every=10",
                   "agent.train_steps=1", "train.steps=100", "train.checkpoint_every=40",
                   "train.eval_every=50", "train.deterministic=true", "train.log_every=10"]
REPO_RUN = [o for o in REPO_RUN if not o.startswith(("agent.hidden_dim", "agent.embedding"))]
WALL = {"steps_per_s", "updates_per_s", "elapsed_s"}


def test_a_sequence_longer_than_an_episode_is_one_clear_error(tmp_path):
    with pytest.raises(AldaError, match="sequence_length=50 is longer than an episode"):
        Trainer(make_config("cpu", REPO_RUN + ["agent.sequence_length=50"]), tmp_path / "r",
                quiet=True)


def test_train_csv_counts_every_update_of_a_burst(tmp_path):
    # The seed phase ends at step 20 with no phase of RePo's own, so bursts of 2 updates
    # run at steps 20, 30 and 40 of a 50-step run: 6 model updates, not 3 calls. The rows
    # at steps 10..50 count the updates made before that step.
    run = REPO_RUN + ["agent.train_steps=2", "train.steps=50", "train.eval_episodes=0"]
    Trainer(make_config("cpu", run), tmp_path / "r", quiet=True).run()
    assert [int(float(r["updates"])) for r in rows(tmp_path / "r" / "train.csv")] == \
           [0, 0, 2, 4, 6]


@pytest.mark.slow
def test_a_run_stopped_mid_episode_resumes_with_its_filter_exactly(tmp_path):
    Trainer(make_config("cpu", REPO_RUN), tmp_path / "full", quiet=True).run()
    t = Trainer(make_config("cpu", REPO_RUN), tmp_path / "run", quiet=True)
    stop_after_update(t, 57)  # mid-episode, after an evaluation inside the episode
    assert t.run()["stopped"]
    saved = torch.load(sorted((tmp_path / "run" / "checkpoints").glob("*.pt"))[-1],
                       weights_only=True)
    assert set(saved["agent_episode"]) == {"belief", "state", "action"}
    Trainer(make_config("cpu", REPO_RUN), tmp_path / "run", resume=True, quiet=True).run()
    for name in ("train.csv", "eval.csv"):
        a, b = rows(tmp_path / "full" / name), rows(tmp_path / "run" / name)
        assert [{k: v for k, v in r.items() if k not in WALL} for r in a] == \
               [{k: v for k, v in r.items() if k not in WALL} for r in b], name
    assert "kl" in rows(tmp_path / "full" / "train.csv")[-1]
    same_agent(tmp_path / "full", tmp_path / "run")
