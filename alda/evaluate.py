"""Zero-shot evaluation: episodes with the mean action on each suite."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from alda.agents.base import Agent
from alda.config import EnvConfig

# Evaluation episodes use seeds far from the training episodes' seeds.
EVAL_SEED_OFFSET = 1_000_000


@dataclass
class SuiteResult:
    suite: str
    returns: list[float]

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns)) if self.returns else float("nan")

    @property
    def std(self) -> float:
        return float(np.std(self.returns)) if self.returns else float("nan")


def make_suite_env(env_cfg: EnvConfig, suite: str, seed: int):
    from alda.envs import make_env

    return make_env(env_cfg.task, suite=suite, seed=seed, image_size=env_cfg.image_size,
                    frame_stack=env_cfg.frame_stack, action_repeat=env_cfg.action_repeat,
                    colors=env_cfg.colors, videos=env_cfg.videos, intensity=env_cfg.intensity)


def run_episodes(agent: Agent, env: Any, episodes: int, seed: int, sample: bool = False,
                 video_path: str | Path | None = None) -> list[float]:
    """Returns of `episodes` episodes; episode i starts from reset(seed=seed + i), so every
    evaluation sees the same episodes. The first episode is saved as mp4 if asked."""
    returns = []
    was_training = agent.training
    agent.train(False)
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed + i)
            frames = [obs[-3:]] if (video_path and i == 0) else None
            total, done = 0.0, False
            while not done:
                action = agent.act(obs, sample=sample)
                obs, reward, terminated, truncated, _ = env.step(action)
                total += float(reward)
                done = terminated or truncated
                if frames is not None:
                    frames.append(obs[-3:])
            if frames is not None:
                write_video(video_path, frames)
            returns.append(total)
    finally:
        agent.train(was_training)
    return returns


def write_video(path: str | Path, frames: list[np.ndarray], fps: int = 30,
                scale: int = 4) -> None:
    """Write (3, H, W) uint8 frames to an mp4 (upscaled so it is watchable)."""
    import av

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as container:
        h, w = frames[0].shape[1:]
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = w * scale, h * scale, "yuv420p"
        for f in frames:
            img = np.ascontiguousarray(f.transpose(1, 2, 0).repeat(scale, 0).repeat(scale, 1))
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


class Evaluator:
    """Keeps one environment per suite, built once, and evaluates the agent on each."""

    def __init__(self, env_cfg: EnvConfig, suites: list[str], seed: int):
        self.env_cfg, self.suites, self.seed = env_cfg, list(suites), seed
        self.envs: dict[str, Any] = {}

    def env(self, suite: str):
        if suite not in self.envs:
            self.envs[suite] = make_suite_env(self.env_cfg, suite, self.seed + EVAL_SEED_OFFSET)
        return self.envs[suite]

    def evaluate(self, agent: Agent, episodes: int, video_dir: Path | None = None,
                 tag: str = "") -> list[SuiteResult]:
        results = []
        for suite in self.suites:
            video = video_dir / f"{tag}{suite}.mp4" if video_dir else None
            returns = run_episodes(agent, self.env(suite), episodes,
                                   self.seed + EVAL_SEED_OFFSET, video_path=video)
            results.append(SuiteResult(suite, returns))
        return results

    def close(self) -> None:
        for env in self.envs.values():
            env.close()
        self.envs.clear()
