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
