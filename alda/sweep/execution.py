"""What one grid point runs in its Ray task (execute_run): its lease, a new run or the
resume of an unfinished one, its console log, the driver's stop request, and a full disk
told apart from a failure.

Ray pickles execute_run by its module path (alda.sweep.execution), which each worker
imports; the modules of the sweep's `imports:` it imports itself.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shlex
import shutil
import signal
import socket
import threading
import time
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from alda.agents import import_agent_modules
from alda.config import to_dict
from alda.errors import AldaError
from alda.perf.runtime import tune_allocator
from alda.run.directory import COMMAND_ENV, RUN_LOCK
from alda.run.lease import Lease, LeaseWriteError
from alda.run.loop import Trainer, make_config, resume_config
from alda.run.summary import finish_run
from alda.sweep.root import config_mismatch, run_state
from alda.sweep.spec import as_written


def stop_file(root: Path, name: str) -> Path:
    """The file by which a sweep's driver asks the run `name` to checkpoint and stop."""
    return root / ".leases" / f"{name}.stop"


@contextlib.contextmanager
def stops_when_asked(trainer: Any, path: Path, every_s: float = 1.0) -> Iterator[None]:
    """While inside: once `path` exists, the trainer stops at the end of its step with a
    checkpoint, as on SIGTERM. A thread, not a signal: a run that got the terminal's Ctrl-C
    as well as its driver's request must not take the two for the 'stop at once' pair."""
    done = threading.Event()

    def watch() -> None:
        while not done.wait(every_s):
            if path.exists():
                trainer.checkpoints.request_stop(
                    signal.SIGTERM, "the sweep's driver asked this run to stop")
                return

    watcher = threading.Thread(target=watch, name="alda-sweep-stop", daemon=True)
    watcher.start()
    try:
        yield
    finally:
        done.set()
        watcher.join()


# Ray's own default niceness for its workers (its raylet's worker_niceness), and the
# environment variable that sets it where a raylet starts (alda/sweep/driver.py).
RAY_WORKER_NICENESS = 15
WORKER_NICENESS_ENV = "RAY_worker_niceness"


def thread_niceness() -> int:
    """The calling thread's niceness (on Linux each thread has its own, and a Ray
    worker's main thread runs the grid point's training)."""
    return os.getpriority(os.PRIO_PROCESS, 0)


def niceness_warning(niceness: int) -> str | None:
    """A line for a run's log when its thread runs at Ray's default worker niceness or
    above: beside any other busy process it then gets a fraction of its core."""
    if niceness < RAY_WORKER_NICENESS:
        return None
    return (f"alda: warning: this run's thread is at nice {niceness}, Ray's default for "
            f"its workers (+{RAY_WORKER_NICENESS}): beside other busy processes it gets a "
            f"fraction of a core. Start each node's Ray with {WORKER_NICENESS_ENV}=0 in "
            "its environment (alda sweep does so for the local Ray instance it starts)")


def execute_run(root: str, spec: dict[str, Any]) -> dict[str, Any]:
    """Run one grid point to its end, in this process: a new run, or `--resume` of an
    unfinished one. Returns {"status": done | busy | stopped | mismatch | disk full},
    mismatch with "differences" (config_mismatch: the directory at the grid point's path
    holds a run of another config, left untouched), disk full with "error" (the root's
    disk is full: the driver stops the sweep); raises when training fails (the driver
    retries)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    tune_allocator()
    import_agent_modules(spec.get("imports", []))  # this worker may be on another node
    root_dir, name = Path(root), spec["name"]
    try:
        lease = Lease.acquire(root_dir / ".leases" / f"{name}.json")
    except LeaseWriteError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return {"status": "disk full", "error": str(exc)}
        raise
    if lease is None:
        return {"status": "busy"}
    if stop_file(root_dir, name).exists():  # queued when its driver was stopped
        lease.release()
        return {"status": "stopped"}
    run = root_dir / name
    held = Lease.holder(run / RUN_LOCK)
    if held is not None and (held.get("host"), held.get("pid")) != (socket.gethostname(),
                                                                   os.getpid()):
        # The run's own lock outlives its sweep lease by up to a heartbeat (a lost node's
        # process), or `alda train --resume` holds it: busy, not a failed attempt.
        lease.release()
        return {"status": "busy"}
    # meta.json's command: what this grid point is, not the Ray worker's own argv
    os.environ[COMMAND_ENV] = (f"alda sweep grid point {name} of {root_dir}: "
                               + shlex.join(["alda", "train", "--config", spec["preset"],
                                             "--out", str(run), *spec["overrides"]]))
    log = root_dir / ".logs" / f"{name}.log"
    logged = False
    try:
        log.parent.mkdir(parents=True, exist_ok=True)
        cfg = make_config(spec["preset"], spec["overrides"])
        differences = config_mismatch(run, as_written(to_dict(cfg)))
        if differences:
            return {"status": "mismatch", "differences": differences}
        state = run_state(run)
        if state == "done":
            return {"status": "done"}
        with _RunLog(log) as out, contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(out):
            niceness = thread_niceness()
            print(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {state} run on "
                  f"{socket.gethostname()} pid {os.getpid()} nice {niceness}", flush=True)
            warning = niceness_warning(niceness)
            if warning:
                print(warning, flush=True)
            try:
                if state == "resumable":
                    trainer = Trainer(resume_config(run), run, resume=True)
                else:
                    if state == "aborted":  # killed before its first checkpoint: kept aside
                        aside = root_dir / ".aborted" / (
                            f"{name}-{time.strftime('%Y%m%d-%H%M%S')}")
                        aside.parent.mkdir(parents=True, exist_ok=True)
                        shutil.move(str(run), str(aside))
                        print(f"moved the unfinished attempt without a checkpoint to {aside}")
                    trainer = Trainer(cfg, run)
                with trainer, stops_when_asked(trainer, stop_file(root_dir, name)):
                    result = trainer.run()
                    if not result["stopped"]:
                        finish_run(trainer.cfg, run, result, trainer.agent, trainer.env,
                                   trainer.evaluator)
            except Exception as exc:  # into the run's log, for the driver's report
                print(f"alda: error: {type(exc).__name__}: {exc}", flush=True)
                logged = True  # not again below
                raise
        return {"status": "stopped" if result.get("stopped") else "done"}
    except Exception as exc:
        full = disk_full_error(exc)
        if full is None:
            if not logged:  # the task failed before its run could say why
                with contextlib.suppress(Exception), _RunLog(log) as out:
                    out.write(f"*** {time.strftime('%Y-%m-%d %H:%M:%S')} the task on "
                              f"{socket.gethostname()} pid {os.getpid()} failed:\n"
                              + "".join(traceback.format_exception(
                                  type(exc), exc, exc.__traceback__)))
            raise
        return {"status": "disk full", "error": full}  # the driver stops the sweep
    finally:
        lease.release()


class _RunLog:
    """A run's console log (`ROOT/.logs/<run>.log`, appended to) that a full disk does not
    end: what cannot be written is dropped, so the run reaches its own writes, whose
    failure keeps its last checkpoint and says so (alda/run/checkpoints.py)."""

    def __init__(self, path: Path) -> None:
        self.file = open(path, "a", buffering=1)  # closed by __exit__

    def write(self, text: str) -> int:
        with contextlib.suppress(OSError):
            self.file.write(text)
        return len(text)

    def flush(self) -> None:
        with contextlib.suppress(OSError):
            self.file.flush()

    def __getattr__(self, attr: str) -> Any:  # isatty, fileno, encoding: the file's
        if attr == "file":  # not opened
            raise AttributeError(attr)
        return getattr(self.file, attr)

    def __enter__(self) -> _RunLog:
        return self

    def __exit__(self, *exc: object) -> None:
        with contextlib.suppress(OSError):
            self.file.close()


DISK_FULL = re.compile(r"disk full|disk is full|not enough disk", re.IGNORECASE)


def disk_full_error(exc: BaseException | None) -> str | None:
    """The message of a full disk (or quota) that `exc`, or an error it arose from, is,
    or None: an OSError ENOSPC/EDQUOT, or alda's own one-line errors about the disk (a
    checkpoint or CSV row that could not be written, a run refused for want of space)."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return f"{exc.strerror or 'disk full'}: {exc.filename or exc}"
        if isinstance(exc, AldaError) and DISK_FULL.search(str(exc)):
            return str(exc).strip().splitlines()[0]
        exc = exc.__cause__ or exc.__context__
    return None


def describe_disk(path: Path) -> str:
    """'the filesystem DEVICE (TYPE) mounted at MOUNT, F MB of T MB free' holding `path`."""
    where = Path(os.path.abspath(path))
    while not where.exists() and where != where.parent:
        where = where.parent
    mount = where
    while not os.path.ismount(mount) and mount != mount.parent:
        mount = mount.parent
    device = kind = "?"
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/mounts").read_text().splitlines():
            fields = line.split()
            if len(fields) > 2 and fields[1] == str(mount):
                device, kind = fields[0], fields[2]  # the last mount there is the one seen
    try:
        usage = shutil.disk_usage(where)
        space = f"{usage.free / 1e6:.1f} MB of {usage.total / 1e6:.1f} MB free"
    except OSError as exc:
        space = f"its free space unknown ({exc.strerror or exc})"
    name = device if device == kind else f"{device} ({kind})"
    return f"the filesystem {name} mounted at {mount}, {space}"
