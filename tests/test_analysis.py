"""`alda.analysis` on real renders: every picture and table is written and consistent."""

import numpy as np
import torch

from alda.agents import make
from alda.analysis import analyze, collect, critic_diagnostics, discounted_returns, state_probe
from alda.envs import make_env


def test_analysis_outputs(tmp_path):
    env = make_env("cartpole-balance", image_size=32, action_repeat=25)
    torch.manual_seed(0)
    agent = make("alda", env.observation_space.shape, 1,
                 {"hidden_dim": 32, "embedding_size": 32}).eval()
    data = collect(agent, env, frames=30)
    assert data["images"].shape == (30, 3, 32, 32)
    assert data["states"].shape[0] == 30 and data["codes"].shape == (30, 12)
    # The associated latents are codebook values picked by the codes (beta = 100).
    codebook = agent.latent.codebook.detach().numpy()
    picked = codebook[np.arange(12), data["codes"]]
    assert np.abs(picked - data["z_d"]).mean() < 0.05
    summary = analyze(agent, env, tmp_path, frames=30)
    assert data["z_d_stack"].shape == data["z_stack"].shape == (30, 3 * 12)
    # The stack's newest frame is the frame `z` encodes.
    # (equal up to float summation order: the two passes batch different frames)
    assert np.allclose(data["z_stack"][:, -12:], data["z"], atol=1e-4)
    for name in ("reconstructions.png", "traversals.png", "codebook_usage.png",
                 "codebook_usage.csv", "state_correlation.png", "state_correlation.csv",
                 "state_probe.csv", "q_values.png", "q_values.csv"):
        assert (tmp_path / name).is_file(), name
    usage = np.loadtxt(tmp_path / "codebook_usage.csv", delimiter=",", skiprows=1)[:, 1:]
    assert usage.shape == (12, 12) and np.allclose(usage.sum(1), 1.0, atol=1e-3)
    corr = np.loadtxt(tmp_path / "state_correlation.csv", delimiter=",")
    assert corr.shape == (12, data["states"].shape[1]) and np.all(np.abs(corr) <= 1 + 1e-6)
    assert summary["frames"] == 30 and summary["psnr_db"] > 0
    assert len(summary["state_probe_r2_associated_stack"]) == data["states"].shape[1]
    rows = np.genfromtxt(tmp_path / "q_values.csv", delimiter=",", names=True)
    assert len(rows) == 30 and len(summary["q_spread_over_actions"]) == 1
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
