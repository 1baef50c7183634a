"""A run's checkpoints: what one holds, how it is written with the replay, how a run
resumes from the newest good one, and how a stop signal ends a run with one (the
protocol's "checkpoint" and "resume", docs/reliability.md). The files themselves (atomic
writes, checksums, which ones are kept) are alda/run/checkpoint_files.py's.

A checkpoint holds the parts of a run's state (`CheckpointParts`), each of which saves and
restores itself (`state_dict` / `load_state_dict`, the agent's `train_state` /
`load_train_state`): the networks and optimisers, the random generators, the loop's
counters, the episode in progress and, when `train.save_buffer`, a manifest of the replay's
chunks (alda/run/replay_chunks.py). The resume is exact: at an episode end, inside an
episode (its actions are replayed from its seeded reset and the simulator state checked
bit for bit) and inside the pre-training phase (the phase goes on at its next update, with
the action of the step it runs in).
"""

from __future__ import annotations

import contextlib
import errno
import shutil
import signal
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from alda.agents import agent_origin, ensure_from_record
from alda.agents.base import Agent
from alda.config import Config, to_dict
from alda.errors import AldaError, resume_command
from alda.replay import ReplayBuffer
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

LOGS = ("train.csv", "eval.csv", "pretrain.csv")  # what a resume truncates to its step


class ForeignCheckpoint(AldaError):
    """A checkpoint of another run (its agent or config is not the run's); `refusal` is
    the error where every checkpoint is so (the run's config.yaml was edited)."""

    def __init__(self, why: str, refusal: str):
        super().__init__(why)
        self.refusal = refusal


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


class Stateful(Protocol):
    """A part of a run's state that saves itself into a checkpoint and restores itself
    from one (its own keys of the checkpoint's flat dict)."""

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, saved: dict[str, Any]) -> Any: ...


@dataclass
class CheckpointParts:
    """What a checkpoint holds, part by part: the agent's networks and optimisers (its
    `train_state`), the replay (through the run's chunk store, RUN/replay/), the random
    generators (alda/run/rng.py's `Generators`), the loop's counters (its `TrainState`)
    and the episode in progress (its `Episode`)."""

    agent: Agent
    replay: ReplayBuffer
    generators: Stateful
    counters: Stateful
    episode: Stateful


def import_run_agent(run_dir: Path, agent_name: str) -> None:
    """Before a resumed run's agent is built: it must be registered (built in, an entry
    point, or --import) as the class its meta.json records; nothing the run directory
    names is imported (alda/agents/__init__.py, ensure_from_record)."""
    recorded = read_metadata(run_dir).get("agent")
    ensure_from_record({**(recorded if isinstance(recorded, dict) else {}),
                        "agent_name": agent_name}, f"run {run_dir}")


def check_precision(run_dir: Path, precision: str, why: str) -> None:
    """A warning when the run continues in another precision than it started in."""
    started = read_metadata(run_dir).get("precision", precision)
    if started != precision:
        print(f"alda: warning: this run started in {started} and continues in "
              f"{precision} on this machine ({why}); resume with speed.precision="
              f"{started} to keep it", flush=True)


class RunCheckpoints:
    """The checkpoints of the run in `run_dir` (`RUN/checkpoints/`, with the replay's
    chunks in `RUN/replay/`): writing them from `parts`, resuming `parts` from them,
    stopping on SIGTERM or SIGINT."""

    def __init__(self, cfg: Config, run_dir: Path, parts: CheckpointParts,
                 quiet: bool = False):
        self.cfg, self.run_dir, self.parts, self.quiet = cfg, Path(run_dir), parts, quiet
        self.files = CheckpointDir(self.run_dir / "checkpoints", cfg.train.keep_checkpoints)
        self.replay_store = ReplayStore(self.run_dir / "replay")
        self.stop_signal: int | None = None  # the signal received (or a test's stand-in)

    @property
    def dir(self) -> Path:
        return self.files.dir

    # ---------------------------------------------------------------- writing
    def state_dict(self) -> dict[str, Any]:
        """What the checkpoint of this moment holds: which run's it is, then each part's
        own keys (the replay's manifest is added by `save`)."""
        p, cfg = self.parts, self.cfg
        return {"agent_name": cfg.agent_name, **agent_origin(type(p.agent)),
                "config": to_dict(cfg), "obs_shape": list(p.agent.obs_shape),
                "action_dim": p.agent.action_dim, "agent": p.agent.train_state(),
                **p.counters.state_dict(), **p.episode.state_dict(),
                **p.generators.state_dict()}

    def save(self) -> Path:
        """Checkpoint the run: the replay's new chunk and manifest first, then the
        checkpoint file, which only exists once everything it lists is complete."""
        state = self.state_dict()
        step = state["step"]
        check_parameters(self.parts.agent, step)
        path = self.files.dir / f"step_{step:09d}.pt"
        chunks_before = list(self.replay_store.chunks)
        try:
            if self.cfg.train.save_buffer:
                state["replay_manifest"] = self._save_replay(path)
            saved = self.files.save(step, state)
        except OSError as exc:
            if exc.errno != errno.ENOSPC:
                raise
            self.replay_store.chunks = chunks_before
            raise self._disk_full(step) from None
        self.replay_store.collect_garbage(self.files.manifests())
        return saved

    def _save_replay(self, path: Path) -> dict[str, str]:
        """The replay's part of the checkpoint at `path`: its new chunks and the manifest
        listing them (beside the checkpoint), by name and checksum."""
        manifest = self.replay_store.sync(self.parts.replay)
        manifest_path = path.with_name(path.stem + ".replay.json")
        self.files.dir.mkdir(parents=True, exist_ok=True)
        return {"file": manifest_path.name, "sha256": write_manifest(manifest_path, manifest)}

    def check_disk(self, episode_steps: int) -> None:
        """Before a new run: room for its replay and its kept checkpoints (a checkpoint
        every `checkpoint_every` steps at the next episode end, `episode_steps` long), or
        AldaError saying how much is missing (alda/run/directory.py)."""
        t, replay = self.cfg.train, self.parts.replay
        model_bytes = sum(p.numel() * 4 for p in self.parts.agent.parameters()) * 3  # + Adam
        interval = min(t.checkpoint_every + episode_steps, replay.capacity)
        check_disk(self.run_dir, replay.planned_bytes(), model_bytes,
                   t.keep_checkpoints, t.save_buffer,
                   int(interval * replay.bytes_per_transition()))

    def _disk_full(self, step: int) -> AldaError:
        """Clean up the partial checkpoint and say how much space the next one needs."""
        replay, run_dir = self.parts.replay, self.run_dir
        self.files.remove_temporary()
        self.replay_store.collect_garbage(self.files.manifests())
        done = self.replay_store.chunks[-1]["end"] if self.replay_store.chunks else 0
        new_frames = max(replay.total - max(done - 1, 0), 0)
        kept = self.files.paths()
        model = kept[-1].stat().st_size if kept else sum(
            p.numel() * 4 * 3 for p in self.parts.agent.parameters())
        need = int(new_frames * replay.bytes_per_transition() + model)
        free = shutil.disk_usage(run_dir).free
        previous = (f"the previous checkpoint ({kept[-1].name}) is intact" if kept
                    else "no earlier checkpoint exists")
        return AldaError(
            f"disk full while writing the checkpoint of step {step} in {run_dir}: it "
            f"needs about {need / 1e6:.1f} MB and {free / 1e6:.1f} MB are free; {previous}. "
            f"Free some space, then: {resume_command(run_dir)}")

    # --------------------------------------------------------------- resuming
    def resume(self) -> None:
        """Load the newest good checkpoint into the parts (AldaError when none is
        readable or it is another run's)."""
        p = self.parts
        # Its agent and config checked as this run's, its replay verified (_newest_usable).
        path, saved = self._newest_usable()
        ensure_from_record(saved, f"checkpoint {path}")  # the class it recorded
        self._check_resumed_config(path, saved)
        self._load_agent(saved["agent"])
        # The counters take the checkpoint's values (an older checkpoint may lack some,
        # which keep their defaults).
        p.counters.load_state_dict(saved)
        for note in p.generators.load_state_dict(saved):
            print(f"alda: note: {note}")
        if not self._load_replay(path, saved):  # no reset frame in an empty replay
            saved = {**saved, "obs_in_replay": False}
        p.episode.load_state_dict(saved)
        # What a process killed mid-write left behind: temporary files, chunks no
        # checkpoint lists.
        self.files.remove_temporary()
        self.replay_store.collect_garbage(self.files.manifests())
        if not self.quiet:
            actions = saved.get("episode_actions") or []
            where = f", {len(actions)} steps into the episode" if actions else ""
            print(f"alda: resumed from {path} at step {saved['step']}, episode "
                  f"{saved.get('episode', 0)}{where}")

    def _load_agent(self, train_state: dict[str, Any]) -> None:
        """The agent's networks and optimisers from the checkpoint. The optimisers'
        learning rates are the config's (a resume may lower one), not those saved with
        their state; unchanged, they are the same numbers."""
        agent = self.parts.agent
        rates = {k: [g["lr"] for g in o.param_groups] for k, o in agent.optimizers().items()}
        agent.load_train_state(train_state)
        for k, o in agent.optimizers().items():
            for group, lr in zip(o.param_groups, rates[k]):
                group["lr"] = lr

    def _load_replay(self, path: Path, saved: dict[str, Any]) -> bool:
        """The replay from the checkpoint's chunks (or an old checkpoint's whole copy);
        False where a run past its seed phase has none saved and goes on with an empty
        replay."""
        buffer_dir = path.with_suffix(".buffer")
        if "replay_manifest" in saved:
            self.replay_store.load(self._replay_manifest(path, saved), self.parts.replay)
        elif buffer_dir.is_dir():  # a checkpoint from before incremental chunks
            self.parts.replay.load(buffer_dir)
        elif saved["step"] > self.cfg.train.seed_steps:
            print(f"alda: warning: {path} has no saved replay buffer; continuing with an empty "
                  "one (train.save_buffer was false), so this run is not an exact resume")
            return False
        return True

    def _newest_usable(self) -> tuple[Path, dict[str, Any]]:
        """The newest checkpoint that verifies, is this run's (its agent and config),
        has its replay intact and comes before any damaged row of the logs (an earlier
        checkpoint writes such a row again); each one passed over is named with its own
        reason. Where no checkpoint precedes the damaged rows: the newest otherwise good
        one, saying which rows are lost."""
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
            raise AldaError(f"cannot resume {self.run_dir}: no readable checkpoint in "
                            f"{self.files.dir} ({why})")
        return found

    def _check_identity(self, path: Path, saved: dict[str, Any]) -> None:
        """A checkpoint of this run: its agent and its config are the run's, except for
        the keys a resume may change (ForeignCheckpoint otherwise)."""
        config = self.run_dir / "config.yaml"
        agent = saved.get("agent_name")
        if agent != self.cfg.agent_name:
            raise ForeignCheckpoint(
                f"it is a checkpoint of another agent ({agent!r}; this run's is "
                f"{self.cfg.agent_name!r}): another run's, or {config} was edited",
                f"checkpoint {path} is for agent {agent!r}, config says "
                f"{self.cfg.agent_name!r}")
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
        changes = changed_keys(recorded, normalized_config(to_dict(self.cfg)))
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
            path = self.run_dir / name
            if path.exists():
                out += [(name, d) for d in CSVLog(path).damaged]
        return out

    def _damaged_rows_needed(self, damage: list[tuple[str, DamagedRow]],
                             saved: dict[str, Any]) -> list[str]:
        """The damaged rows that a resume from `saved` would keep as they are (they lie
        at or before its step), described for a message."""
        return [f"{name} line {d.line} ({d.where()}: {d.why})"
                for name, d in damage if _kept(name, d, saved)]

    def _check_resumed_config(self, path: Path, saved: dict[str, Any]) -> None:
        """Of the checkpoint chosen (its config is the run's, `_check_identity`): a budget
        below the step reached is refused; an allowed change is recorded in the run."""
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

    def stop(self) -> Path:
        """The run stopped by a signal: its checkpoint, and how to resume it."""
        path = self.save()
        print(f"alda: checkpoint written to {path}; resume with:\n"
              f"  {resume_command(self.run_dir)}", flush=True)
        return path
