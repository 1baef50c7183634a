"""A run's checkpoints: what one holds, how it is written with the replay, how a run
resumes from the newest good one, and how a stop signal ends a run with one (the
protocol's "checkpoint" and "resume", docs/reliability.md). The files themselves (atomic
writes, checksums, which ones are kept) are alda/checkpoint.py's.

A checkpoint holds the networks, the optimisers, the random generators, the loop's
`TrainState` and, when `train.save_buffer`, a manifest of the replay's chunks
(alda/replay_store.py). The resume is exact: at an episode end, inside an episode (its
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

from alda import rng
from alda.agents import agent_origin, ensure_from_record
from alda.checkpoint import CheckpointDir
from alda.config import to_dict
from alda.divergence import check_parameters
from alda.errors import AldaError
from alda.replay_store import ReplayStore, read_manifest, write_manifest
from alda.rundir import (
    changed_keys,
    check_disk,
    normalized_config,
    read_metadata,
    record_resume,
    resume_overridable,
)

if TYPE_CHECKING:
    from alda.train import Trainer, TrainLog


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
        saying how much is missing (alda/rundir.py)."""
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
            f"Free some space, then: alda train --resume {tr.run_dir}")

    # --------------------------------------------------------------- resuming
    def import_agent(self) -> None:
        """Before the agent is built: an agent of another package is imported from the
        module the run recorded (meta.json)."""
        tr = self.trainer
        ensure_from_record({"agent_name": tr.cfg.agent_name,
                            **read_metadata(tr.run_dir).get("agent", {})}, f"run {tr.run_dir}")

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
        # Read onto the CPU whatever device wrote it; the agent copies each tensor into its
        # parameter's device (alda/rng.py).
        found = self.files.latest_good("cpu", check=self._replay_manifest)
        if found is None:
            why = "; ".join(self.files.skipped) or "none was written"
            raise AldaError(f"cannot resume {tr.run_dir}: no readable checkpoint in "
                            f"{self.files.dir} ({why})")
        path, saved = found
        if saved["agent_name"] != tr.cfg.agent_name:
            raise AldaError(f"checkpoint {path} is for agent {saved['agent_name']!r}, "
                            f"config says {tr.cfg.agent_name!r}")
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

    def _check_resumed_config(self, path: Path, saved: dict[str, Any]) -> None:
        """The run's config (config.yaml, plus the --resume overrides) must be the one its
        checkpoint recorded, except for the keys a resume may change; a budget below the
        step reached is refused; an allowed change is recorded in the run."""
        tr = self.trainer
        recorded = normalized_config(saved["config"])
        now = normalized_config(to_dict(tr.cfg))
        changes = changed_keys(recorded, now)
        refused = {k: v for k, v in changes.items() if not resume_overridable(k)}
        if refused:
            shown = "; ".join(f"{k}: {a!r} in the checkpoint, {b!r} now"
                              for k, (a, b) in refused.items())
            raise AldaError(f"{tr.run_dir / 'config.yaml'} differs from the config "
                            f"{path.name} was trained with ({shown}); a run's settings "
                            "cannot change under it: restore config.yaml, or start a new run "
                            "with --out")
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
              f"  alda train --resume {tr.run_dir}", flush=True)
        return {"stopped": True, "step": s.step}
