"""The training loop shared by every agent (docs/method.md, "Training protocol").

Random actions for `seed_steps`; then the agent's pre-training phase (by default the
burst of `seed_updates` updates), once; then one update per agent step. Evaluation every
`eval_every` steps on each suite with the mean action (alda/evaluate.py), metrics to CSV
and TensorBoard, checkpoints at episode ends, a progress line. Every episode starts from
reset(seed=f(run seed, episode index)), so a resumed run replays exactly the episodes the
uninterrupted run would have seen. `env.observation` picks what the agent reads and the
replay stores: frames (PixelDMC, ReplayBuffer) or the task's state vector (StateDMC,
StateReplay; the state-based controls), through the same loop.

The pieces, each on its own: `Schedule` (what happens at which step), `TrainState` (the
loop's counters) and `Episode` (the episode in progress), which with the agent, the
replay and the random generators are the parts a checkpoint holds, each saving and
restoring itself; `TrainLog` (the metrics window, train.csv, TensorBoard, the progress
line), alda/run/directory.py (the run directory), alda/run/checkpoints.py (writing
checkpoints of those parts, resuming them, stopping on a signal), alda/run/divergence.py
(the non-finite guard), alda/perf/runtime.py's `configure_process` (threads,
determinism, seed), and `Trainer`, whose `_loop` reads collect -> update -> log ->
checkpoint, with evaluations on their schedule. The end of a finished run (its summary,
curves and analysis) is the command's next step: alda/run/summary.py's `finish_run`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from alda.agents import agent_class, agent_origin, config_classes, make, transition_batch
from alda.agents.base import (
    Agent,
    episode_state,
    load_episode_state,
    pretrain_checkpoint_every,
    pretrain_length,
    pretrain_update,
    reset_episode,
)
from alda.config import Config, note, replay_capacity, validate
from alda.config import make_config as _make_config
from alda.envs import SUITES
from alda.errors import AldaError
from alda.evaluate import Evaluator, SuiteResult, make_suite_env
from alda.perf.fastpath import resolve_precision
from alda.perf.runtime import allocator_state, configure_process, thread_policy
from alda.replay import ReplayBuffer, StateReplay
from alda.run.checkpoints import CheckpointParts, RunCheckpoints, check_precision, import_run_agent
from alda.run.directory import (
    config_from_run,
    lock_run_dir,
    normalized_config,
    prepare_run_dir,
    require_run_dir,
    write_metadata,
)
from alda.run.divergence import DivergenceError, check_metrics
from alda.run.logs import CSVLog, Progress, TensorBoard, format_duration
from alda.run.rng import Generators


def make_config(preset: str | None = "cpu", overrides: list[str] | None = None) -> Config:
    """A preset (name or YAML path) plus `key=value` overrides, validated against the
    registered agents and the evaluation suites."""
    cfg = _make_config(preset, overrides, agent_configs=config_classes(), suites=SUITES)
    check_observation(cfg)
    return cfg


def check_observation(cfg: Config) -> None:
    """The agent reads what the environment gives: an agent says which observation it
    reads (its class's `observation`, pixels unless it says otherwise)."""
    reads = agent_class(cfg.agent_name).observation
    if reads != cfg.env.observation:
        raise AldaError(f"agent {cfg.agent_name} reads env.observation={reads}, and this "
                        f"config has env.observation={cfg.env.observation}; set "
                        f"env.observation={reads}")


def make_replay(cfg: Config, obs_shape: tuple[int, ...], action_dim: int) -> ReplayBuffer:
    """The run's replay: frames (env.observation=pixels) or state vectors (state)."""
    t = cfg.train
    if cfg.env.observation == "state":
        return StateReplay(replay_capacity(t), obs_shape[0], action_dim, seed=t.seed)
    return ReplayBuffer(replay_capacity(t), (3, *obs_shape[1:]), action_dim,
                        cfg.env.frame_stack, seed=t.seed)


def resume_config(run_dir: Path, overrides: list[str] | None = None) -> Config:
    """The run's own config with the overrides a resume allows (alda/run/directory.py)."""
    return config_from_run(run_dir, overrides, validate=lambda c: validate(c, SUITES))


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise AldaError(f"train.device={name} but CUDA is not available; use auto or cpu")
    return torch.device(name)


def run_precision(cfg: Config, agent: Agent, device: torch.device) -> tuple[str, str]:
    """(fp32 or bf16, why) of the run's conv stacks (or whole update, RePo's):
    `speed.precision` resolved on `device` (alda/perf/fastpath.py), fp32 for an agent
    that takes no precision setting."""
    if not agent.takes_precision():
        return "fp32", f"{cfg.agent_name} runs no conv stack through the fast path"
    return resolve_precision(cfg.speed.precision, device)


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
    """The loop's counters and the metrics window in progress: a part of the run's state
    that a checkpoint holds (its keys of the checkpoint are these fields')."""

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
    # When this process started training (time.time()); not saved: `seconds` adds it.
    started: float | None = field(default=None, repr=False, compare=False)

    def seconds(self) -> float:
        """Seconds of training wall-clock, summed over resumes."""
        return self.elapsed + (time.time() - self.started if self.started is not None else 0.0)

    def state_dict(self) -> dict[str, Any]:
        state = {k: v for k, v in dataclasses.asdict(self).items() if k != "started"}
        state["elapsed"] = self.seconds()
        return state

    def load_state_dict(self, saved: dict[str, Any]) -> None:
        """The checkpoint's values (an older checkpoint may lack some: they keep theirs)."""
        for f in dataclasses.fields(self):
            if f.name != "started" and f.name in saved:
                setattr(self, f.name, saved[f.name])


class Episode:
    """The episode in progress, a part of the run's state that a checkpoint holds: its
    actions so far and its return, the observation the next action answers, and whether
    the replay's newest frame is its reset frame. A checkpoint taken mid-episode (a stop
    signal) also holds that observation, the simulator's state and the agent's episode
    state (a filter's belief): the resume replays the actions from the episode's seeded
    reset (PixelDMC.restore_episode) and checks the simulator's state bit for bit."""

    def __init__(self, env: Any, agent: Agent, replay: ReplayBuffer):
        self.env, self.agent, self.replay = env, agent, replay
        self.actions: list[list[float]] = []
        self.ret = 0.0
        self.obs: np.ndarray | None = None
        # The newest frame in the replay is this episode's reset frame (a stop inside the
        # pre-training phase at an episode start): on resume the same reset is not stored
        # twice.
        self.reset_frame_stored = False
        self._resumed: dict[str, Any] | None = None  # a checkpoint taken inside it

    def state_dict(self) -> dict[str, Any]:
        state: dict[str, Any] = {"obs_in_replay": self.reset_frame_stored,
                                 "episode_actions": [list(a) for a in self.actions],
                                 "ep_return": self.ret}
        if self.actions:  # mid-episode: what the resume replays and checks
            state["episode_obs"] = torch.from_numpy(np.ascontiguousarray(self.obs))
            state["simulator_state"] = torch.from_numpy(self.env.simulator_state())
            state["agent_episode"] = episode_state(self.agent)
        return state

    def load_state_dict(self, saved: dict[str, Any]) -> None:
        """The checkpoint's episode; one taken inside it is replayed by the next `start`."""
        self.reset_frame_stored = saved.get("obs_in_replay", False)
        self.actions = saved.get("episode_actions", [])
        self.ret = saved.get("ep_return", 0.0)
        self._resumed = saved if self.actions else None

    def start(self, seed: int) -> np.ndarray:
        """The next episode from its seeded reset `seed`, its reset frame into the replay
        (first thing after a resume inside an episode: that episode, replayed to where
        the checkpoint was taken); its first observation."""
        if self._resumed is not None:
            return self._replay(seed)
        obs, _ = self.env.reset(seed=seed)
        reset_episode(self.agent)
        stored, self.reset_frame_stored = self.reset_frame_stored, False  # asked once
        if not stored:
            self.replay.add_first(obs)
        self.actions, self.ret, self.obs = [], 0.0, obs
        return obs

    def _replay(self, seed: int) -> np.ndarray:
        saved, self._resumed = self._resumed, None
        obs = saved["episode_obs"].numpy()
        self.env.restore_episode(seed, np.asarray(self.actions, np.float64), obs)
        reset_episode(self.agent)
        load_episode_state(self.agent, saved.get("agent_episode", {}))  # a filter's belief
        expected = saved["simulator_state"].numpy()
        if not np.array_equal(self.env.simulator_state(), expected):
            print("alda: warning: replaying the episode did not reproduce the simulator "
                  "state bit for bit (another MuJoCo build?); this resume is not exact",
                  flush=True)
        self.obs = obs
        return obs

    def step(self, action: np.ndarray, reward: float, next_obs: np.ndarray) -> None:
        self.obs = next_obs
        self.ret += float(reward)
        self.actions.append([float(a) for a in action])

    def end(self) -> float:
        """The episode is over: its return (the next one starts with `start`)."""
        ret, self.actions, self.ret = self.ret, [], 0.0
        return ret


class TrainLog:
    """train.csv rows, TensorBoard scalars and the progress line, averaged over a window
    of `log_every` steps; the pre-training phase logs to pretrain.csv on its own; the
    evaluations to eval.csv."""

    def __init__(self, run_dir: Path, steps: int, start: int, quiet: bool):
        self.csv = CSVLog(run_dir / "train.csv")
        self.pretrain_csv = CSVLog(run_dir / "pretrain.csv")
        self.eval_csv = CSVLog(run_dir / "eval.csv")
        self.tb = TensorBoard(run_dir / "tb")
        self.progress = Progress(steps, start)
        self.quiet = quiet

    def drop_damaged(self) -> None:
        """On resume: each damaged row of the logs is said and dropped (the rewrite of
        `truncate_after`), so that every row is whole."""
        for csv_log in (self.csv, self.eval_csv, self.pretrain_csv):
            for d in csv_log.damaged:
                print(f"alda: warning: {csv_log.path} line {d.line} is damaged "
                      f"({d.where()}: {d.why}); dropped, so that every row is "
                      "whole and the next one starts on its own line", flush=True)

    def truncate_after(self, step: int, pretrain_done: int, evaluated: bool = False) -> None:
        """On resume: rows after the checkpoint are redone by this run (a checkpoint
        inside the pre-training phase keeps the phase's rows up to its update). The
        evaluation at the checkpoint's own step is kept when the checkpoint was taken
        after it (`evaluated`: a run's last step), else it is redone."""
        self.pretrain_csv.keep(lambda r: int(float(r["step"])) < step or (
            int(float(r["step"])) == step and int(float(r["update"])) <= pretrain_done))
        self.csv.truncate_after(step)
        self.eval_csv.truncate_after(step if evaluated else step - 1)

    def evaluated(self, step: int) -> set[str]:
        """The suites eval.csv holds an evaluation of the agent at `step` for."""
        return {r["suite"] for r in self.eval_csv.rows
                if r["policy"] == "agent" and int(float(r["step"])) == step}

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
    """One run, by the protocol: collect (random actions for `seed_steps`, then the agent's),
    update (the pre-training phase once, then one update per step), evaluate, log,
    checkpoint. Checkpoints, resume and stop signals: `self.checkpoints`
    (alda/run/checkpoints.py), of the parts of the run's state.

    `run()` trains and returns what happened; then it releases the run's evaluation
    environments and the run directory's lock. Inside `with trainer:` it keeps them, and
    stop signals are still taken as asked, until the block ends: the steps a command adds
    at a finished run's end (alda/run/summary.py's `finish_run`) run in the directory the
    run still holds."""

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
        self._held: contextlib.ExitStack | None = None  # inside `with trainer:`
        try:
            self._build(cfg, resume)
        except BaseException:
            self._lock.release()
            raise

    def _build(self, cfg: Config, resume: bool) -> None:
        t = cfg.train
        self.device = resolve_device(t.device)
        self.threads_why = configure_process(t, self.device)
        if not self.quiet:
            print(f"alda: {torch.get_num_threads()} torch threads ({self.threads_why})",
                  flush=True)
        self.rng = np.random.default_rng(t.seed)  # random seed-phase actions
        if resume:
            import_run_agent(self.run_dir, cfg.agent_name)
        check_observation(cfg)
        self.env = make_suite_env(cfg.env, cfg.env.train_suite, t.seed)
        obs_shape = self.env.observation_space.shape
        self.action_dim = int(self.env.action_space.shape[0])
        batch = transition_batch(cfg)
        self.agent = make(cfg.agent_name, obs_shape, self.action_dim, cfg.agent, cfg.speed,
                          batch_size=batch)
        if batch is None:  # its own batch: said once, not silently ignored
            own = getattr(self.agent.config, "batch_size", "its own number")
            note(f"train.batch_size ({t.batch_size}) does not apply to {cfg.agent_name}: it "
                 f"samples {self.agent.samples}, agent.batch_size ({own}) of them")
        self.agent.check_episode_length(self.env.max_agent_steps)
        self.agent.to(self.device)
        self.precision, why = run_precision(cfg, self.agent, self.device)
        pretrain = pretrain_length(
            self.agent, t.seed_updates if t.seed_updates is not None else t.seed_steps,
            t.seed_steps)
        if resume:
            check_precision(self.run_dir, self.precision, why)
        if not self.quiet:
            print(f"alda: precision {self.precision} ({why}); {self.agent.name}'s "
                  f"pre-training phase: {pretrain} updates after {t.seed_steps} "
                  "random-action steps", flush=True)
        self.replay = make_replay(cfg, obs_shape, self.action_dim)
        self.evaluator = Evaluator(cfg.env, t.eval_suites, t.seed, t.eval_workers)
        self.schedule = Schedule.from_config(t)
        self.state = TrainState()
        self.episode = Episode(self.env, self.agent, self.replay)
        self.time_limit_reached = False
        self.checkpoints = RunCheckpoints(cfg, self.run_dir, CheckpointParts(
            self.agent, self.replay, Generators(self.rng, cuda=self.device.type == "cuda"),
            self.state, self.episode), self.quiet)
        if resume:
            self.checkpoints.resume()
        else:  # a new run: room for its replay and checkpoints, then its meta.json
            self.checkpoints.check_disk(self.env.max_agent_steps)
            write_metadata(self.run_dir, cfg, self.device,
                           {"agent": agent_origin(type(self.agent)),
                            "allocator": allocator_state(),  # speed only: same results
                            "precision": self.precision, "precision_reason": why,
                            # meta.json's "cores" holds the thread count
                            "threads_reason": self.threads_why, "pretrain_updates": pretrain})
        self.log = TrainLog(self.run_dir, t.steps, self.state.step, self.quiet)
        if resume:
            self._continue_logs()

    def _continue_logs(self) -> None:
        """After the resume: the evaluation schedule of a run extended past its end, and
        the log rows after the checkpoint dropped (this run writes them again)."""
        s = self.state
        # A run extended past its end (more steps, a later time limit) evaluates on
        # the schedule again: the last step's evaluation left next_eval past the old
        # end (older checkpoints: past train.steps).
        if s.next_eval > s.step:
            s.next_eval = min(s.next_eval, self.schedule.next_eval(s.step))
        self.log.drop_damaged()
        self.log.truncate_after(s.step, s.pretrain_done, evaluated=s.next_eval > s.step)

    # The stop signal received (tests set it to stand in for one): the checkpoints' own.
    _stop_signal = property(lambda self: self.checkpoints.stop_signal,
                            lambda self, signum: setattr(self.checkpoints, "stop_signal", signum))

    def elapsed(self) -> float:
        """Seconds of training wall-clock, summed over resumes."""
        return self.state.seconds()

    # ------------------------------------------------------------ its lifetime
    def __enter__(self) -> Trainer:
        self._held = contextlib.ExitStack()
        self._held.enter_context(self.checkpoints.stop_on_signals())
        return self

    def __exit__(self, *exc: object) -> None:
        held, self._held = self._held, None
        try:
            if held is not None:
                held.close()
        finally:
            self.close()

    def close(self) -> None:
        """Release the run's logs, evaluation environments and directory lock."""
        self.log.close()
        self.evaluator.close()
        self._lock.release()

    # -------------------------------------------------------------------- loop
    def run(self) -> dict[str, Any]:
        """Train to the end of the run, or until stopped; returns what happened:
        {"stopped": whether a signal stopped it, "step": the step reached,
        "time_limit_reached": whether train.time_limit_min ended it, "elapsed_s": its
        training wall-clock}."""
        self.state.started = time.time()
        try:
            with self.checkpoints.stop_on_signals():
                return self._loop()
        finally:
            if self._held is None:
                self.close()
            else:  # the rest stays the `with` block's
                self.log.close()

    def _loop(self) -> dict[str, Any]:
        s, sched = self.state, self.schedule
        if s.step == 0 and sched.evaluate and not self.log.eval_csv.rows:
            self.evaluate(random_policy=True)
        self._start_episode()
        last_checkpoint = s.step
        while s.step < sched.steps:
            self._evaluate_on_schedule()
            # Collect: the action, and at the seed phase's end the pre-training phase.
            action = self._act(self.episode.obs)
            if sched.pretrain_now(s.step) and not self._pretrain(action):
                return self._stop()
            next_obs, reward, terminated, truncated, _ = self.env.step(action)
            # Update: at step t on transitions 0..t-1; the one just made is stored after.
            if not sched.seeding(s.step) and not sched.pretrain_now(s.step):
                self._update()
            episode_over = self._store(action, reward, next_obs, terminated, truncated)
            if sched.log_due(s.step):
                self.log.row(s, self.elapsed())
            # Checkpoints come after the log row and before the next reset, so a resumed
            # run continues exactly where the checkpoint was taken.
            if episode_over and self._time_up():
                break
            if episode_over:
                if sched.checkpoint_due(s.step, last_checkpoint):
                    self.checkpoints.save()
                    last_checkpoint = s.step
                self._start_episode()
            if self.checkpoints.stop_requested:
                return self._stop()
        self._evaluate_last_step()
        if s.step > last_checkpoint or not self.checkpoints.files.paths():
            self.checkpoints.save()
        return self._outcome(stopped=False)

    def _outcome(self, stopped: bool) -> dict[str, Any]:
        return {"stopped": stopped, "step": self.state.step,
                "time_limit_reached": self.time_limit_reached, "elapsed_s": self.elapsed()}

    def _stop(self) -> dict[str, Any]:
        """The run stopped by a signal: its checkpoint (stopped at an episode start, it
        records that the episode's reset frame is stored), and how to resume it."""
        if not self.episode.actions:
            self.episode.reset_frame_stored = self.replay.newest_is_episode_start()
        self.checkpoints.stop()
        return self._outcome(stopped=True)

    def _save_in_phase(self) -> None:
        """A checkpoint inside the pre-training phase: it resumes in the phase, as a stop
        does, so it records whether the newest stored frame is this episode's reset frame;
        the flag is only the checkpoint's: this process goes on with its episode."""
        episode = self.episode
        kept, episode.reset_frame_stored = (episode.reset_frame_stored,
                                            self.replay.newest_is_episode_start())
        self.checkpoints.save()
        episode.reset_frame_stored = kept

    # ------------------------------------------------------------- the phases
    def _start_episode(self) -> np.ndarray:
        """The next episode from its seeded reset (first thing after a resume inside an
        episode: that episode, replayed to where the checkpoint was taken)."""
        return self.episode.start(episode_seed(self.cfg.train.seed, self.state.episode))

    def _act(self, obs: np.ndarray) -> np.ndarray:
        s = self.state
        if s.pending_action is not None:  # resumed inside the pre-training phase
            return np.asarray(s.pending_action, dtype=np.float32)
        if self.schedule.seeding(s.step):
            return self.rng.uniform(-1.0, 1.0, self.action_dim).astype(np.float32)
        return self.agent.act(obs, sample=True)

    def _store(self, action: np.ndarray, reward: float, next_obs: np.ndarray,
               terminated: bool, truncated: bool) -> bool:
        """The transition into the replay and the counters; True at an episode's end."""
        s = self.state
        self.replay.add(action, reward, next_obs, terminated)
        s.step += 1
        self.episode.step(action, reward, next_obs)
        episode_over = terminated or truncated
        if episode_over:
            s.episode += 1
            self.log.episode(s, self.episode.end())
        return episode_over

    def _update(self) -> None:
        s = self.state
        metrics = self.agent.update(self.replay, s.step)
        s.updates += self.agent.updates_at(s.step)
        check_metrics(metrics, s.step, s.updates, self.checkpoints.dir, self.run_dir)
        self.log.add(s, metrics)

    def _pretrain(self, action: np.ndarray) -> bool:
        """The agent's pre-training phase, at the step the seed phase ends, before that
        step's environment step. Logged on its own, stoppable after any update (the
        checkpoint records how far it got). Returns False when stopped."""
        s, total = self.state, pretrain_length(self.agent, self.schedule.seed_updates,
                                               self.schedule.seed_steps)
        s.pending_action = [float(a) for a in action]
        t0, first, recent = time.time(), s.pretrain_done, s.pretrain_window
        while s.pretrain_done < total:
            metrics = pretrain_update(self.agent, self.replay, s.step, s.pretrain_done)
            s.updates += 1
            s.pretrain_done += 1
            check_metrics(metrics, s.step, s.updates, self.checkpoints.dir, self.run_dir)
            self.log.add(self.state, metrics)  # also in train.csv's window, as any update
            recent.append(metrics)
            if s.pretrain_done % self.cfg.train.log_every == 0 or s.pretrain_done == total:
                rate = (s.pretrain_done - first) / max(time.time() - t0, 1e-9)
                self.log.pretrain_row(s, total, recent, rate, self.elapsed())
                recent.clear()
            if self.checkpoints.stop_requested and s.pretrain_done < total:
                return False
            every = pretrain_checkpoint_every(self.agent)
            if every and s.pretrain_done % every == 0 and s.pretrain_done < total:
                self._save_in_phase()
        s.pending_action = None
        if total == 0:  # no phase: this step has its ordinary update
            self._update()
        return True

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
            kept = episode_state(self.agent)
            results = self.evaluator.evaluate(self.agent, t.eval_episodes, video_dir,
                                              tag=f"step{self.state.step:09d}_",
                                              suites=suites)
            load_episode_state(self.agent, kept)
        self.log.eval_rows(self.state, results, "random" if random_policy else "agent",
                           self.elapsed())
        return results

    def _evaluate_on_schedule(self) -> None:
        s, sched = self.state, self.schedule
        if sched.evaluate and s.step >= s.next_eval:
            due = sched.suites_due(s.step, self.cfg.train.eval_suites, self.cfg.env.train_suite)
            if due:
                self.evaluate(suites=due)
            s.next_eval = sched.next_eval(s.step)

    def _evaluate_last_step(self) -> None:
        """Every run ends with an evaluation of its last step on every suite not just
        evaluated, also when steps is no multiple of eval_every or the time limit hit."""
        s, sched, evaluated = self.state, self.schedule, self.log.evaluated(self.state.step)
        missing = [x for x in self.cfg.train.eval_suites if x not in evaluated]
        if sched.evaluate and missing:
            self.evaluate(suites=missing)
            s.next_eval = sched.next_eval(s.step)  # the next one, should the run be extended

    def _time_up(self) -> bool:
        if not self.schedule.time_up(self.elapsed()):
            return False
        self.time_limit_reached = True
        print(f"alda: time limit of {self.schedule.time_limit_min:g} min reached at step "
              f"{self.state.step}; final evaluation and checkpoint", flush=True)
        return True

__all__ = ["DivergenceError", "Episode", "Schedule", "TrainLog", "TrainState", "Trainer",
           "agent_class", "episode_seed", "make_config", "normalized_config", "resume_config",
           "thread_policy"]
