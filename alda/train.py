"""The training loop shared by every agent (SPEC.md section 2).

Random actions for `seed_steps`, then `seed_updates` updates at once, then one update per
agent step; evaluation every `eval_every` steps on each suite with the mean action;
metrics to CSV and TensorBoard; checkpoints at episode ends; a progress line; a summary
at the end. Every episode starts from reset(seed=f(run seed, episode index)), so a
resumed run replays exactly the episodes the uninterrupted run would have seen.
"""

from __future__ import annotations

import json
import math
import platform
import shutil
import signal
import socket
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from alda import __version__
from alda.agents import agent_class
from alda.checkpoint import CheckpointDir
from alda.config import Config, build_dataclass, to_dict, validate
from alda.envs.bench import cpu_model
from alda.errors import AldaError
from alda.evaluate import (
    EVAL_SEED_OFFSET,
    Evaluator,
    RandomPolicy,
    SuiteResult,
    make_suite_env,
    run_episodes,
)
from alda.logger import CSVLog, Progress, TensorBoard, format_duration
from alda.plots import plot_curves
from alda.replay import ReplayBuffer
from alda.runtime import allocator_state


class DivergenceError(AldaError):
    """A loss, Q-value or parameter became non-finite."""


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise AldaError(f"train.device={name} but CUDA is not available; use auto or cpu")
    return torch.device(name)


def episode_seed(seed: int, episode: int) -> int:
    return seed * 100_003 + episode


def versions() -> dict[str, str]:
    out = {"alda": __version__, "python": platform.python_version(), "torch": torch.__version__,
           "numpy": np.__version__}
    from importlib import metadata

    for dist in ("mujoco", "dm_control", "gymnasium", "av"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "missing"
    return out


def prepare_run_dir(run_dir: Path, force: bool) -> None:
    """Never overwrite a run: an existing non-empty directory is an error, or with
    --force it is moved aside (renamed), not deleted."""
    if run_dir.exists() and any(run_dir.iterdir()):
        if not force:
            raise AldaError(f"run directory {run_dir} already exists; use --resume {run_dir} "
                            "to continue it, --force to move it aside, or another --out")
        aside = run_dir.with_name(f"{run_dir.name}.old-{time.strftime('%Y%m%d-%H%M%S')}")
        run_dir.rename(aside)
        print(f"alda: moved existing {run_dir} to {aside}")
    run_dir.mkdir(parents=True, exist_ok=True)


class Trainer:
    def __init__(self, cfg: Config, run_dir: str | Path, resume: bool = False,
                 force: bool = False, quiet: bool = False):
        self.cfg, self.run_dir, self.quiet = cfg, Path(run_dir), quiet
        t = cfg.train
        if resume:
            if not (self.run_dir / "config.yaml").is_file():
                raise AldaError(f"cannot resume: {self.run_dir} is not a run directory "
                                "(no config.yaml)")
        else:
            prepare_run_dir(self.run_dir, force)
        self.device = resolve_device(t.device)
        if t.threads:
            torch.set_num_threads(t.threads)
        if t.deterministic:
            torch.use_deterministic_algorithms(True)
            if self.device.type == "cuda":
                torch.backends.cudnn.benchmark = False
        torch.manual_seed(t.seed)
        self.rng = np.random.default_rng(t.seed)  # random seed-phase actions

        self.env = make_suite_env(cfg.env, "train", t.seed)
        obs_shape = self.env.observation_space.shape
        self.action_dim = int(self.env.action_space.shape[0])
        cls = agent_class(cfg.agent_name)
        self.agent = cls(obs_shape, self.action_dim,
                         build_dataclass(cls.config_class, cfg.agent, prefix="agent"))
        self.agent.to(self.device)
        capacity = min(t.buffer_capacity, t.steps + t.steps // 10 + 10)
        self.replay = ReplayBuffer(capacity, (3, *obs_shape[1:]), self.action_dim,
                                   cfg.env.frame_stack, seed=t.seed)
        self.checkpoints = CheckpointDir(self.run_dir / "checkpoints", t.keep_checkpoints)
        self.evaluator = Evaluator(cfg.env, t.eval_suites, t.seed, t.eval_workers)
        self.step, self.episode, self.updates = 0, 0, 0
        self.next_eval = 0
        self.elapsed_before = 0.0
        self.time_limit_reached = False
        # Metrics of the current logging window (saved with checkpoints so a resumed run
        # logs the same averages as an uninterrupted one).
        self.window: dict[str, list[float]] = {}
        self.returns: list[float] = []
        self._stop_signal: int | None = None
        if resume:
            self._resume()
        else:
            self._check_disk()
            self._write_metadata()
        self.train_log = CSVLog(self.run_dir / "train.csv")
        self.eval_log = CSVLog(self.run_dir / "eval.csv")
        if resume:  # rows after the checkpoint are redone by this run
            self.train_log.truncate_after(self.step)
            self.eval_log.truncate_after(self.step - 1)
        self.tb = TensorBoard(self.run_dir / "tb")

    # ------------------------------------------------------------- bookkeeping
    def _write_metadata(self) -> None:
        (self.run_dir / "config.yaml").write_text(yaml.safe_dump(to_dict(self.cfg),
                                                                 sort_keys=False))
        meta = {"command": " ".join(sys.argv), "seed": self.cfg.train.seed,
                "versions": versions(), "host": socket.gethostname(), "cpu": cpu_model(),
                "cores": torch.get_num_threads(), "device": str(self.device),
                "cuda": torch.cuda.get_device_name() if self.device.type == "cuda" else None,
                "allocator": allocator_state(),  # speed only: results are the same
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        (self.run_dir / "meta.json").write_text(json.dumps(meta, indent=2))

    def _check_disk(self) -> None:
        t = self.cfg.train
        replay_bytes = self.replay.planned_bytes()
        model_bytes = sum(p.numel() * 4 for p in self.agent.parameters()) * 3  # + Adam moments
        copies = t.keep_checkpoints + 1  # a new one is written before old ones go
        need = copies * (model_bytes + (replay_bytes if t.save_buffer else 0))
        free = shutil.disk_usage(self.run_dir).free
        if need > free:
            raise AldaError(
                f"not enough disk for this run in {self.run_dir}: planned {need / 1e9:.2f} GB "
                f"({copies} checkpoints x (model {model_bytes / 1e9:.2f} GB + replay "
                f"{replay_bytes / 1e9:.2f} GB)), free {free / 1e9:.2f} GB; lower "
                "train.buffer_capacity or keep_checkpoints, or set train.save_buffer=false")

    def _state(self) -> dict[str, Any]:
        return {"agent_name": self.cfg.agent_name, "config": to_dict(self.cfg),
                "obs_shape": list(self.env.observation_space.shape),
                "action_dim": self.action_dim, "agent": self.agent.train_state(),
                "step": self.step, "episode": self.episode, "updates": self.updates,
                "next_eval": self.next_eval, "window": self.window,
                "returns": self.returns,
                "elapsed": self._elapsed(),
                "torch_rng": torch.get_rng_state(),
                "action_rng": json.dumps(self.rng.bit_generator.state)}

    def save_checkpoint(self) -> Path:
        path = self.checkpoints.dir / f"step_{self.step:09d}.pt"
        if self.cfg.train.save_buffer:
            # Buffer first: a checkpoint file only exists once its buffer is complete.
            tmp = path.with_suffix(".buffer.tmp")
            shutil.rmtree(tmp, ignore_errors=True)
            self.replay.save(tmp)
            shutil.rmtree(path.with_suffix(".buffer"), ignore_errors=True)
            tmp.rename(path.with_suffix(".buffer"))
        self._check_finite_parameters()
        return self.checkpoints.save(self.step, self._state())

    def _resume(self) -> None:
        found = self.checkpoints.latest_good(self.device)
        if found is None:
            raise AldaError(f"cannot resume {self.run_dir}: no readable checkpoint in "
                            f"{self.checkpoints.dir}")
        path, state = found
        if state["agent_name"] != self.cfg.agent_name:
            raise AldaError(f"checkpoint {path} is for agent {state['agent_name']!r}, "
                            f"config says {self.cfg.agent_name!r}")
        self.agent.load_train_state(state["agent"])
        self.step, self.episode = state["step"], state["episode"]
        self.updates, self.next_eval = state["updates"], state["next_eval"]
        self.elapsed_before = state["elapsed"]
        self.window, self.returns = state["window"], state["returns"]
        torch.set_rng_state(state["torch_rng"])
        self.rng.bit_generator.state = json.loads(state["action_rng"])
        buffer_dir = path.with_suffix(".buffer")
        if buffer_dir.is_dir():
            self.replay.load(buffer_dir)
        elif self.step > self.cfg.train.seed_steps:
            print(f"alda: warning: {path} has no saved replay buffer; continuing with an empty "
                  "one (train.save_buffer was false), so this run is not an exact resume")
        if not self.quiet:
            print(f"alda: resumed from {path} at step {self.step}, episode {self.episode}")

    def _check_finite(self, metrics: dict[str, float]) -> None:
        for key, value in metrics.items():
            if not math.isfinite(value):
                raise DivergenceError(
                    f"training diverged at step {self.step} (update {self.updates}): {key} = "
                    f"{value}. The last good checkpoint is kept in {self.checkpoints.dir}; "
                    "resume from it with a lower learning rate or check the inputs")

    def _check_finite_parameters(self) -> None:
        for name, p in self.agent.named_parameters():
            if not torch.isfinite(p).all():
                raise DivergenceError(f"training diverged at step {self.step}: parameter "
                                      f"{name} has non-finite values; checkpoint not written")

    def _on_signal(self, signum: int, _frame: Any) -> None:
        if self._stop_signal is not None:  # a second signal: stop now
            raise KeyboardInterrupt
        self._stop_signal = signum
        print(f"\nalda: received {signal.Signals(signum).name}; finishing this step, then "
              "checkpointing", flush=True)

    def _elapsed(self) -> float:
        """Seconds of training wall-clock, summed over resumes."""
        return self.elapsed_before + time.time() - self.t_start

    # -------------------------------------------------------------- evaluation
    def evaluate(self, random_policy: bool = False) -> list[SuiteResult]:
        t = self.cfg.train
        if random_policy:
            # A random policy does not look at the pixels: with the same episode seeds its
            # returns are the same on every suite, so it is run once, on the first.
            first = t.eval_suites[0]
            env = self.evaluator.env(first)
            policy = RandomPolicy(env.action_space.shape, seed=t.seed + 7)
            results = [SuiteResult(first, run_episodes(policy, env, t.eval_episodes,
                                                       t.seed + EVAL_SEED_OFFSET))]
        else:
            video_dir = self.run_dir / "videos" if t.eval_video else None
            results = self.evaluator.evaluate(self.agent, t.eval_episodes, video_dir,
                                              tag=f"step{self.step:09d}_")
        policy = "random" if random_policy else "agent"
        for r in results:
            self.eval_log.write({"step": self.step, "suite": r.suite, "policy": policy,
                                 "return_mean": r.mean, "return_std": r.std,
                                 "episodes": len(r.returns),
                                 "elapsed_s": self._elapsed()})
            self.tb.scalars(f"eval_{policy}", {r.suite: r.mean}, self.step)
        if not self.quiet:
            shown = ", ".join(f"{r.suite} {r.mean:.1f}" for r in results)
            print(f"eval ({policy}) at step {self.step}: {shown}", flush=True)
        return results

    # -------------------------------------------------------------------- loop
    def run(self) -> dict[str, Any]:
        self.t_start = time.time()
        old_handlers = {s: signal.signal(s, self._on_signal)
                        for s in (signal.SIGTERM, signal.SIGINT)}
        try:
            return self._loop()
        finally:
            for s, h in old_handlers.items():
                signal.signal(s, h)
            self.tb.close()
            self.evaluator.close()

    def _loop(self) -> dict[str, Any]:
        t = self.cfg.train
        progress = Progress(t.steps, self.step)
        seed_updates = t.seed_updates if t.seed_updates is not None else t.seed_steps
        window, returns = self.window, self.returns
        if self.step == 0 and t.eval_episodes:
            self.evaluate(random_policy=True)
        obs, _ = self.env.reset(seed=episode_seed(t.seed, self.episode))
        self.replay.add_first(obs)
        ep_return = 0.0
        last_checkpoint_step = self.step
        while self.step < t.steps:
            if self.step >= self.next_eval and t.eval_episodes:
                self.evaluate()
                self.next_eval = (self.step // t.eval_every + 1) * t.eval_every
            if self.step < t.seed_steps:
                action = self.rng.uniform(-1.0, 1.0, self.action_dim).astype(np.float32)
            else:
                action = self.agent.act(obs, sample=True)
            if self.step >= t.seed_steps:
                n = seed_updates if self.step == t.seed_steps else 1
                for _ in range(max(n, 1)):
                    metrics = self.agent.update(self.replay.sample(t.batch_size), self.step)
                    self.updates += 1
                    self._check_finite(metrics)
                    for k, v in metrics.items():
                        window.setdefault(k, []).append(v)
            obs, reward, terminated, truncated, _ = self.env.step(action)
            self.replay.add(action, reward, obs, terminated)
            ep_return += float(reward)
            self.step += 1

            episode_over = terminated or truncated
            if episode_over:
                returns.append(ep_return)
                self.episode += 1
                self.tb.scalars("train", {"episode_return": ep_return}, self.step)
                ep_return = 0.0

            if self.step % t.log_every == 0 or self.step >= t.steps:
                row = {"step": self.step, "episode": self.episode, "updates": self.updates,
                       "steps_per_s": progress.rate(self.step),
                       "elapsed_s": self._elapsed()}
                if returns:
                    row["episode_return"] = float(np.mean(returns))
                row.update({k: float(np.mean(v)) for k, v in window.items()})
                self.train_log.write(row)
                self.tb.scalars("train", {k: v for k, v in row.items() if k != "step"},
                                self.step)
                if not self.quiet:
                    extra = f"episode {self.episode}"
                    if returns:
                        extra += f" | return {row['episode_return']:.1f}"
                    if "psnr" in row:
                        extra += f" | psnr {row['psnr']:.1f} dB"
                    progress.report(self.step, extra)
                window.clear()
                returns.clear()

            # Checkpoints come after the log row and before the next reset, so a resumed
            # run continues exactly where the checkpoint was taken.
            if episode_over and 0 < t.time_limit_min <= self._elapsed() / 60:
                self.time_limit_reached = True
                print(f"alda: time limit of {t.time_limit_min:g} min reached at step "
                      f"{self.step}; final evaluation and checkpoint", flush=True)
                break
            if episode_over:
                if (self.step - last_checkpoint_step >= t.checkpoint_every
                        or self.step >= t.steps):
                    self.save_checkpoint()
                    last_checkpoint_step = self.step
                obs, _ = self.env.reset(seed=episode_seed(t.seed, self.episode))
                self.replay.add_first(obs)

            if self._stop_signal is not None:
                path = self.save_checkpoint()
                print(f"alda: checkpoint written to {path}; resume with:\n"
                      f"  alda train --resume {self.run_dir}", flush=True)
                return {"stopped": True, "step": self.step}

        # Every run ends with an evaluation of its last step (unless one was just made),
        # also when steps is no multiple of eval_every or the time limit stopped it.
        evaluated = any(r["policy"] == "agent" and int(float(r["step"])) == self.step
                        for r in self.eval_log.rows)
        if t.eval_episodes and not evaluated:
            self.evaluate()
            self.next_eval = t.steps + 1
        if self.step > last_checkpoint_step or not self.checkpoints.paths():
            self.save_checkpoint()
        return self.finish()

    def finish(self) -> dict[str, Any]:
        summary = summarize(self.run_dir)
        if self.time_limit_reached:
            summary["stopped_by_time_limit"] = {
                "step": self.step, "time_limit_min": self.cfg.train.time_limit_min}
        summary["wall_clock"] = format_duration(self._elapsed())
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        table = summary_table(summary)
        (self.run_dir / "summary.md").write_text(table + "\n")
        plot_curves(self.run_dir, title=f"{self.cfg.agent_name} on {self.cfg.env.task}")
        if not self.quiet:
            print(table)
            print(f"run directory: {self.run_dir} (curves.png, train.csv, eval.csv, "
                  "checkpoints/)")
        return summary


def summarize(run_dir: Path) -> dict[str, Any]:
    rows = CSVLog(run_dir / "eval.csv").rows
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


# Keys that may change when a run is resumed: they extend or re-schedule the run without
# changing what has been computed so far.
RESUME_OVERRIDABLE = ("train.steps", "train.eval_every", "train.eval_episodes",
                      "train.eval_workers", "train.eval_video", "train.checkpoint_every",
                      "train.keep_checkpoints", "train.log_every", "train.device",
                      "train.threads", "train.time_limit_min")


def config_from_run(run_dir: Path, overrides: list[str] | None = None) -> Config:
    """The run's own config, with `overrides` restricted to RESUME_OVERRIDABLE (e.g.
    `train.steps=20000` to extend a finished run); the new config is saved."""
    from alda.config import parse_overrides, set_dotted

    data = yaml.safe_load((run_dir / "config.yaml").read_text())
    if overrides:
        for key, value in parse_overrides(overrides, []):
            if key not in RESUME_OVERRIDABLE:
                raise AldaError(f"{key} cannot change on --resume (it would change the run "
                                f"so far); allowed: {', '.join(RESUME_OVERRIDABLE)}")
            set_dotted(data, key, value)
    cfg = build_dataclass(Config, data)
    if overrides:
        validate(cfg)
        old = run_dir / "config.yaml"
        stamp = time.strftime("%Y%m%d-%H%M%S")
        old.rename(run_dir / f"config.before-resume-{stamp}.yaml")
        old.write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    return cfg
