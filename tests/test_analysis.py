"""`alda.analysis.analyze` on real renders: every picture and table is written and consistent."""

import csv

import numpy as np
import pytest
import torch

from alda.agents import make
from alda.analysis.analyze import (
    analyze,
    collect,
    critic_diagnostics,
    discounted_returns,
    error_shares,
    held_out_predictions,
    latents_of,
    replay,
    state_probe,
)
from alda.envs import make_env
from alda.errors import AldaError


def test_analysis_outputs(tmp_path):
    env = make_env("cartpole-balance", image_size=32, action_repeat=25)
    shifted = make_env("cartpole-balance", suite="color_hard", image_size=32,
                       action_repeat=25)
    torch.manual_seed(0)
    agent = make("alda", env.observation_space.shape, 1,
                 {"hidden_dim": 32, "embedding_size": 32}).eval()
    data = collect(agent, env, frames=30)
    assert data["images"].shape == (30, 3, 32, 32)
    assert data["states"].shape == (30, 5) and data["codes"].shape == (30, 12)
    assert data["state_names"] == ["slider position", "hinge_1 cos", "hinge_1 sin",
                                   "slider velocity", "hinge_1 velocity"]
    # The associated latents are codebook values picked by the codes (beta = 100).
    codebook = agent.latent.codebook.detach().numpy()
    picked = codebook[np.arange(12), data["codes"]]
    assert np.abs(picked - data["z_d"]).mean() < 0.05
    summary = analyze(agent, env, tmp_path, frames=60, shifted={"color_hard": shifted},
                      step=7)
    assert data["z_d_stack"].shape == data["z_stack"].shape == (30, 3 * 12)
    # The stack's newest frame is the frame `z` encodes.
    # (equal up to float summation order: the two passes batch different frames)
    assert np.allclose(data["z_stack"][:, -12:], data["z"], atol=1e-4)
    for name in ("reconstructions.png", "traversals.png", "codebook_usage.png",
                 "codebook_usage.csv", "state_correlation.png", "state_correlation.csv",
                 "state_probe.csv", "state_probe_episodes.csv", "q_values.png",
                 "q_values.csv", "disentanglement.csv",
                 "importance.csv", "importance.png", "association.csv", "association.png",
                 "latent_trajectories.png"):
        assert (tmp_path / name).is_file(), name
    assert summary["skipped"] == {}
    # The shifted suite replays the same physics: each colour_hard frame shows the state
    # of the training frame it pairs with.
    assert summary["replay_max_physics_difference"] == 0.0
    with open(tmp_path / "disentanglement.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["suite"], r["latents"]) for r in rows] == [
        ("train", "encoder_output"), ("train", "latent_model"),
        ("color_hard", "encoder_output"), ("color_hard", "latent_model")]
    for r in rows:
        for m in ("dci_disentanglement", "dci_completeness", "dci_informativeness", "sap"):
            assert 0.0 <= float(r[m]) <= 1.0, (r, m)
        assert -1.0 <= float(r["mig"]) <= 1.0  # chance-adjusted: below 0 is worse than chance
        # Every metric row says how many frames and episodes it was scored on.
        assert (r["frames"], r["episodes"]) == ("60", "2")
    # One factor per degree of freedom: the hinge's cos and sin are scored as its angle.
    assert summary["disentanglement_factors"] == ["slider position", "hinge_1 angle",
                                                  "slider velocity", "hinge_1 velocity"]
    with open(tmp_path / "association.csv") as f:
        assoc = {r["suite"]: r for r in csv.DictReader(f)}
    # The training suite agrees with itself; displacement is a distance (>= 0).
    assert float(assoc["train"]["same_entry_as_train"]) == 1.0
    assert 0.0 <= float(assoc["color_hard"]["same_entry_as_train"]) <= 1.0
    assert float(assoc["color_hard"]["mean_displacement"]) >= 0.0
    usage = np.loadtxt(tmp_path / "codebook_usage.csv", delimiter=",", skiprows=1)[:, 1:]
    assert usage.shape == (12, 12) and np.allclose(usage.sum(1), 1.0, atol=1e-3)
    corr = np.loadtxt(tmp_path / "state_correlation.csv", delimiter=",", skiprows=1)[:, 1:]
    assert corr.shape == (12, data["states"].shape[1]) and np.all(np.abs(corr) <= 1 + 1e-6)
    assert summary["frames"] == 60 and summary["psnr_db"] > 0
    assert len(summary["state_probe_r2_associated_stack"]) == data["states"].shape[1]
    # Each analysis episode's share of the probe's error, per feature kind: the shares of a
    # state variable sum to 1 over the episodes, and each row names its episode's return.
    with open(tmp_path / "state_probe_episodes.csv") as f:
        shares = list(csv.DictReader(f))
    assert [(r["features"], r["episode"]) for r in shares] == [
        ("z_d_stack", "0"), ("z_d_stack", "1"), ("z_stack", "0"), ("z_stack", "1")]
    assert [float(r["return"]) for r in shares[:2]] == summary["episode_returns"]
    assert sum(int(r["frames"]) for r in shares[:2]) == 60
    for kind in (shares[:2], shares[2:]):
        for name in ("slider position", "hinge_1 velocity"):
            total = sum(float(r[f"{name} error share"]) for r in kind)
            assert total == pytest.approx(1.0, abs=1e-3)
    rows = np.genfromtxt(tmp_path / "q_values.csv", delimiter=",", names=True)
    assert len(rows) == 60 and len(summary["q_spread_over_actions"]) == 1
    # Within an episode the returns obey G_t = r_t + discount * G_{t+1}.
    same = rows["episode"][1:] == rows["episode"][:-1]
    g = rows["reward"][:-1] + 0.99 * rows["discounted_return"][1:]
    assert np.allclose(g[same], rows["discounted_return"][:-1][same], atol=1e-3)


def test_discounted_returns_hand_worked():
    rewards = np.array([1.0, 1.0, 1.0, 2.0, 2.0])
    episodes = np.array([0, 0, 0, 1, 1])
    ends = np.array(["", "", "truncated", "", "terminated"])
    g = discounted_returns(rewards, episodes, ends, 0.5, tail_values=np.array([10.0, 99.0]))
    # Episode 0 ends by the time limit: its tail value 10 bootstraps (1 + 0.5 * 10 = 6);
    # episode 1 terminates: its tail value is ignored.
    assert np.allclose(g, [3.0, 4.0, 6.0, 3.0, 2.0])


def test_action_sweep_agrees_with_the_value_of_the_action_taken():
    env = make_env("cartpole-balance", image_size=32, action_repeat=50)
    torch.manual_seed(0)
    agent = make("alda", env.observation_space.shape, 1,
                 {"hidden_dim": 32, "embedding_size": 32}).eval()
    data = collect(agent, env, frames=25)
    assert data["tail_stacks"].shape == (2, 9, 32, 32)  # one finished episode, one partial
    data["actions"][:] = 0.5  # a value on the 21-point grid (index 15)
    out = critic_diagnostics(agent, data)
    assert out["grid"][15] == 0.5 and out["sweep"].shape == (1, 25, 21)
    assert np.allclose(out["sweep"][0, :, 15], out["q"], atol=1e-5)


def test_state_probe_reads_linear_state_and_not_noise():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 6))
    w = np.array([[1.0, 0.0], [0.5, 0.0], [0.0, 0.0], [0.0, 2.0], [0.0, 0.0], [0.0, 0.0]])
    states = np.concatenate([x @ w + 3.0, rng.normal(size=(400, 1))], axis=1)
    r2 = state_probe(x, states)
    # Columns 0 and 1 are exact linear functions of the features: R^2 = 1; the noise
    # column is unrelated: held-out R^2 near 0 (slightly negative is possible).
    assert r2[0] > 0.999 and r2[1] > 0.999
    assert -0.1 < r2[2] < 0.05
    # A velocity is a difference of positions in two frames: readable from the stack.
    pos = rng.normal(size=(400, 2))
    assert state_probe(pos, pos[:, 1:] - pos[:, :1])[0] > 0.999


def test_state_probe_holds_out_whole_episodes_hand_worked():
    # Features carry nothing (constant), so each held-out episode is predicted by the mean
    # of the other episodes' states. Episodes: [0, 0], [2, 2], [4, 4] -> predictions 3, 2,
    # 1; squared residuals 2*(9 + 0 + 9) = 36; variance about the mean 2: 2*(4 + 0 + 4) =
    # 16; R^2 = 1 - 36/16 = -1.25.
    x = np.zeros((6, 1))
    y = np.array([[0.0], [0.0], [2.0], [2.0], [4.0], [4.0]])
    groups = np.array([0, 0, 1, 1, 2, 2])
    assert state_probe(x, y, groups=groups)[0] == pytest.approx(-1.25)
    # Without groups: the first 80% (4 samples, mean 1) predicts the last 2 (both 4), whose
    # own variance is 0: R^2 is undefined there, NaN (it used to print 1 - 18/1e-12).
    assert np.isnan(state_probe(x, y)[0])


def test_error_shares_hand_worked():
    # The hand-worked probe above: episodes [0, 0], [2, 2], [4, 4] predicted 3, 2 and 1;
    # squared errors 2*9, 0 and 2*9 of 36: shares 0.5, 0 and 0.5.
    x = np.zeros((6, 1))
    y = np.array([[0.0], [0.0], [2.0], [2.0], [4.0], [4.0]])
    groups = np.array([0, 0, 1, 1, 2, 2])
    predicted, scored = held_out_predictions(x, y, groups=groups)
    assert scored.all() and np.allclose(predicted[:, 0], [3, 3, 2, 2, 1, 1])
    names, shares = error_shares(predicted, y, groups)
    assert names.tolist() == [0, 1, 2] and np.allclose(shares[:, 0], [0.5, 0.0, 0.5])
    # A time split predicts only its last fifth: the fitted samples carry no error.
    predicted, scored = held_out_predictions(x, y)
    assert scored.tolist() == [False] * 4 + [True] * 2 and np.isnan(predicted[:4]).all()
    assert np.allclose(error_shares(predicted, y, groups)[1][:, 0], [0.0, 0.0, 1.0])


def test_one_episode_outside_the_others_decides_the_probe_and_its_share_says_so():
    # The features read the state through a saturating function (an encoder), linear over
    # the narrow band four calm episodes visit; the fifth (a pole that fell) spreads far
    # outside it. Held out, it is an extrapolation from the band: most of the error and a
    # low R^2, although without it the same probe reads the state almost exactly.
    rng = np.random.default_rng(3)
    s = np.concatenate([0.1 * rng.normal(size=400), 1.5 * rng.normal(size=100)])[:, None]
    x = np.c_[np.tanh(2.0 * s), 0.01 * rng.normal(size=(500, 1))]
    groups = np.repeat(np.arange(5), 100)
    assert state_probe(x, s, groups=groups)[0] < 0.5
    assert state_probe(x[:400], s[:400], groups=groups[:400])[0] > 0.99
    predicted, _ = held_out_predictions(x, s, groups=groups)
    _, shares = error_shares(predicted, s, groups)
    assert shares[4, 0] > 0.9 and shares[:4, 0].max() < 0.05
    assert shares[:, 0].sum() == pytest.approx(1.0)


def test_state_probe_of_a_constant_state_is_undefined_not_one():
    x = np.random.default_rng(0).normal(size=(40, 2))
    y = np.c_[x[:, 0] * 2.0, np.full(40, 0.7)]  # a state that never moves
    r2 = state_probe(x, y, groups=np.arange(40) // 10)
    assert r2[0] > 0.99 and np.isnan(r2[1])


def test_state_probe_by_episode_is_not_decided_by_the_last_episode():
    # Five episodes whose state is linear in the features; the last episode's states lie
    # in a narrow band. Scored on the last fifth alone, small probe errors are large
    # against that band's own variance; scored over every episode they are not.
    rng = np.random.default_rng(1)
    x = rng.normal(size=(500, 4))
    y = x @ np.array([[1.0], [0.5], [0.0], [0.0]]) + 0.3 * rng.normal(size=(500, 1))
    x[400:] *= 0.05
    y[400:] = x[400:] @ np.array([[1.0], [0.5], [0.0], [0.0]]) + 0.3 * rng.normal(size=(100, 1))
    groups = np.repeat(np.arange(5), 100)
    assert state_probe(x, y)[0] < 0.0
    assert state_probe(x, y, groups=groups)[0] > 0.85


def test_state_probe_ignores_a_feature_constant_where_it_is_fitted():
    # Feature 1 barely moves (1e-6) in the fitted episodes and is 1 in the held-out one (a
    # codebook entry visited only there). Standardised by its tiny spread, the held-out
    # value would be ~1e6 spreads away and any chance weight would blow up the
    # prediction; left out, the probe reads the state from feature 0 (R^2 = 4 / 4.01).
    rng = np.random.default_rng(2)
    x = np.stack([rng.normal(size=300), 1e-6 * rng.normal(size=300)], axis=1)
    y = 2.0 * x[:, :1] - 1.0 + 0.1 * rng.normal(size=(300, 1))
    x[200:, 1] = 1.0
    groups = np.repeat([0, 1, 2], 100)
    assert state_probe(x, y, groups=groups)[0] > 0.99


def test_evaluation_video_is_a_decodable_mp4(tmp_path):
    import av

    from alda.evaluate import write_video

    frames = [np.full((3, 16, 16), 20 * i, dtype=np.uint8) for i in range(6)]
    write_video(tmp_path / "ep.mp4", frames, scale=4)
    with av.open(str(tmp_path / "ep.mp4")) as c:
        decoded = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(decoded) == 6 and decoded[0].shape == (64, 64, 3)
    # Brightness follows the frames (lossy codec: approximately).
    assert abs(float(decoded[5].mean()) - 100) < 8 and float(decoded[0].mean()) < 8


def test_replay_pairs_frames_with_the_same_state():
    """The same actions from the same seed in another suite give the same physics, so a
    replayed frame differs from its training frame only in what the camera sees."""
    env = make_env("cartpole-balance", image_size=32, action_repeat=50)
    torch.manual_seed(0)
    agent = make("alda", env.observation_space.shape, 1,
                 {"hidden_dim": 32, "embedding_size": 32}).eval()
    data = collect(agent, env, frames=25, seed=3)  # 20-step episodes: crosses a reset
    assert data["episodes"].max() == 1
    same, gap = replay(make_env("cartpole-balance", image_size=32, action_repeat=50),
                       data, seed=3)
    assert gap == 0.0 and np.array_equal(same, data["stacks"])
    other, gap = replay(make_env("cartpole-balance", suite="color_hard", image_size=32,
                                 action_repeat=50), data, seed=3)
    assert gap == 0.0 and other.shape == data["stacks"].shape
    assert not np.array_equal(other, data["stacks"])
    # A different seed starts elsewhere: the check sees it.
    assert replay(make_env("cartpole-balance", image_size=32, action_repeat=50), data,
                  seed=4)[1] > 0
    assert latents_of(agent, other)["z"].shape == (25, 12)


def test_agent_without_encoder_is_one_clear_error(tmp_path):
    from alda.agents.base import Agent

    class NoEncoder(Agent):  # declares none of the optional parts analyze reads
        name = "toy"
        config_class = dict

        def act(self, obs, sample):
            return np.zeros(1, np.float32)

        def update(self, replay, step):
            return {}

        def optimizers(self):
            return {}

    env = make_env("cartpole-balance", image_size=32, action_repeat=50)
    with pytest.raises(AldaError, match="toy has no per-frame latent.*agents with one: .*alda"):
        analyze(NoEncoder((9, 32, 32), 1, None), env, tmp_path, frames=5)
