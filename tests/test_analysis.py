"""`alda.analysis` on real renders: every picture and table is written and consistent."""

import numpy as np
import torch

from alda.agents import make
from alda.analysis import analyze, collect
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
    for name in ("reconstructions.png", "traversals.png", "codebook_usage.png",
                 "codebook_usage.csv", "state_correlation.png", "state_correlation.csv"):
        assert (tmp_path / name).is_file(), name
    usage = np.loadtxt(tmp_path / "codebook_usage.csv", delimiter=",", skiprows=1)[:, 1:]
    assert usage.shape == (12, 12) and np.allclose(usage.sum(1), 1.0, atol=1e-3)
    corr = np.loadtxt(tmp_path / "state_correlation.csv", delimiter=",")
    assert corr.shape == (12, data["states"].shape[1]) and np.all(np.abs(corr) <= 1 + 1e-6)
    assert summary["frames"] == 30 and summary["psnr_db"] > 0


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
