"""The training loop shared by every agent (docs/method.md, "Training protocol").

Random actions for `seed_steps`; then the agent's pre-training phase (by default the
burst of `seed_updates` updates), once; then one update per agent step. Evaluation every
`eval_every` steps on each suite with the mean action (alda/evaluate.py), metrics to CSV
and TensorBoard, checkpoints at episode ends, a progress line, a summary at the end.
Every episode starts from reset(seed=f(run seed, episode index)), so a resumed run
replays exactly the episodes the uninterrupted run would have seen.

The pieces, each on its own: `Schedule` (what happens at which step), `TrainState`
(everything a checkpoint must hold to continue exactly), `TrainLog` (the metrics window,
train.csv, TensorBoard, the progress line), alda/rundir.py (the run directory), and
`Trainer`, whose `_loop` reads act -> step -> update -> store -> log -> checkpoint.
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import signal
import threading
import time
import weakref
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from alda import rng
from alda.agents import agent_class, agent_origin, config_classes, ensure_from_record, make
from alda.checkpoint import CheckpointDir
from alda.config import Config, build_dataclass, to_dict
from alda.config import make_config as _make_config
from alda.envs import SUITES
from alda.errors import AldaError
from alda.evaluate import (
    Evaluator,
    SuiteResult,
    eval_seed,
    make_suite_env,
    summarize,
    summary_table,
)
from alda.fastpath import resolve_precision
from alda.logger import CSVLog, Progress, TensorBoard, format_duration
from alda.plots import plot_curves
from alda.replay import ReplayBuffer
from alda.replay_store import ReplayStore, read_manifest, write_manifest
from alda.rundir import (
    changed_keys,
    check_disk,
    config_from_run,
    lock_run_dir,
    prepare_run_dir,
    record_resume,
    require_run_dir,
    resume_overridable,
    write_metadata,
)
from alda.runtime import allocator_state


class DivergenceError(AldaError):
    """A loss, Q-value or parameter became non-finite."""


def make_config(preset: str | None = "cpu", overrides: list[str] | None = None) -> Config:
    """A preset (name or YAML path) plus `key=value` overrides, validated against the
    registered agents and the evaluation suites."""
    return _make_config(preset, overrides, agent_configs=config_classes(), suites=SUITES)


def resume_config(run_dir: Path, overrides: list[str] | None = None) -> Config:
    """The run's own config with the overrides a resume allows (alda/rundir.py)."""
    from alda.config import validate

    return config_from_run(run_dir, overrides, validate=lambda c: validate(c, SUITES))


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise AldaError(f"train.device={name} but CUDA is not available; use auto or cpu")
    return torch.device(name)


def normalized_config(data: dict[str, Any]) -> dict[str, Any]:
    """A recorded config with every default filled in (the agent's too), so configs
    written by older versions compare equal where they mean the same run."""
    cfg = build_dataclass(Config, data)
    cls = config_classes().get(cfg.agent_name)
    if cls is not None:
        cfg.agent = to_dict(build_dataclass(cls, cfg.agent, prefix="agent"))
    return to_dict(cfg)


def run_precision(cfg: Config, device: torch.device) -> tuple[str, str]:
    """(fp32 or bf16, why) of the run's representation: the agent's `precision` setting
    resolved on `device` (alda/fastpath.py), fp32 for agents that have no such switch."""
    if "precision" not in cfg.agent:
        return "fp32", f"{cfg.agent_name} has no precision switch"
    return resolve_precision(cfg.agent["precision"], device)


def thread_policy(threads: int) -> str:
    """Why the run uses the number of torch threads it does, for the log and meta.json."""
    wait = os.environ.get("OMP_WAIT_POLICY", "unset")
    if threads:
        how = f"train.threads={threads}"
    else:
        try:
            cpus = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            cpus = os.cpu_count() or 1
        how = (f"train.threads=0: torch's default, one per core of the {cpus} CPUs this "
               "process may run on; give each of several runs on one machine its own core "
               "and train.threads=1")
    return f"{how}; OMP_WAIT_POLICY={wait}"


def _read_meta(run_dir: Path) -> dict[str, Any]:
    try:
        meta = json.loads((run_dir / "meta.json").read_text())
    except (OSError, ValueError):
        return {}
    return meta if isinstance(meta, dict) else {}


def episode_seed(seed: int, episode: int) -> int:
    return seed * 100_003 + episode


@dataclass
class Schedule:
    """What happens at which agent step, from the train config."""

    steps: int
    seed_steps: int
    seed_updates: int
    eval_every: int
    evaluate: bool
    log_every: int
    checkpoint_every: int
    time_limit_min: float
    shifted_eval_every: int | None = None
    suite_eval_every: dict[str, int] = field(default_factory=dict)

    @classmethod
    def from_config(cls, t: Any) -> Schedule:
        seed_updates = t.seed_updates if t.seed_updates is not None else t.seed_steps
        return cls(t.steps, t.seed_steps, seed_updates, t.eval_every, t.eval_episodes > 0,
                   t.log_every, t.checkpoint_every, t.time_limit_min, t.shifted_eval_every,
                   dict(t.suite_eval_every))

    def suites_due(self, step: int, suites: list[str], train_suite: str) -> list[str]:
        """The suites a scheduled evaluation at `step` covers: each suite every
        suite_eval_every[suite] steps, the other shifted ones every shifted_eval_every
        steps (the training suite at every evaluation), all at step 0, so that a CPU run
        spends its minutes on updates; the run's last step evaluates every suite whatever
        this says."""
        def every(suite: str) -> int | None:
            if suite in self.suite_eval_every:
                return self.suite_eval_every[suite]
            return None if suite == train_suite else self.shifted_eval_every

        return [s for s in suites if every(s) is None or step % every(s) == 0]

    def seeding(self, step: int) -> bool:
        return step < self.seed_steps

    def pretrain_now(self, step: int) -> bool:
        return step == self.seed_steps

    def next_eval(self, step: int) -> int:
        return (step // self.eval_every + 1) * self.eval_every

    def log_due(self, step: int) -> bool:
        return step % self.log_every == 0 or step >= self.steps

    def checkpoint_due(self, step: int, last: int) -> bool:
        return step - last >= self.checkpoint_every or step >= self.steps

    def time_up(self, elapsed_s: float) -> bool:
        return 0 < self.time_limit_min <= elapsed_s / 60


@dataclass
class TrainState:
    """The loop's counters and the metrics window in progress: with the networks,
    optimisers, random generators and replay buffer, what a checkpoint holds."""

    step: int = 0
    episode: int = 0
    updates: int = 0
    next_eval: int = 0
    elapsed: float = 0.0  # training wall-clock before this process, summed over resumes
    # The metrics of the current logging window (so a resumed run logs the same
    # averages as an uninterrupted one) and the episode returns in it.
    window: dict[str, list[float]] = field(default_factory=dict)
    returns: list[float] = field(default_factory=list)
    # The pre-training phase: updates done, and the action chosen at the step it runs in
    # (a run stopped inside the phase continues it with that action).
    pretrain_done: int = 0
    pretrain_window: list[dict[str, float]] = field(default_factory=list)
    pending_action: list[float] | None = None
    # The newest frame in the replay is the current episode's reset frame (a stop inside
    # the phase at an episode start): on resume the same reset is not stored twice.
    obs_in_replay: bool = False
    # The episode in progress: its actions so far and its return. A checkpoint taken
    # mid-episode (a stop signal) replays them on resume (PixelDMC.restore_episode).
    episode_actions: list[list[float]] = field(default_factory=list)
    ep_return: float = 0.0


class TrainLog:
    """train.csv rows, TensorBoard scalars and the progress line, averaged over a window
    of `log_every` steps; the pre-training phase logs to pretrain.csv on its own."""

    def __init__(self, run_dir: Path, steps: int, start: int, quiet: bool):
        self.csv = CSVLog(run_dir / "train.csv")
        self.pretrain_csv = CSVLog(run_dir / "pretrain.csv")
        self.eval_csv = CSVLog(run_dir / "eval.csv")
        self.tb = TensorBoard(run_dir / "tb")
        self.progress = Progress(steps, start)
        self.quiet = quiet

    def truncate_after(self, step: int, pretrain_done: int, evaluated: bool = False) -> None:
        """On resume: rows after the checkpoint are redone by this run (a checkpoint
        inside the pre-training phase keeps the phase's rows up to its update). The
        evaluation at the checkpoint's own step is kept when the checkpoint was taken
        after it (`evaluated`: a run's last step), else it is redone."""
        self.pretrain_csv.keep(lambda r: int(float(r["step"])) < step or (
            int(float(r["step"])) == step and int(float(r["update"])) <= pretrain_done))
        self.csv.truncate_after(step)
        self.eval_csv.truncate_after(step if evaluated else step - 1)

    def add(self, state: TrainState, metrics: dict[str, float]) -> None:
        for k, v in metrics.items():
            state.window.setdefault(k, []).append(v)

    def episode(self, state: TrainState, ep_return: float) -> None:
        state.returns.append(ep_return)
        self.tb.scalars("train", {"episode_return": ep_return}, state.step)

    def row(self, state: TrainState, elapsed: float) -> None:
        row: dict[str, Any] = {"step": state.step, "episode": state.episode,
                               "updates": state.updates,
                               "steps_per_s": self.progress.rate(state.step),
                               "elapsed_s": elapsed}
        if state.returns:
            row["episode_return"] = float(np.mean(state.returns))
        row.update({k: float(np.mean(v)) for k, v in state.window.items()})
        self.csv.write(row)
        self.tb.scalars("train", {k: v for k, v in row.items() if k != "step"}, state.step)
        if not self.quiet:
            extra = f"episode {state.episode}"
            if state.returns:
                extra += f" | return {row['episode_return']:.1f}"
            if "psnr" in row:
                extra += f" | psnr {row['psnr']:.1f} dB"
            self.progress.report(state.step, extra)
        state.window.clear()
        state.returns.clear()

    def pretrain_row(self, state: TrainState, total: int, metrics: list[dict[str, float]],
                     rate: float, elapsed: float) -> None:
        row: dict[str, Any] = {"step": state.step, "update": state.pretrain_done,
                               "of": total, "updates_per_s": rate, "elapsed_s": elapsed}
        for k in metrics[0] if metrics else ():
            row[k] = float(np.mean([m[k] for m in metrics if k in m]))
        self.pretrain_csv.write(row)
        self.tb.scalars("pretrain", {k: v for k, v in row.items() if k != "step"},
                        state.pretrain_done)
        if not self.quiet:
            eta = (total - state.pretrain_done) / rate if rate > 0 else float("nan")
            print(f"pre-training update {state.pretrain_done}/{total} | {rate:.2f} updates/s"
                  f" | ETA {format_duration(eta) if eta == eta else '--:--'}", flush=True)

    def eval_rows(self, state: TrainState, results: list[SuiteResult], policy: str,
                  elapsed: float) -> None:
        for r in results:
            self.eval_csv.write({"step": state.step, "suite": r.suite, "policy": policy,
                                 "return_mean": r.mean, "return_std": r.std,
                                 "episodes": len(r.returns), "elapsed_s": elapsed})
            self.tb.scalars(f"eval_{policy}", {r.suite: r.mean}, state.step)
        if not self.quiet:
            shown = ", ".join(f"{r.suite} {r.mean:.1f}" for r in results)
            print(f"eval ({policy}) at step {state.step}: {shown}", flush=True)

    def close(self) -> None:
        self.tb.close()


class Trainer:
    def __init__(self, cfg: Config, run_dir: str | Path, resume: bool = False,
                 force: bool = False, quiet: bool = False):
        self.cfg, self.run_dir, self.quiet = cfg, Path(run_dir), quiet
        if resume:
            require_run_dir(self.run_dir)
        else:
            prepare_run_dir(self.run_dir, force)
        # One live process per run directory, from before anything is written in it.
        self._lock = lock_run_dir(self.run_dir)
        weakref.finalize(self, self._lock.release)
        try:
            self._build(cfg, resume)
        except BaseException:
            self._lock.release()
            raise

    def _build(self, cfg: Config, resume: bool) -> None:
        t, quiet = cfg.train, self.quiet
        self.device = resolve_device(t.device)
        if t.threads:
            torch.set_num_threads(t.threads)
        self.threads_why = thread_policy(t.threads)
        if not quiet:
            print(f"alda: {torch.get_num_threads()} torch threads ({self.threads_why})",
                  flush=True)
        if t.deterministic:
            if self.device.type == "cuda":
                # cuBLAS is deterministic only with a fixed workspace (CUDA docs,
                # "Reproducibility"); set before the first cuBLAS call of the process.
                os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
                torch.backends.cudnn.benchmark = False
            torch.use_deterministic_algorithms(True)
            # oneDNN (CPU convolutions) may use atomics unless told otherwise (its
            # "deterministic" attribute), which the flag above does not set on the CPU.
            torch.backends.mkldnn.deterministic = True
        torch.manual_seed(t.seed)
        self.rng = np.random.default_rng(t.seed)  # random seed-phase actions

        if resume:  # an agent of another package: import the module the run recorded
            ensure_from_record({"agent_name": cfg.agent_name,
                                **_read_meta(self.run_dir).get("agent", {})},
                               f"run {self.run_dir}")
        self.env = make_suite_env(cfg.env, cfg.env.train_suite, t.seed)
        obs_shape = self.env.observation_space.shape
        self.action_dim = int(self.env.action_space.shape[0])
        self.agent = make(cfg.agent_name, obs_shape, self.action_dim, cfg.agent)
        self.agent.check_episode_length(self.env.max_agent_steps)
        self.agent.to(self.device)
        self.precision, why = run_precision(cfg, self.device)
        pretrain = self.agent.pretrain_length(
            t.seed_updates if t.seed_updates is not None else t.seed_steps, t.seed_steps)
        if resume:
            started = _read_meta(self.run_dir).get("precision", self.precision)
            if started != self.precision:
                print(f"alda: warning: this run started in {started} and continues in "
                      f"{self.precision} on this machine ({why}); resume with agent.precision="
                      f"{started} to keep it", flush=True)
        if not quiet:
            print(f"alda: precision {self.precision} ({why}); {self.agent.name}'s "
                  f"pre-training phase: {pretrain} updates after {t.seed_steps} "
                  "random-action steps", flush=True)
        capacity = min(t.buffer_capacity, t.steps + t.steps // 10 + 10)
        self.replay = ReplayBuffer(capacity, (3, *obs_shape[1:]), self.action_dim,
                                   cfg.env.frame_stack, seed=t.seed, batch_size=t.batch_size)
        self.checkpoints = CheckpointDir(self.run_dir / "checkpoints", t.keep_checkpoints)
        self.replay_store = ReplayStore(self.run_dir / "replay")
        self._obs: np.ndarray | None = None  # the observation the next action answers
        self.evaluator = Evaluator(cfg.env, t.eval_suites, t.seed, t.eval_workers)
        self.schedule = Schedule.from_config(t)
        self.state = TrainState()
        self._saved_episode: dict[str, Any] | None = None  # resuming inside an episode
        self.time_limit_reached = False
        self._stop_signal: int | None = None
        if resume:
            self._resume()
        else:
            model_bytes = sum(p.numel() * 4 for p in self.agent.parameters()) * 3  # + Adam
            interval = min(t.checkpoint_every + self.env.max_agent_steps, capacity)
            check_disk(self.run_dir, self.replay.planned_bytes(), model_bytes,
                       t.keep_checkpoints, t.save_buffer,
                       int(interval * self.replay.bytes_per_transition()))
            write_metadata(self.run_dir, cfg, self.device,
                           {"agent": agent_origin(type(self.agent)),
                            "allocator": allocator_state(),  # speed only: same results
                            "precision": self.precision, "precision_reason": why,
                            "threads": torch.get_num_threads(),
                            "threads_reason": self.threads_why,
                            "pretrain_updates": pretrain})
        self.log = TrainLog(self.run_dir, t.steps, self.state.step, quiet)
        if resume:
            s = self.state
            # A run extended past its end (more steps, a later time limit) evaluates on
            # the schedule again: the last step's evaluation left next_eval past the old
            # end (older checkpoints: past train.steps).
            if s.next_eval > s.step:
                s.next_eval = min(s.next_eval, self.schedule.next_eval(s.step))
            self.log.truncate_after(s.step, s.pretrain_done, evaluated=s.next_eval > s.step)

    # ------------------------------------------------------------ checkpoints
    def _checkpoint_state(self) -> dict[str, Any]:
        state = {"agent_name": self.cfg.agent_name, **agent_origin(type(self.agent)),
                 "config": to_dict(self.cfg),
                 "obs_shape": list(self.env.observation_space.shape),
                 "action_dim": self.action_dim, "agent": self.agent.train_state(),
                 **{k: v for k, v in asdict(self.state).items() if k != "elapsed"},
                 "elapsed": self._elapsed(), **rng.capture(self.rng)}
        if self.state.episode_actions:  # mid-episode: what the resume replays and checks
            state["episode_obs"] = torch.from_numpy(np.ascontiguousarray(self._obs))
            state["simulator_state"] = torch.from_numpy(self.env.simulator_state())
            state["agent_episode"] = self.agent.episode_state()
        return state

    def save_checkpoint(self) -> Path:
        """Checkpoint the run: the replay's new chunk and manifest first, then the
        checkpoint file, which only exists once everything it lists is complete."""
        self._check_finite_parameters()
        step = self.state.step
        path = self.checkpoints.dir / f"step_{step:09d}.pt"
        state = self._checkpoint_state()
        chunks_before = list(self.replay_store.chunks)
        try:
            if self.cfg.train.save_buffer:
                manifest = self.replay_store.sync(self.replay)
                manifest_path = path.with_name(path.stem + ".replay.json")
                self.checkpoints.dir.mkdir(parents=True, exist_ok=True)
                state["replay_manifest"] = {"file": manifest_path.name,
                                            "sha256": write_manifest(manifest_path, manifest)}
            saved = self.checkpoints.save(step, state)
        except OSError as exc:
            if exc.errno != errno.ENOSPC:
                raise
            self.replay_store.chunks = chunks_before
            raise self._disk_full(step) from None
        self.replay_store.collect_garbage(self.checkpoints.manifests())
        return saved

    def _disk_full(self, step: int) -> AldaError:
        """Clean up the partial checkpoint and say how much space the next one needs."""
        self.checkpoints.remove_temporary()
        self.replay_store.collect_garbage(self.checkpoints.manifests())
        done = self.replay_store.chunks[-1]["end"] if self.replay_store.chunks else 0
        new_frames = max(self.replay.total - max(done - 1, 0), 0)
        kept = self.checkpoints.paths()
        model = kept[-1].stat().st_size if kept else sum(
            p.numel() * 4 * 3 for p in self.agent.parameters())
        need = int(new_frames * self.replay.bytes_per_transition() + model)
        free = shutil.disk_usage(self.run_dir).free
        previous = (f"the previous checkpoint ({kept[-1].name}) is intact" if kept
                    else "no earlier checkpoint exists")
        return AldaError(
            f"disk full while writing the checkpoint of step {step} in {self.run_dir}: it "
            f"needs about {need / 1e6:.1f} MB and {free / 1e6:.1f} MB are free; {previous}. "
            f"Free some space, then: alda train --resume {self.run_dir}")

    def _resume(self) -> None:
        # Read onto the CPU whatever device wrote it; the agent copies each tensor into its
        # parameter's device (alda/rng.py).
        found = self.checkpoints.latest_good("cpu", check=self._replay_manifest)
        if found is None:
            why = "; ".join(self.checkpoints.skipped) or "none was written"
            raise AldaError(f"cannot resume {self.run_dir}: no readable checkpoint in "
                            f"{self.checkpoints.dir} ({why})")
        path, saved = found
        if saved["agent_name"] != self.cfg.agent_name:
            raise AldaError(f"checkpoint {path} is for agent {saved['agent_name']!r}, "
                            f"config says {self.cfg.agent_name!r}")
        self._check_resumed_config(path, saved)
        # The optimisers' learning rates are the config's (a resume may lower one), not
        # those saved with their state; unchanged, they are the same numbers.
        rates = {k: [g["lr"] for g in o.param_groups] for k, o in self.agent.optimizers().items()}
        self.agent.load_train_state(saved["agent"])
        for k, o in self.agent.optimizers().items():
            for group, lr in zip(o.param_groups, rates[k]):
                group["lr"] = lr
        fields = TrainState.__dataclass_fields__
        self.state = TrainState(**{k: saved[k] for k in fields if k in saved})
        for note in rng.restore(saved, self.rng, cuda=self.device.type == "cuda"):
            print(f"alda: note: {note}")
        buffer_dir = path.with_suffix(".buffer")
        if "replay_manifest" in saved:
            self.replay_store.load(self._replay_manifest(path, saved), self.replay)
        elif buffer_dir.is_dir():  # a checkpoint from before incremental chunks
            self.replay.load(buffer_dir)
        elif self.state.step > self.cfg.train.seed_steps:
            print(f"alda: warning: {path} has no saved replay buffer; continuing with an empty "
                  "one (train.save_buffer was false), so this run is not an exact resume")
            self.state.obs_in_replay = False
        # What a process killed mid-write left behind: temporary files, chunks no
        # checkpoint lists.
        self.checkpoints.remove_temporary()
        self.replay_store.collect_garbage(self.checkpoints.manifests())
        self._saved_episode = saved if self.state.episode_actions else None
        if not self.quiet:
            where = (f", {len(self.state.episode_actions)} steps into the episode"
                     if self.state.episode_actions else "")
            print(f"alda: resumed from {path} at step {self.state.step}, episode "
                  f"{self.state.episode}{where}")

    def _check_resumed_config(self, path: Path, saved: dict[str, Any]) -> None:
        """The run's config (config.yaml, plus the --resume overrides) must be the one its
        checkpoint recorded, except for the keys a resume may change; a budget below the
        step reached is refused; an allowed change is recorded in the run."""
        recorded = normalized_config(saved["config"])
        now = normalized_config(to_dict(self.cfg))
        changes = changed_keys(recorded, now)
        refused = {k: v for k, v in changes.items() if not resume_overridable(k)}
        if refused:
            shown = "; ".join(f"{k}: {a!r} in the checkpoint, {b!r} now"
                              for k, (a, b) in refused.items())
            raise AldaError(f"{self.run_dir / 'config.yaml'} differs from the config "
                            f"{path.name} was trained with ({shown}); a run's settings "
                            "cannot change under it: restore config.yaml, or start a new run "
                            "with --out")
        step = int(saved["step"])
        if self.cfg.train.steps < step:
            raise AldaError(f"train.steps={self.cfg.train.steps} is below the step this run "
                            f"has reached ({step}, {path.name}); a run is extended, never "
                            f"shortened: give train.steps >= {step}")
        recorded_changes = record_resume(self.run_dir, self.cfg, step)
        if recorded_changes and not self.quiet:
            print("alda: resuming with " + ", ".join(
                f"{k}={b!r} (was {a!r})" for k, (a, b) in recorded_changes.items())
                + "; recorded in config.yaml and meta.json", flush=True)

    def _replay_manifest(self, path: Path, saved: dict[str, Any]) -> dict[str, Any] | None:
        """The checkpoint's replay manifest with every chunk verified (DamagedChunk
        otherwise, which makes resume fall back to an older checkpoint)."""
        ref = saved.get("replay_manifest")
        if ref is None:
            return None
        manifest = read_manifest(path.with_name(ref["file"]), ref["sha256"])
        self.replay_store.verify(manifest)
        return manifest

    def _check_finite(self, metrics: dict[str, float]) -> None:
        for key, value in metrics.items():
            if not math.isfinite(value):
                raise DivergenceError(
                    f"training diverged at step {self.state.step} (update "
                    f"{self.state.updates}): {key} = {value}. The last good checkpoint is "
                    f"kept in {self.checkpoints.dir}; resume from it with a lower learning "
                    f"rate (alda train --resume {self.run_dir} agent.critic_lr=0.0003, say) "
                    "or check the inputs")

    def _check_finite_parameters(self) -> None:
        for name, p in self.agent.named_parameters():
            if not torch.isfinite(p).all():
                raise DivergenceError(f"training diverged at step {self.state.step}: "
                                      f"parameter {name} has non-finite values; checkpoint "
                                      "not written")

    def _on_signal(self, signum: int, _frame: Any) -> None:
        if self._stop_signal is not None:  # a second signal: stop now
            raise KeyboardInterrupt
        self._stop_signal = signum
        print(f"\nalda: received {signal.Signals(signum).name}; finishing this step, then "
              "checkpointing", flush=True)

    def _elapsed(self) -> float:
        """Seconds of training wall-clock, summed over resumes."""
        return self.state.elapsed + time.time() - self.t_start

    # -------------------------------------------------------------- evaluation
    def evaluate(self, random_policy: bool = False,
                 suites: list[str] | None = None) -> list[SuiteResult]:
        t = self.cfg.train
        if random_policy:
            results = self.evaluator.random_baseline(t.eval_episodes)
        else:
            video_dir = self.run_dir / "videos" if t.eval_video else None
            # An evaluation inside a training episode resets the agent for its own
            # episodes; the training episode then goes on with its own belief.
            kept = self.agent.episode_state()
            results = self.evaluator.evaluate(self.agent, t.eval_episodes, video_dir,
                                              tag=f"step{self.state.step:09d}_",
                                              suites=suites)
            self.agent.load_episode_state(kept)
        self.log.eval_rows(self.state, results, "random" if random_policy else "agent",
                           self._elapsed())
        return results

    # ------------------------------------------------------------- the phases
    def _act(self, obs: np.ndarray) -> np.ndarray:
        s = self.state
        if s.pending_action is not None:  # resumed inside the pre-training phase
            return np.asarray(s.pending_action, dtype=np.float32)
        if self.schedule.seeding(s.step):
            return self.rng.uniform(-1.0, 1.0, self.action_dim).astype(np.float32)
        return self.agent.act(obs, sample=True)

    def _update(self) -> None:
        metrics = self.agent.update(self.replay, self.state.step)
        self.state.updates += 1
        self._check_finite(metrics)
        self.log.add(self.state, metrics)

    def _pretrain(self, action: np.ndarray) -> bool:
        """The agent's pre-training phase, at the step the seed phase ends, before that
        step's environment step. Logged on its own, stoppable after any update (the
        checkpoint records how far it got). Returns False when stopped."""
        s, total = self.state, self.agent.pretrain_length(self.schedule.seed_updates,
                                                          self.schedule.seed_steps)
        s.pending_action = [float(a) for a in action]
        t0, first, recent = time.time(), s.pretrain_done, s.pretrain_window
        while s.pretrain_done < total:
            metrics = self.agent.pretrain_update(self.replay, s.step, s.pretrain_done)
            s.updates += 1
            s.pretrain_done += 1
            self._check_finite(metrics)
            self.log.add(self.state, metrics)  # also in train.csv's window, as any update
            recent.append(metrics)
            if s.pretrain_done % self.cfg.train.log_every == 0 or s.pretrain_done == total:
                rate = (s.pretrain_done - first) / max(time.time() - t0, 1e-9)
                self.log.pretrain_row(s, total, recent, rate, self._elapsed())
                recent.clear()
            if self._stop_signal is not None and s.pretrain_done < total:
                s.obs_in_replay = self.replay.newest_is_episode_start()
                return False
            every = self.agent.pretrain_checkpoint_every()
            if every and s.pretrain_done % every == 0 and s.pretrain_done < total:
                # A checkpoint inside the phase resumes in it (as a stop does); the flag
                # is only the checkpoint's: this process goes on with its episode.
                kept, s.obs_in_replay = s.obs_in_replay, self.replay.newest_is_episode_start()
                self.save_checkpoint()
                s.obs_in_replay = kept
        s.pending_action = None
        if total == 0:  # no phase: this step has its ordinary update
            self._update()
        return True

    def _start_episode(self) -> np.ndarray:
        s = self.state
        if self._saved_episode is not None:
            return self._continue_episode()
        obs, _ = self.env.reset(seed=episode_seed(self.cfg.train.seed, s.episode))
        self.agent.reset()
        if not s.obs_in_replay:
            self.replay.add_first(obs)
        s.obs_in_replay = False
        s.episode_actions, s.ep_return = [], 0.0
        return obs

    def _continue_episode(self) -> np.ndarray:
        """Resume inside the episode the checkpoint was taken in: replay its actions from
        the episode's seeded reset and check that the simulator is where it was."""
        saved, self._saved_episode = self._saved_episode, None
        s = self.state
        obs = saved["episode_obs"].numpy()
        self.env.restore_episode(episode_seed(self.cfg.train.seed, s.episode),
                                 np.asarray(s.episode_actions, np.float64), obs)
        self.agent.reset()
        self.agent.load_episode_state(saved.get("agent_episode", {}))  # a filter's belief
        expected = saved["simulator_state"].numpy()
        if not np.array_equal(self.env.simulator_state(), expected):
            print("alda: warning: replaying the episode did not reproduce the simulator "
                  "state bit for bit (another MuJoCo build?); this resume is not exact",
                  flush=True)
        return obs

    def _stopped(self) -> dict[str, Any]:
        s = self.state
        if not s.episode_actions:  # stopped at an episode start: its reset frame is stored
            s.obs_in_replay = self.replay.newest_is_episode_start()
        path = self.save_checkpoint()
        print(f"alda: checkpoint written to {path}; resume with:\n"
              f"  alda train --resume {self.run_dir}", flush=True)
        return {"stopped": True, "step": self.state.step}

    # -------------------------------------------------------------------- loop
    def run(self) -> dict[str, Any]:
        self.t_start = time.time()
        # Signals reach only the main thread (elsewhere, e.g. a Ray task's thread, a stop
        # comes as the process's end and the run resumes from its last checkpoint).
        in_main = threading.current_thread() is threading.main_thread()
        old_handlers = {s: signal.signal(s, self._on_signal)
                        for s in (signal.SIGTERM, signal.SIGINT)} if in_main else {}
        try:
            return self._loop()
        finally:
            for s, h in old_handlers.items():
                signal.signal(s, h)
            self.log.close()
            self.evaluator.close()
            self._lock.release()

    def _loop(self) -> dict[str, Any]:
        s, sched = self.state, self.schedule
        if s.step == 0 and sched.evaluate and not self.log.eval_csv.rows:
            self.evaluate(random_policy=True)
        obs = self._obs = self._start_episode()
        last_checkpoint = s.step
        while s.step < sched.steps:
            if sched.evaluate and s.step >= s.next_eval:
                due = sched.suites_due(s.step, self.cfg.train.eval_suites,
                                       self.cfg.env.train_suite)
                if due:
                    self.evaluate(suites=due)
                s.next_eval = sched.next_eval(s.step)
            action = self._act(obs)
            if sched.pretrain_now(s.step) and not self._pretrain(action):
                return self._stopped()
            next_obs, reward, terminated, truncated, _ = self.env.step(action)
            # Updates at step t see transitions 0..t-1: the one just made is stored after.
            if not sched.seeding(s.step) and not sched.pretrain_now(s.step):
                self._update()
            self.replay.add(action, reward, next_obs, terminated)
            obs, s.step = next_obs, s.step + 1
            self._obs = obs
            s.ep_return += float(reward)
            s.episode_actions.append([float(a) for a in action])

            episode_over = terminated or truncated
            if episode_over:
                s.episode += 1
                self.log.episode(s, s.ep_return)
                s.episode_actions, s.ep_return = [], 0.0
            if sched.log_due(s.step):
                self.log.row(s, self._elapsed())
            # Checkpoints come after the log row and before the next reset, so a resumed
            # run continues exactly where the checkpoint was taken.
            if episode_over and sched.time_up(self._elapsed()):
                self.time_limit_reached = True
                print(f"alda: time limit of {sched.time_limit_min:g} min reached at step "
                      f"{s.step}; final evaluation and checkpoint", flush=True)
                break
            if episode_over:
                if sched.checkpoint_due(s.step, last_checkpoint):
                    self.save_checkpoint()
                    last_checkpoint = s.step
                obs = self._obs = self._start_episode()
            if self._stop_signal is not None:
                return self._stopped()

        # Every run ends with an evaluation of its last step on every suite (those not
        # just evaluated), also when steps is no multiple of eval_every or the time limit
        # stopped it.
        evaluated = {r["suite"] for r in self.log.eval_csv.rows
                     if r["policy"] == "agent" and int(float(r["step"])) == s.step}
        missing = [x for x in self.cfg.train.eval_suites if x not in evaluated]
        if sched.evaluate and missing:
            self.evaluate(suites=missing)
            s.next_eval = sched.next_eval(s.step)  # the next one, should the run be extended
        if s.step > last_checkpoint or not self.checkpoints.paths():
            self.save_checkpoint()
        return self.finish()

    def finish(self) -> dict[str, Any]:
        summary = summarize(self.run_dir)
        if self.time_limit_reached:
            summary["stopped_by_time_limit"] = {
                "step": self.state.step, "time_limit_min": self.cfg.train.time_limit_min}
        summary["wall_clock"] = format_duration(self._elapsed())
        lines = [summary_table(summary)]
        if self.cfg.train.analysis_frames:
            files = self._analyze()
            summary["analysis"] = files
            lines.append(f"\nanalysis/ (alda analyze of step {self.state.step}): "
                         + ", ".join(files))
        if self.cfg.note:
            lines.append(f"\n{self.cfg.note}")
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        text = "\n".join(lines)
        (self.run_dir / "summary.md").write_text(text + "\n")
        plot_curves(self.run_dir, title=f"{self.cfg.agent_name} on {self.cfg.env.task}")
        if not self.quiet:
            print(text)
            print(f"run directory: {self.run_dir} (curves.png, train.csv, eval.csv, "
                  "checkpoints/)")
        return summary

    def _analyze(self) -> list[str]:
        """What `alda analyze` writes, for the agent as the run ends, into analysis/:
        on the training suite, with the evaluation suites as the shifted views."""
        from alda.analysis import analyze, has_latents

        if not has_latents(self.agent):
            if not self.quiet:
                print(f"analysis skipped: {self.agent.missing('frame_latents')}")
            return []
        train_suite = self.cfg.env.train_suite
        shifted = {s: self.evaluator.env(s) for s in self.cfg.train.eval_suites
                   if s != train_suite}
        out = analyze(self.agent.eval(), self.env, self.run_dir / "analysis",
                      frames=self.cfg.train.analysis_frames, seed=eval_seed(self.cfg.train.seed),
                      quiet=self.quiet, shifted=shifted, step=self.state.step)
        return out["files"]


__all__ = ["DivergenceError", "Schedule", "TrainLog", "TrainState", "Trainer", "agent_class",
           "episode_seed", "make_config", "resume_config"]
