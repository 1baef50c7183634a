"""Zero-shot evaluation, in one place: episodes with the mean action on each suite, the
random-policy and untrained-agent baselines, and the summary table of a run.

One seed protocol everywhere (training, `alda eval`, workers): a run with seed S
evaluates on environments built with seed `eval_seed(S)`, and evaluation episode i starts
from reset(seed=eval_seed(S) + i). An evaluation at step N reads the weights that the
checkpoint of step N holds, so `alda eval CHECKPOINT --suite X` reproduces the run's own
eval.csv row for that step and suite.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from alda.agents import ensure_registered, make, worker_imports
from alda.agents.base import Agent, reset_episode
from alda.config import EnvConfig
from alda.envs import make_env
from alda.errors import AldaError
from alda.run.logs import CSVLog

# Evaluation episodes use seeds far from the training episodes' seeds.
EVAL_SEED_OFFSET = 1_000_000


def eval_seed(run_seed: int) -> int:
    """The seed of a run's evaluation environments and first evaluation episode."""
    return run_seed + EVAL_SEED_OFFSET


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
    return make_env(env_cfg.task, suite=suite, seed=seed, image_size=env_cfg.image_size,
                    frame_stack=env_cfg.frame_stack, action_repeat=env_cfg.action_repeat,
                    colors=env_cfg.colors, videos=env_cfg.videos, intensity=env_cfg.intensity,
                    observation=env_cfg.observation)


class ScriptedPolicy:
    """A reference policy that learns nothing and ignores the pixels: the part of the Agent
    interface that `run_episodes` uses, less `act`, which each one gives."""

    training = False

    def act(self, obs: np.ndarray, sample: bool) -> np.ndarray:
        raise NotImplementedError

    def train(self, mode: bool = True) -> ScriptedPolicy:
        return self

    def reset(self) -> None:
        pass


class RandomPolicy(ScriptedPolicy):
    """Uniform random actions in [-1, 1], the baseline every learning curve is read
    against."""

    def __init__(self, action_shape: tuple[int, ...], seed: int):
        self.action_shape, self.rng = action_shape, np.random.default_rng(seed)

    def act(self, obs: np.ndarray, sample: bool) -> np.ndarray:
        return self.rng.uniform(-1, 1, self.action_shape).astype(np.float32)


class ConstantPolicy(ScriptedPolicy):
    """The same action at every step. On cartpole-balance no force at all scores far above
    the random policy (scripts/constant_action_baseline.py)."""

    def __init__(self, action: np.ndarray):
        self.action = np.asarray(action, dtype=np.float32)

    def act(self, obs: np.ndarray, sample: bool) -> np.ndarray:
        return self.action.copy()


def run_episodes(agent: Agent | ScriptedPolicy, env: Any, episodes: int, seed: int,
                 sample: bool = False, video_path: str | Path | None = None,
                 first: int = 0) -> list[float]:
    """Returns of episodes first .. first + episodes - 1; episode i starts from
    reset(seed=seed + i), so every evaluation sees the same episodes however they are split
    across workers. The first of them is saved as mp4 if asked."""
    returns = []
    was_training = agent.training
    agent.train(False)
    try:
        for i in range(first, first + episodes):
            obs, _ = env.reset(seed=seed + i)
            reset_episode(agent)
            frames = [obs[-3:]] if (video_path and i == first) else None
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
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with av.open(str(path), "w") as container:
            h, w = frames[0].shape[1:]
            stream = container.add_stream("libx264", rate=fps)
            stream.width, stream.height, stream.pix_fmt = w * scale, h * scale, "yuv420p"
            for f in frames:
                img = np.ascontiguousarray(f.transpose(1, 2, 0).repeat(scale, 0)
                                           .repeat(scale, 1))
                for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
    except (OSError, ValueError, av.error.FFmpegError) as exc:
        why = getattr(exc, "strerror", None) or (str(exc).splitlines() or
                                                 [type(exc).__name__])[0]
        raise AldaError(f"cannot write the video {path}: {why} (give a writable .mp4 "
                        "path)") from None


def evaluate_suite(agent: Agent, env_cfg: EnvConfig, suite: str, seed: int, episodes: int,
                   video_path: str | Path | None = None) -> list[float]:
    """The agent's mean action on one suite, as the evaluation of a run of seed `seed`
    plays it (its environment and episode seeds): what `alda eval` and the comparison's
    evaluation on the benchmark data give for a checkpoint."""
    evaluator = Evaluator(env_cfg, [suite], seed)
    try:
        return run_episodes(agent, evaluator.env(suite), episodes, eval_seed(seed),
                            video_path=video_path)
    finally:
        evaluator.close()


class Evaluator:
    """Keeps one environment per suite, built once, and evaluates the agent on each.

    With `workers` > 0 the episodes run in that many worker processes (spawned, one torch
    thread each, environments cached per worker), each with a copy of the agent's
    weights. Each suite's episodes are split into `workers` contiguous chunks, so the
    load balances even when there are fewer suites than workers; episode i always starts
    from the same reset seed, so the returns are identical to in-process evaluation.
    """

    def __init__(self, env_cfg: EnvConfig, suites: list[str], seed: int, workers: int = 0):
        self.env_cfg, self.suites, self.seed = env_cfg, list(suites), seed
        self.workers = workers
        self.envs: dict[str, Any] = {}
        self.pool: ProcessPoolExecutor | None = None

    def env(self, suite: str):
        if suite not in self.envs:
            self.envs[suite] = make_suite_env(self.env_cfg, suite, eval_seed(self.seed))
        return self.envs[suite]

    def random_baseline(self, episodes: int) -> list[SuiteResult]:
        """Uniform random actions. The policy does not look at the pixels: with the same
        episode seeds its returns are the same on every suite, so it is run once, on the
        first suite."""
        first = self.suites[0]
        env = self.env(first)
        policy = RandomPolicy(env.action_space.shape, seed=self.seed + 7)
        return [SuiteResult(first, run_episodes(policy, env, episodes, eval_seed(self.seed)))]

    def evaluate(self, agent: Agent, episodes: int, video_dir: Path | None = None,
                 tag: str = "", suites: list[str] | None = None) -> list[SuiteResult]:
        """The agent's mean action on each of `suites` (default: all of this evaluator's)."""
        suites = self.suites if suites is None else suites
        if self.workers > 0:
            return self._evaluate_in_workers(agent, episodes, video_dir, tag, suites)
        results = []
        for suite in suites:
            video = video_dir / f"{tag}{suite}.mp4" if video_dir else None
            returns = run_episodes(agent, self.env(suite), episodes, eval_seed(self.seed),
                                   video_path=video)
            results.append(SuiteResult(suite, returns))
        return results

    def _evaluate_in_workers(self, agent: Agent, episodes: int, video_dir: Path | None,
                             tag: str, suites: list[str]) -> list[SuiteResult]:
        if self.pool is None:
            self.pool = ProcessPoolExecutor(self.workers,
                                            mp_context=multiprocessing.get_context("spawn"))
        weights = {k: v.detach().cpu() for k, v in agent.state_dict().items()}
        # The worker imports what this process imported at the user's request (--import)
        # and the agent class's own module, never a module read from a checkpoint.
        spec = (type(agent).name, worker_imports(type(agent)), agent.obs_shape, agent.action_dim,
                dataclasses.asdict(agent.config), dataclasses.asdict(agent.speed), weights)
        env_cfg = dataclasses.asdict(self.env_cfg)
        chunks = episode_chunks(episodes, self.workers)
        futures = {suite: [self.pool.submit(
            _worker_episodes, spec, env_cfg, suite, n, self.seed, start,
            str(video_dir / f"{tag}{suite}.mp4") if (video_dir and start == 0) else None)
            for start, n in chunks] for suite in suites}
        return [SuiteResult(s, [r for f in fs for r in f.result()]) for s, fs in futures.items()]

    def close(self) -> None:
        for env in self.envs.values():
            env.close()
        self.envs.clear()
        if self.pool is not None:
            self.pool.shutdown()
            self.pool = None


_WORKER_ENVS: dict[str, Any] = {}


def episode_chunks(episodes: int, parts: int) -> list[tuple[int, int]]:
    """Split episodes 0..episodes-1 into at most `parts` contiguous (start, count) chunks."""
    parts = max(1, min(parts, episodes))
    sizes = [episodes // parts + (i < episodes % parts) for i in range(parts)]
    starts = [sum(sizes[:i]) for i in range(parts)]
    return list(zip(starts, sizes))


def _worker_episodes(spec: tuple, env_cfg: dict[str, Any], suite: str, episodes: int,
                     seed: int, first: int, video_path: str | None) -> list[float]:
    """Runs in a worker process: rebuild the agent from its weights and run episodes
    first .. first + episodes - 1 of one suite."""
    import torch

    torch.set_num_threads(1)
    name, modules, obs_shape, action_dim, agent_cfg, speed, weights = spec
    ensure_registered(name, modules)
    agent = make(name, obs_shape, action_dim, agent_cfg, speed)
    agent.load_state_dict(weights)
    cfg = EnvConfig(**env_cfg)
    key = f"{suite}:{sorted(env_cfg.items())}"
    if key not in _WORKER_ENVS:
        _WORKER_ENVS[key] = make_suite_env(cfg, suite, eval_seed(seed))
    return run_episodes(agent, _WORKER_ENVS[key], episodes, eval_seed(seed),
                        video_path=video_path, first=first)


# ------------------------------------------------------------------ a run's summary


def summarize(run_dir: Path) -> dict[str, Any]:
    """Per suite: the random policy's, the untrained agent's (step 0), the last and the
    best evaluation return, from the run's eval.csv."""
    rows = CSVLog(Path(run_dir) / "eval.csv").rows
    suites: dict[str, dict[str, Any]] = {}
    for r in rows:
        s = suites.setdefault(r["suite"], {})
        mean, step = float(r["return_mean"]), int(float(r["step"]))
        if r["policy"] == "random":
            s["random"] = mean
        elif step == 0:
            s["untrained"] = mean
        if r["policy"] == "agent":
            s["final"], s["final_step"] = mean, step
            s["best"] = max(s.get("best", -math.inf), mean)
    # The random policy is blind to the suite (evaluated once): its return holds for all.
    blind = next((s["random"] for s in suites.values() if "random" in s), None)
    if blind is not None:
        for s in suites.values():
            s.setdefault("random", blind)
    return {"suites": suites}


def summary_table(summary: dict[str, Any]) -> str:
    lines = ["| suite | random policy | untrained agent | final | best |",
             "|---|---|---|---|---|"]

    def f(v: Any) -> str:
        return f"{v:.1f}" if isinstance(v, float) else "-"

    for suite, s in summary["suites"].items():
        lines.append(f"| {suite} | {f(s.get('random'))} | {f(s.get('untrained'))} | "
                     f"{f(s.get('final'))} | {f(s.get('best'))} |")
    return "\n".join(lines)
