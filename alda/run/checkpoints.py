"""A run's checkpoints: what one holds, how it is written with the replay, how a run
resumes from the newest good one, and how a stop signal ends a run with one (the
protocol's "checkpoint" and "resume", docs/reliability.md). The files themselves (atomic
writes, checksums, which ones are kept) are alda/run/checkpoint_files.py's.

A checkpoint holds the networks, the optimisers, the random generators, the loop's
`TrainState` and, when `train.save_buffer`, a manifest of the replay's chunks
(alda/run/replay_chunks.py). The resume is exact: at an episode end, inside an episode (its
actions are replayed from its seeded reset and the simulator state checked bit for bit)
and inside the pre-training phase (the phase goes on at its next update, with the action
of the step it runs in).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import shutil
import signal
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from alda.agents import agent_origin, ensure_from_record
from alda.config import to_dict
from alda.errors import AldaError, resume_command
from alda.run import rng
from alda.run.checkpoint_files import CheckpointDir
from alda.run.directory import (
    changed_keys,
    check_disk,
    normalized_config,
    read_metadata,
    record_resume,
    resume_overridable,
)
from alda.run.divergence import check_parameters
from alda.run.logs import CSVLog, DamagedRow
from alda.run.replay_chunks import ReplayStore, read_manifest, write_manifest

if TYPE_CHECKING:
    from alda.run.loop import Trainer, TrainLog

LOGS = ("train.csv", "eval.csv", "pretrain.csv")  # what a resume truncates to its step


class ForeignCheckpoint(AldaError):
    """A checkpoint of another run (its agent or config is not the run's); `refusal` is
    the error where every checkpoint is so (the run's config.yaml was edited)."""

    def __init__(self, why: str, refusal: str):
        super().__init__(why)
        self.refusal = refusal


def _describe_step(d: DamagedRow) -> str:
    step = d.step()
    return f"the row of step {step}" if step is not None else f"a row after step {d.after}"


def _kept(name: str, d: DamagedRow, saved: dict[str, Any]) -> bool:
    """Whether a resume from `saved` keeps the damaged row `d` of log `name` as written
    (TrainLog.truncate_after, alda/run/loop.py): the checkpoint holds its step. A row whose
    step is not whole is taken at the earliest step it can have."""
    last = int(saved["step"])
    step = d.step()
    if name == "train.csv":  # one row per logged step
        return (step if step is not None else d.after + 1) <= last
    if name == "eval.csv":  # the evaluation at the checkpoint's step is kept when done
        evaluated = saved.get("next_eval", 0) > last
        return (step if step is not None else d.after) <= (last if evaluated else last - 1)
    # pretrain.csv: the rows of the phase up to the checkpoint's update
    step = step if step is not None else d.after
    update = _int_or_none(d.known.get("update"))
    return step < last or (step == last and (
        update is None or update <= int(saved.get("pretrain_done", 0))))


def _int_or_none(value: Any) -> int | None:
    try:
        return int(float(value))
    except (TypeError, ValueError, OverflowError):
        return None


@contextlib.contextmanager
def handling_stop_signals(handler: Callable[[int, Any], None]) -> Iterator[None]:
    """While inside: `handler` receives SIGTERM and SIGINT, then the old handlers are back.
    Only the main thread may set handlers; elsewhere this does nothing."""
    in_main = threading.current_thread() is threading.main_thread()
    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)} \
        if in_main else {}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


class RunCheckpoints:
    """The checkpoints of `trainer`'s run (`RUN/checkpoints/`, with the replay's chunks in
    `RUN/replay/`): writing them, resuming from them, stopping on SIGTERM or SIGINT.
    Reads the trainer's config, agent, environment, replay, random generator and state."""

    def __init__(self, trainer: Trainer):
        t = trainer.cfg.train
        self.trainer = trainer
        self.files = CheckpointDir(trainer.run_dir / "checkpoints", t.keep_checkpoints)
        self.replay_store = ReplayStore(trainer.run_dir / "replay")
        self.stop_signal: int | None = None  # the signal received (or a test's stand-in)
        self._saved_episode: dict[str, Any] | None = None  # resuming inside an episode

    @property
    def dir(self) -> Path:
        return self.files.dir

    # ---------------------------------------------------------------- writing
    def state_dict(self) -> dict[str, Any]:
        """What the checkpoint of this moment holds."""
        tr = self.trainer
        state = {"agent_name": tr.cfg.agent_name, **agent_origin(type(tr.agent)),
                 "config": to_dict(tr.cfg),
                 "obs_shape": list(tr.env.observation_space.shape),
                 "action_dim": tr.action_dim, "agent": tr.agent.train_state(),
                 **{k: v for k, v in dataclasses.asdict(tr.state).items() if k != "elapsed"},
                 "elapsed": tr.elapsed(), **rng.capture(tr.rng)}
        if tr.state.episode_actions:  # mid-episode: what the resume replays and checks
            state["episode_obs"] = torch.from_numpy(np.ascontiguousarray(tr.obs))
            state["simulator_state"] = torch.from_numpy(tr.env.simulator_state())
            state["agent_episode"] = tr.agent.episode_state()
        return state

    def save(self) -> Path:
        """Checkpoint the run: the replay's new chunk and manifest first, then the
        checkpoint file, which only exists once everything it lists is complete."""
        tr = self.trainer
        check_parameters(tr.agent, tr.state.step)
        step = tr.state.step
        path = self.files.dir / f"step_{step:09d}.pt"
        state = self.state_dict()
        chunks_before = list(self.replay_store.chunks)
        try:
            if tr.cfg.train.save_buffer:
                manifest = self.replay_store.sync(tr.replay)
                manifest_path = path.with_name(path.stem + ".replay.json")
                self.files.dir.mkdir(parents=True, exist_ok=True)
                state["replay_manifest"] = {"file": manifest_path.name,
                                            "sha256": write_manifest(manifest_path, manifest)}
            saved = self.files.save(step, state)
        except OSError as exc:
            if exc.errno != errno.ENOSPC:
                raise
            self.replay_store.chunks = chunks_before
            raise self._disk_full(step) from None
        self.replay_store.collect_garbage(self.files.manifests())
        return saved

    def check_disk(self) -> None:
        """Before a new run: room for its replay and its kept checkpoints, or AldaError
        saying how much is missing (alda/run/directory.py)."""
        tr, t = self.trainer, self.trainer.cfg.train
        model_bytes = sum(p.numel() * 4 for p in tr.agent.parameters()) * 3  # + Adam
        interval = min(t.checkpoint_every + tr.env.max_agent_steps, tr.replay.capacity)
        check_disk(tr.run_dir, tr.replay.planned_bytes(), model_bytes,
                   t.keep_checkpoints, t.save_buffer,
                   int(interval * tr.replay.bytes_per_transition()))

    def save_in_phase(self) -> Path:
        """A checkpoint inside the pre-training phase: it resumes in the phase, as a stop
        does, so it records whether the newest stored frame is this episode's reset frame;
        the flag is only the checkpoint's: this process goes on with its episode."""
        s, replay = self.trainer.state, self.trainer.replay
        kept, s.obs_in_replay = s.obs_in_replay, replay.newest_is_episode_start()
        path = self.save()
        s.obs_in_replay = kept
        return path

    def _disk_full(self, step: int) -> AldaError:
        """Clean up the partial checkpoint and say how much space the next one needs."""
        tr = self.trainer
        self.files.remove_temporary()
        self.replay_store.collect_garbage(self.files.manifests())
        done = self.replay_store.chunks[-1]["end"] if self.replay_store.chunks else 0
        new_frames = max(tr.replay.total - max(done - 1, 0), 0)
        kept = self.files.paths()
        model = kept[-1].stat().st_size if kept else sum(
            p.numel() * 4 * 3 for p in tr.agent.parameters())
        need = int(new_frames * tr.replay.bytes_per_transition() + model)
        free = shutil.disk_usage(tr.run_dir).free
        previous = (f"the previous checkpoint ({kept[-1].name}) is intact" if kept
                    else "no earlier checkpoint exists")
        return AldaError(
            f"disk full while writing the checkpoint of step {step} in {tr.run_dir}: it "
            f"needs about {need / 1e6:.1f} MB and {free / 1e6:.1f} MB are free; {previous}. "
            f"Free some space, then: {resume_command(tr.run_dir)}")

    # --------------------------------------------------------------- resuming
    def import_agent(self) -> None:
        """Before the agent is built: the run's agent must be registered (built in, an
        entry point, or --import) as the class its meta.json records; nothing the run
        directory names is imported (alda/agents/__init__.py, ensure_from_record)."""
        tr = self.trainer
        recorded = read_metadata(tr.run_dir).get("agent")
        ensure_from_record({**(recorded if isinstance(recorded, dict) else {}),
                            "agent_name": tr.cfg.agent_name}, f"run {tr.run_dir}")

    def check_precision(self, precision: str, why: str) -> None:
        """A warning when the run continues in another precision than it started in."""
        started = read_metadata(self.trainer.run_dir).get("precision", precision)
        if started != precision:
            print(f"alda: warning: this run started in {started} and continues in "
                  f"{precision} on this machine ({why}); resume with speed.precision="
                  f"{started} to keep it", flush=True)

    def resume(self) -> None:
        """Load the newest good checkpoint into the trainer's agent, state, random
        generator and replay (AldaError when none is readable or it is another run's)."""
        tr = self.trainer
        # Its agent and config checked as this run's, its replay verified (_newest_usable).
        path, saved = self._newest_usable()
        ensure_from_record(saved, f"checkpoint {path}")  # the class it recorded
        self._check_resumed_config(path, saved)
        self._load_agent(saved["agent"])
        # A new run's state with the checkpoint's values (an older checkpoint may lack
        # some, which keep their defaults).
        fields = [f.name for f in dataclasses.fields(tr.state)]
        tr.state = dataclasses.replace(tr.state, **{k: saved[k] for k in fields if k in saved})
        for note in rng.restore(saved, tr.rng, cuda=tr.device.type == "cuda"):
            print(f"alda: note: {note}")
        self._load_replay(path, saved)
        # What a process killed mid-write left behind: temporary files, chunks no
        # checkpoint lists.
        self.files.remove_temporary()
        self.replay_store.collect_garbage(self.files.manifests())
        self._saved_episode = saved if tr.state.episode_actions else None
        if not tr.quiet:
            where = (f", {len(tr.state.episode_actions)} steps into the episode"
                     if tr.state.episode_actions else "")
            print(f"alda: resumed from {path} at step {tr.state.step}, episode "
                  f"{tr.state.episode}{where}")

    def _load_agent(self, train_state: dict[str, Any]) -> None:
        """The agent's networks and optimisers from the checkpoint. The optimisers'
        learning rates are the config's (a resume may lower one), not those saved with
        their state; unchanged, they are the same numbers."""
        agent = self.trainer.agent
        rates = {k: [g["lr"] for g in o.param_groups] for k, o in agent.optimizers().items()}
        agent.load_train_state(train_state)
        for k, o in agent.optimizers().items():
            for group, lr in zip(o.param_groups, rates[k]):
                group["lr"] = lr

    def _load_replay(self, path: Path, saved: dict[str, Any]) -> None:
        tr = self.trainer
        buffer_dir = path.with_suffix(".buffer")
        if "replay_manifest" in saved:
            self.replay_store.load(self._replay_manifest(path, saved), tr.replay)
        elif buffer_dir.is_dir():  # a checkpoint from before incremental chunks
            tr.replay.load(buffer_dir)
        elif tr.state.step > tr.cfg.train.seed_steps:
            print(f"alda: warning: {path} has no saved replay buffer; continuing with an empty "
                  "one (train.save_buffer was false), so this run is not an exact resume")
            tr.state.obs_in_replay = False

    def _newest_usable(self) -> tuple[Path, dict[str, Any]]:
        """The newest checkpoint that verifies, is this run's (its agent and config),
        has its replay intact and comes before any damaged row of the logs (an earlier
        checkpoint writes such a row again); each one passed over is named with its own
        reason. Where no checkpoint precedes the damaged rows: the newest otherwise good
        one, saying which rows are lost."""
        tr = self.trainer
        damage = self._log_damage()
        foreign: list[ForeignCheckpoint] = []
        after_damage: list[tuple[Path, dict[str, Any], list[str]]] = []

        def check(path: Path, saved: dict[str, Any]) -> None:
            try:
                self._check_identity(path, saved)
            except ForeignCheckpoint as exc:
                foreign.append(exc)
                raise
            self._replay_manifest(path, saved)
            needed = self._damaged_rows_needed(damage, saved)
            if needed:
                after_damage.append((path, saved, needed))
                raise AldaError(f"it holds the step of {'; '.join(needed)}; an earlier "
                                "checkpoint writes that row again")

        # Read onto the CPU whatever device wrote it; the agent copies each tensor into its
        # parameter's device (alda/run/rng.py).
        found = self.files.latest_good("cpu", check=check)
        if found is None and after_damage:
            path, saved, needed = after_damage[0]
            print(f"alda: warning: no checkpoint comes before the damaged log rows; "
                  f"resuming from {path.name} after all: {'; '.join(needed)} is dropped "
                  "and not written again (lost)", flush=True)
            found = path, saved
        if found is None:
            if foreign and len(foreign) == len(self.files.skipped):
                raise AldaError(foreign[0].refusal)  # config.yaml (or its agent) edited
            why = "; ".join(self.files.skipped) or "none was written"
            raise AldaError(f"cannot resume {tr.run_dir}: no readable checkpoint in "
                            f"{self.files.dir} ({why})")
        return found

    def _check_identity(self, path: Path, saved: dict[str, Any]) -> None:
        """A checkpoint of this run: its agent and its config are the run's, except for
        the keys a resume may change (ForeignCheckpoint otherwise)."""
        tr = self.trainer
        config = tr.run_dir / "config.yaml"
        agent = saved.get("agent_name")
        if agent != tr.cfg.agent_name:
            raise ForeignCheckpoint(
                f"it is a checkpoint of another agent ({agent!r}; this run's is "
                f"{tr.cfg.agent_name!r}): another run's, or {config} was edited",
                f"checkpoint {path} is for agent {agent!r}, config says "
                f"{tr.cfg.agent_name!r}")
        try:
            recorded = normalized_config(saved["config"])
        except AldaError as exc:
            raise ForeignCheckpoint(f"its config is not this alda's ({exc})",
                                    f"checkpoint {path}'s config is not this alda's "
                                    f"({exc})") from None
        except (TypeError, ValueError, KeyError, AttributeError) as exc:
            raise ForeignCheckpoint(f"its config cannot be read ({type(exc).__name__}: "
                                    f"{exc})", f"checkpoint {path}'s config cannot be read "
                                    f"({type(exc).__name__}: {exc})") from None
        changes = changed_keys(recorded, normalized_config(to_dict(tr.cfg)))
        refused = {k: v for k, v in changes.items() if not resume_overridable(k)}
        if refused:
            shown = "; ".join(f"{k}: {a!r} in the checkpoint, {b!r} now"
                              for k, (a, b) in refused.items())
            raise ForeignCheckpoint(
                f"it was trained with another config than {config} ({shown}): another "
                "run's checkpoint, or config.yaml was edited",
                f"{config} differs from the config {path.name} was trained with "
                f"({shown}); a run's settings cannot change under it: restore "
                "config.yaml, or start a new run with --out")

    def _log_damage(self) -> list[tuple[str, DamagedRow]]:
        """The damaged rows of the run's logs (a row cut off by a kill or a truncated
        copy, rows glued together), by file."""
        out = []
        for name in LOGS:
            path = self.trainer.run_dir / name
            if path.exists():
                out += [(name, d) for d in CSVLog(path).damaged]
        return out

    def _damaged_rows_needed(self, damage: list[tuple[str, DamagedRow]],
                             saved: dict[str, Any]) -> list[str]:
        """The damaged rows that a resume from `saved` would keep as they are (they lie
        at or before its step), described for a message."""
        return [f"{name} line {d.line} ({_describe_step(d)}: {d.why})"
                for name, d in damage if _kept(name, d, saved)]

    def _check_resumed_config(self, path: Path, saved: dict[str, Any]) -> None:
        """Of the checkpoint chosen (its config is the run's, `_check_identity`): a budget
        below the step reached is refused; an allowed change is recorded in the run."""
        tr = self.trainer
        step = int(saved["step"])
        if tr.cfg.train.steps < step:
            raise AldaError(f"train.steps={tr.cfg.train.steps} is below the step this run "
                            f"has reached ({step}, {path.name}); a run is extended, never "
                            f"shortened: give train.steps >= {step}")
        recorded_changes = record_resume(tr.run_dir, tr.cfg, step)
        if recorded_changes and not tr.quiet:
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

    def continue_logs(self, log: TrainLog) -> None:
        """After the resume: the evaluation schedule of a run extended past its end, and
        the log rows after the checkpoint dropped (this run writes them again)."""
        s, schedule = self.trainer.state, self.trainer.schedule
        # A run extended past its end (more steps, a later time limit) evaluates on
        # the schedule again: the last step's evaluation left next_eval past the old
        # end (older checkpoints: past train.steps).
        if s.next_eval > s.step:
            s.next_eval = min(s.next_eval, schedule.next_eval(s.step))
        for csv_log in (log.csv, log.eval_csv, log.pretrain_csv):
            for d in csv_log.damaged:
                print(f"alda: warning: {csv_log.path} line {d.line} is damaged "
                      f"({_describe_step(d)}: {d.why}); dropped, so that every row is "
                      "whole and the next one starts on its own line", flush=True)
        log.truncate_after(s.step, s.pretrain_done, evaluated=s.next_eval > s.step)

    def resumed_episode(self, seed: int) -> np.ndarray | None:
        """First thing after a resume inside an episode: that episode (seeded `seed`)
        replayed to where the checkpoint was taken, its observation; None otherwise."""
        saved, self._saved_episode = self._saved_episode, None
        if saved is None:
            return None
        tr = self.trainer
        obs = saved["episode_obs"].numpy()
        tr.env.restore_episode(seed, np.asarray(tr.state.episode_actions, np.float64), obs)
        tr.agent.reset()
        tr.agent.load_episode_state(saved.get("agent_episode", {}))  # a filter's belief
        expected = saved["simulator_state"].numpy()
        if not np.array_equal(tr.env.simulator_state(), expected):
            print("alda: warning: replaying the episode did not reproduce the simulator "
                  "state bit for bit (another MuJoCo build?); this resume is not exact",
                  flush=True)
        return obs

    def reset_frame_stored(self) -> bool:
        """Whether the replay already holds the reset frame of the episode starting now
        (the run was stopped at an episode start inside the pre-training phase): the
        resume must not store it twice. Asked once per reset; the answer is then False."""
        s = self.trainer.state
        stored, s.obs_in_replay = s.obs_in_replay, False
        return stored

    # --------------------------------------------------------------- stopping
    @contextlib.contextmanager
    def stop_on_signals(self) -> Iterator[None]:
        """While inside: SIGTERM or SIGINT asks the loop to stop at the end of its step
        (`stop_requested`), a second one stops at once (KeyboardInterrupt). Signals reach
        only the main thread (elsewhere, e.g. a Ray task's thread, a stop comes as the
        process's end and the run resumes from its last checkpoint)."""
        with handling_stop_signals(self._on_signal):
            yield

    def _on_signal(self, signum: int, _frame: Any) -> None:
        if self.stop_signal is not None:  # a second signal: stop now
            raise KeyboardInterrupt
        self.request_stop(signum, f"received {signal.Signals(signum).name}")

    def request_stop(self, signum: int, why: str) -> None:
        """Stop at the end of this step, as a signal does (a sweep's driver asks this way,
        so that a signal the run also received is not counted twice)."""
        if self.stop_signal is not None:
            return
        self.stop_signal = signum
        print(f"\nalda: {why}; finishing this step, then checkpointing", flush=True)

    @property
    def stop_requested(self) -> bool:
        return self.stop_signal is not None

    def stop(self) -> dict[str, Any]:
        """The run stopped by a signal: its checkpoint, and how to resume it."""
        tr = self.trainer
        s = tr.state
        if not s.episode_actions:  # stopped at an episode start: its reset frame is stored
            s.obs_in_replay = tr.replay.newest_is_episode_start()
        path = self.save()
        print(f"alda: checkpoint written to {path}; resume with:\n"
              f"  {resume_command(tr.run_dir)}", flush=True)
        return {"stopped": True, "step": s.step}
