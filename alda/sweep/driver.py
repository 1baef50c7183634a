"""The driver of `alda sweep SWEEP.yaml --out ROOT`: its checks before Ray starts, its lease
on ROOT, the grid points fanned out as Ray tasks (alda/sweep/execution.py), retries, stops,
the progress table and the summary.

Why Ray tasks and not Ray Tune trials: a run is one long function call that checkpoints
itself and resumes from its own directory; Tune's trial checkpointing, searchers and
schedulers would sit beside the trainer's and only the grid would be used. A task per
run keeps the run directory the one source of truth, and a local Ray instance (the
default) or a cluster (`--address`) run the same code.

Running the command again is safe: finished runs are skipped without being opened for
writing, unfinished ones resume from their checkpoints (`alda train --resume`), and a run
is only started by whoever holds its lease (`ROOT/.leases/<name>.json`: host, pid and a
heartbeat), so a run still alive elsewhere is never started twice while a dead one's
stale lease does not block it. A run that fails is retried up to `max_retries` times,
then reported with its last log lines while the others go on. A directory at a grid
point's path that holds a run of another config is a mismatch, left untouched
(alda/sweep/root.py), and the sweep exits non-zero.

Stopping a sweep: SIGTERM or SIGINT (Ctrl-C) to the driver asks every run it has in flight
to checkpoint at the end of its step (a file `ROOT/.leases/<name>.stop` that the run's task
watches), waits for them, starts nothing more and exits with 3, as a stopped `alda train`;
the same command resumes them. A second signal stops at once (runs resume from their last
periodic checkpoint). A signal to one run's own process stops only that run, and the
driver resumes it (a preempted worker).

On a cluster: a lost node's runs are resubmitted and resume elsewhere once their leases'
heartbeats are stale (alda/run/lease.py: 120 s, ALDA_LEASE_TIMEOUT_S); a second driver of the
same runs on one root is refused, naming the first (`ROOT/.leases/driver.<host>.<pid>.json`,
hold_root; drivers of disjoint --only parts share a root); a full disk under the root
stops the sweep with one line naming the filesystem (the runs keep their last whole
checkpoints) and the same command, once space is freed, finishes it.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import signal
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from alda.errors import AldaError, quoted, shorten
from alda.report import command as report_command
from alda.run.checkpoints import handling_stop_signals
from alda.run.lease import Lease, LeaseWriteError, describe_holder
from alda.run.logs import format_duration
from alda.sweep.execution import (
    DISK_FULL,
    WORKER_NICENESS_ENV,
    describe_disk,
    execute_run,
    stop_file,
)
from alda.sweep.root import check_root, config_mismatch, describe_mismatch, run_state
from alda.sweep.spec import RunSpec, Sweep, load_sweep, select_runs


# ------------------------------------------------------------------------------ progress
def run_progress(run: Path) -> dict[str, Any]:
    """step, steps/s and the latest evaluation per suite, read from the run directory."""
    import csv

    out: dict[str, Any] = {}
    with contextlib.suppress(OSError, ValueError, KeyError, IndexError):
        with open(run / "train.csv", newline="") as f:
            last = list(csv.DictReader(f))[-1]
        out["step"] = int(float(last["step"]))
        out["steps_per_s"] = float(last["steps_per_s"])
    with contextlib.suppress(OSError, ValueError, KeyError):
        with open(run / "eval.csv", newline="") as f:
            evals = {}
            for r in csv.DictReader(f):
                if r["policy"] == "agent":
                    evals[r["suite"]] = float(r["return_mean"])
        out["eval"] = evals
    return out


def last_lines(path: Path, n: int = 10) -> list[str]:
    try:
        return path.read_text(errors="replace").splitlines()[-n:]
    except OSError:
        return []


@dataclass
class Status:
    # queued, running, waiting (alive elsewhere), done, failed, mismatch (the directory
    # at its path holds a run of another config: not counted, resumed or touched), or
    # stopped (the driver was asked to stop: checkpointed, or never started)
    state: str = "queued"
    attempts: int = 0
    error: str = ""
    differences: list[tuple[str, Any, Any]] = field(default_factory=list)


STATES = ("queued", "running", "waiting", "done", "failed", "mismatch", "stopped")


def run_steps(spec: RunSpec) -> int | None:
    """The agent steps a grid point's run is to take (train.steps of its config)."""
    steps = (spec.config.get("train") or {}).get("steps") if spec.config else None
    return steps if isinstance(steps, int) and not isinstance(steps, bool) else None


def remaining_line(rows: list[tuple[str, int | None, float | None, int | None]]) -> str:
    """The sweep's time left, from (state, step, steps/s, total steps) per grid point: the
    steps every unfinished run has left, at the mean pace of the running runs, as many at
    once as run now. An estimate (agents differ in pace, and runs still queued have
    none); empty while nothing runs with a pace."""
    paces = [rate for state, _, rate, _ in rows if state == "running" and rate]
    if not paces:
        return ""
    left = sum(max(0, total - (step or 0)) for state, step, _, total in rows
               if state in ("queued", "running", "stopped", "waiting") and total)
    pace = sum(paces) / len(paces)
    hours = left / (pace * len(paces)) / 3600
    return (f"left: {left:,} agent steps, about {hours:.1f} h at the running runs' mean "
            f"pace ({pace:.2f} steps/s, {len(paces)} at a time; queued runs' own pace "
            "unknown)")


def progress_table(root: Path, sweep: Sweep, status: dict[str, Status]) -> str:
    """The sweep's counts, the time left (`remaining_line`) and a row per grid point:
    state, step, steps/s, the time its run has left at that pace, the latest evaluation."""
    counts = {s: sum(1 for x in status.values() if x.state == s) for s in STATES}
    lines = [f"sweep {sweep.name}: " + ", ".join(f"{v} {k}" for k, v in counts.items() if v),
             f"{'run':<44} {'state':<8} {'step':>7} {'steps/s':>8} {'ETA':>8}  "
             "latest evaluation"]
    rows: list[tuple[str, int | None, float | None, int | None]] = []
    for spec in sweep.runs:
        st = status[spec.name]
        if st.state == "mismatch":  # another run's progress is not this grid point's
            lines.append(f"{spec.name[:44]:<44} {st.state:<8} {'-':>7} {'-':>8} {'-':>8}  "
                         f"config differs: {describe_mismatch(st.differences, 3)}")
            continue
        p = run_progress(root / spec.name)
        total = run_steps(spec)
        rows.append((st.state, p.get("step"), p.get("steps_per_s"), total))
        evals = ", ".join(f"{k} {v:.1f}" for k, v in (p.get("eval") or {}).items())
        step = str(p["step"]) if "step" in p else "-"
        rate = f"{p['steps_per_s']:.2f}" if "steps_per_s" in p else "-"
        eta = "-"
        if st.state == "running" and total and p.get("steps_per_s") and "step" in p:
            eta = format_duration(max(0, total - p["step"]) / p["steps_per_s"])
        tries = f" (attempt {st.attempts})" if st.attempts > 1 else ""
        lines.append(f"{spec.name[:44]:<44} {st.state:<8} {step:>7} {rate:>8} {eta:>8}  "
                     f"{evals}{tries}")
    left = remaining_line(rows)
    if left:
        lines.insert(1, left)
    return "\n".join(lines)


# -------------------------------------------------------------------------------- driver
# Ray's raylet starts every worker at 15 nice levels above its own (its worker_niceness),
# and the worker's main thread runs the grid point's training: beside any other busy
# process the run then loses its core (the kernel's weights give a thread at nice 15 a
# tenth of a core against one at nice 5, 3% against one at 0). A local instance started
# here gives its workers the driver's own niceness instead; who wants them lower nices the
# driver (`nice -n 10 alda sweep ...`) or sets the variable.
@contextlib.contextmanager
def workers_at_driver_priority(address: str | None) -> Iterator[None]:
    """While ray.init starts a local instance (address None): its workers at the
    driver's niceness, unless RAY_worker_niceness is set already. A cluster's raylets
    were started by `ray start`, with whatever it was given there (README, "Sweeps")."""
    if address is not None or WORKER_NICENESS_ENV in os.environ:
        yield
        return
    os.environ[WORKER_NICENESS_ENV] = "0"  # the raylet reads it at its start
    try:
        yield
    finally:
        del os.environ[WORKER_NICENESS_ENV]


def run_sweep(path: str | Path, root: str | Path, address: str | None = None,
              refresh_s: float = 30.0, report: bool = True,
              imports: list[str] | tuple[str, ...] = (),
              only: list[str] | tuple[str, ...] = ()) -> int:
    """Validate, then run every unfinished grid point on Ray (those `only` selects, see
    select_runs); 0 when all are done, 1 when some failed or could not be adopted (a run
    of another config at its path)."""
    sweep = preflight(path, root, address, refresh_s, imports, only)
    root = Path(root)
    try:
        import ray
    except ImportError:
        raise AldaError("alda sweep needs Ray: pip install 'ray>=2.9' (or the project's "
                        "'[sweep]' extra)") from None
    created = not root.exists()
    driver = hold_root(root, sweep)  # before Ray: a second driver is refused at once
    try:
        with workers_at_driver_priority(address):
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        try:
            if address is not None:
                check_resources(sweep, [n["Resources"] for n in ray.nodes()
                                        if n.get("Alive")])
            if not (root / "sweep.yaml").exists():
                (root / "sweep.yaml").write_text(sweep.text)
            return _drive(ray, root, sweep, refresh_s, report)
        finally:
            ray.shutdown()
    finally:
        driver.release()
        if created and [p.name for p in root.iterdir()] == [".leases"]:
            with contextlib.suppress(OSError):  # refused before anything started
                (root / ".leases").rmdir()
                root.rmdir()


class _DriverLease(Lease):
    """A sweep driver's lease on its root, `ROOT/.leases/driver.<host>.<pid>.json`: a
    lease (host, pid, heartbeat) that also lists the runs the driver was given."""

    runs: list[str] = []

    def _record(self) -> bytes:
        return json.dumps({**json.loads(super()._record()), "runs": self.runs}).encode()


def hold_root(root: Path, sweep: Sweep) -> Lease:
    """This driver's lease on `root`, or one AldaError naming the live driver that already
    runs some of the same runs there (host, pid, since). Drivers of disjoint runs (--only)
    share a root; a driver's lease whose process is gone (or, from another host, whose
    heartbeat stopped) is stale, removed here and taken over. Each driver writes its own
    lease before it looks at the others', so of two started at once at least one is
    refused; `release()` on exit."""
    leases = root / ".leases"
    names = [r.name for r in sweep.runs]
    mine = leases / f"driver.{socket.gethostname()}.{os.getpid()}.json"
    try:
        lease = type("_DriverLease", (_DriverLease,), {"runs": names}).acquire(
            mine, same_process=True)
    except LeaseWriteError as exc:
        raise AldaError(f"cannot start the sweep in {root}: {exc}") from None
    if lease is None:  # this very host and pid: only a pid reused between containers
        raise AldaError(f"cannot take {mine}: another process of this host and pid holds it")
    for other in sorted(leases.glob("driver.*.json")):
        if other == mine:
            continue
        held, damage = Lease.inspect(other)
        if held is None:
            if damage is None:  # stale: a driver killed before it could release it
                with contextlib.suppress(OSError):
                    other.unlink()
            continue  # damaged: one being written, whose driver then sees this one
        theirs = held.get("runs")
        shared = [n for n in names if not isinstance(theirs, list) or n in theirs]
        if shared:
            lease.release()
            raise AldaError(
                f"{root} is in use by another alda sweep driver ({describe_holder(held)}), "
                f"which runs {len(shared)} of these {len(names)} runs (first "
                f"{shared[0]}); wait for it to end, or stop it (SIGTERM checkpoints its "
                "runs) and run this command again; --only splits a sweep between drivers "
                "of disjoint runs")
    return lease


def preflight(path: str | Path, root: str | Path, address: str | None = None,
              refresh_s: float = 30.0, imports: list[str] | tuple[str, ...] = (),
              only: list[str] | tuple[str, ...] = ()) -> Sweep:
    """Everything `alda sweep` checks before Ray starts, and `alda sweep --check` checks
    too (so --check passes exactly where the sweep would start): --refresh, the sweep file
    and every run's config, --out, --only, and (on a local Ray instance: no `address`) that
    this machine has one run's CPUs and GPUs. Returns the selected sweep."""
    if isinstance(refresh_s, bool) or not isinstance(refresh_s, (int, float)) or \
            not math.isfinite(refresh_s) or refresh_s <= 0:
        raise AldaError(f"--refresh must be a number of seconds > 0, got {quoted(refresh_s)}")
    sweep = load_sweep(path, imports)
    root = Path(root)
    check_root(root, sweep)  # the whole file, so every part of a split sweep is one sweep
    sweep = select_runs(sweep, only)
    if address is None:
        check_resources(sweep, local_resources())
    return sweep



def check_resources(sweep: Sweep, nodes: list[dict[str, float]]) -> None:
    """Some node must offer one run's CPUs and GPUs."""
    if not any(n.get("CPU", 0) >= sweep.cpus and n.get("GPU", 0) >= sweep.gpus for n in nodes):
        have = ", ".join(f"{n.get('CPU', 0):g} CPUs/{n.get('GPU', 0):g} GPUs" for n in nodes)
        raise AldaError(f"no node can run one of this sweep's runs: each needs "
                        f"{sweep.cpus:g} CPUs and {sweep.gpus:g} GPUs; the nodes have {have} "
                        "(lower the sweep file's resources:, or give the --address of a "
                        "cluster that has them)")


def local_resources() -> list[dict[str, float]]:
    """What a local Ray instance started here would offer."""
    gpus = 0
    with contextlib.suppress(Exception):
        import torch

        gpus = torch.cuda.device_count() if torch.cuda.is_available() else 0
    return [{"CPU": float(os.cpu_count() or 1), "GPU": float(gpus)}]



def _drive(ray: Any, root: Path, sweep: Sweep, refresh_s: float, report: bool) -> int:
    """Run the sweep's unfinished grid points as Ray tasks until each is done, failed or a
    mismatch, with a progress table every `refresh_s` seconds and whenever a run changes
    state; then the summary (and, with `report`, the report over the done runs). 0 when
    none failed or mismatched, else 1."""
    driver = _Driver(ray, root, sweep)
    driver.start()
    with driver.stopping_on_signals():
        driver.wait_all(refresh_s)
    driver.clear_done_leases()
    return driver.summary(report)


class _Driver:
    """The grid points' states, the tasks in flight (Ray future -> run name) and the runs
    to look at again later (name -> when: a lease held elsewhere)."""

    def __init__(self, ray: Any, root: Path, sweep: Sweep) -> None:
        self.ray, self.root, self.sweep = ray, root, sweep
        self.task = ray.remote(execute_run).options(num_cpus=sweep.cpus, num_gpus=sweep.gpus,
                                                    max_retries=0)
        self.status = {s.name: Status() for s in sweep.runs}
        self.specs = {s.name: s for s in sweep.runs}
        self.futures: dict[Any, str] = {}
        self.retry_at: dict[str, float] = {}
        self.stopping = False  # asked to stop: the runs in flight checkpoint, none starts
        self.full_disk = ""  # why the root's disk is full: the sweep stopped for it

    @contextlib.contextmanager
    def stopping_on_signals(self) -> Iterator[None]:
        """While inside: the first SIGTERM or SIGINT asks the runs to stop (`stop`), a
        second one stops at once (KeyboardInterrupt; Ray's shutdown ends the workers)."""
        def on_signal(signum: int, _frame: Any) -> None:
            if self.stopping:
                raise KeyboardInterrupt
            print(f"\nalda sweep: received {signal.Signals(signum).name}; asking the "
                  f"{len(self.futures)} runs in flight to checkpoint and stop (a second "
                  "signal stops at once)", flush=True)
            self.stop()

        with handling_stop_signals(on_signal):
            yield

    def stop(self) -> None:
        """Ask every run in flight to checkpoint and stop; start nothing more."""
        self.stopping = True
        for name in self.futures.values():
            path = stop_file(self.root, name)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(f"{socket.gethostname()} pid {os.getpid()} "
                                f"{time.strftime('%Y-%m-%d %H:%M:%S')}\n")
            except OSError:  # a full disk: an empty file is the same request
                with contextlib.suppress(OSError):
                    path.touch()
        self.retry_at.clear()  # runs held elsewhere: not this driver's to stop

    def disk_full(self, name: str, error: str) -> None:
        """The root's disk is full: one line naming it, then stop as on SIGTERM (the runs
        in flight checkpoint where they still can; a checkpoint that does not fit leaves
        the previous one). Nothing is retried: every run writes to that disk."""
        self.status[name].state, self.status[name].error = "stopped", error
        if not self.full_disk:
            self.full_disk = error
            why = re.split(r"\.\s+(?=[A-Z])", error)[0]  # not its advice for `alda train`
            print(f"\nalda sweep: the disk of {self.root} is full ({describe_disk(self.root)})"
                  f": run {name} stopped ({shorten(why, 300)}); the sweep stops and its "
                  "runs keep their last checkpoints. Free some space there, then run the "
                  "same command again", flush=True)
        self.stop()

    def submit(self, name: str) -> None:
        if self.stopping:
            self.status[name].state = "stopped"
            return
        with contextlib.suppress(FileNotFoundError):  # an earlier driver's stop request
            stop_file(self.root, name).unlink()
        self.status[name].attempts += 1
        # queued until its worker holds the run's lease: Ray keeps a task that finds no
        # free CPU waiting, and a table that called it running would overstate the sweep
        self.status[name].state = "queued"
        spec = self.specs[name]
        self.futures[self.task.remote(str(self.root), {
            "name": name, "preset": spec.preset, "overrides": spec.overrides,
            "imports": self.sweep.imports})] = name

    def skip_done(self, name: str) -> None:
        """Count a finished run as done; a stale lease left by a worker killed between the
        run's summary and its release goes (the run itself is not opened)."""
        self.status[name].state = "done"
        lease = self.root / ".leases" / f"{name}.json"
        if lease.exists() and Lease.holder(lease) is None:
            with contextlib.suppress(OSError):
                lease.unlink()

    def clear_done_leases(self) -> None:
        """At the end: the leases of done runs that were still live when they were
        skipped (a driver killed between a run's end and its lease's release leaves one
        whose heartbeat goes stale only later) and are stale now."""
        for name, st in self.status.items():
            if st.state == "done":
                self.skip_done(name)

    def adoptable(self, name: str) -> bool:
        """False (and the state mismatch) where ROOT/<name> holds a run of another config."""
        differences = config_mismatch(self.root / name, self.specs[name].config)
        if differences:
            self.status[name].state, self.status[name].differences = "mismatch", differences
        return not differences

    def start(self) -> None:
        """Submit every grid point that is neither done, a mismatch nor alive elsewhere."""
        for name in self.specs:
            if not self.adoptable(name):
                continue
            if run_state(self.root / name) == "done":
                self.skip_done(name)  # skipped: never opened for writing
            elif Lease.holder(self.root / ".leases" / f"{name}.json") is not None:
                self.status[name].state, self.retry_at[name] = "waiting", time.time()
            else:
                self.submit(name)

    def wait_all(self, refresh_s: float) -> None:
        """Handle each finished task and each run due for another look until none is left,
        printing the progress table as it goes."""
        self.note_started()
        print(progress_table(self.root, self.sweep, self.status), flush=True)
        last_print = time.time()
        while self.futures or self.retry_at:
            if self.futures:
                ready, _ = self.ray.wait(list(self.futures), num_returns=1,
                                         timeout=min(refresh_s, 5.0))
            else:  # only runs held elsewhere: ray.wait([]) returns at once, so sleep
                ready = []
                time.sleep(max(0.0, min(refresh_s, 5.0,
                                        min(self.retry_at.values()) - time.time())))
            changed = False
            for ref in ready:
                self.finished(ref)
                changed = True
            changed = self.look_again() or changed
            changed = self.note_started() or changed
            if changed or time.time() - last_print >= refresh_s:
                print(progress_table(self.root, self.sweep, self.status), flush=True)
                last_print = time.time()

    def note_started(self) -> bool:
        """Each queued task whose run's lease is now held (its worker has started it):
        running. True when any was."""
        changed = False
        for name in self.futures.values():
            st = self.status[name]
            if st.state == "queued" and Lease.holder(
                    self.root / ".leases" / f"{name}.json") is not None:
                st.state, changed = "running", True
        return changed

    def finished(self, ref: Any) -> None:
        """A task's end: done, a mismatch, busy (look again later) or stopped (resume)."""
        name = self.futures.pop(ref)
        try:
            result = self.ray.get(ref)
        except Exception as exc:  # the task raised, or its worker died
            self.failed_attempt(name, exc)
            return
        finally:
            if self.stopping:
                with contextlib.suppress(FileNotFoundError):
                    stop_file(self.root, name).unlink()
        st = self.status[name]
        if result["status"] == "done":
            st.state = "done"
        elif result["status"] == "mismatch":  # placed there while it was queued
            st.state = "mismatch"
            st.differences = list(result["differences"])
        elif result["status"] == "disk full":
            st.attempts -= 1  # not the run's failure: a retry would fill the same disk
            self.disk_full(name, str(result.get("error", "disk full")))
        elif result["status"] == "busy":  # alive elsewhere: look again later
            st.state = "waiting"
            st.attempts -= 1
            if not self.stopping:
                self.retry_at[name] = time.time() + 10
        else:  # stopped: by this driver (submit keeps it stopped), or a signal to its
            self.submit(name)  # worker (a preemption): resume it

    def failed_attempt(self, name: str, exc: Exception) -> None:
        """Keep the error's last line; retry while attempts are left, else failed."""
        message = str(exc).strip().splitlines()
        self.status[name].error = message[-1] if message else type(exc).__name__
        full = next((line for line in message if DISK_FULL.search(line)), None)
        if full is not None:  # a full disk the task could not say so itself
            self.disk_full(name, full.strip())
        elif self.stopping:  # no retry; its last checkpoint stays
            self.status[name].state = "stopped"
        elif self.status[name].attempts <= self.sweep.max_retries:
            left = self.sweep.max_retries - self.status[name].attempts
            print(f"run {name}: attempt {self.status[name].attempts} failed "
                  f"({type(exc).__name__}: {shorten(self.status[name].error, 200)}); "
                  f"resubmitted ({left} retries left after this one)", flush=True)
            self.submit(name)
        else:
            self.status[name].state = "failed"

    def look_again(self) -> bool:
        """Each waiting run whose time has come: done, a mismatch, submitted once its lease
        is free, or another wait; True when any was looked at."""
        changed = False
        for name, when in list(self.retry_at.items()):
            if time.time() >= when:
                del self.retry_at[name]
                if not self.adoptable(name):
                    pass
                elif run_state(self.root / name) == "done":
                    self.skip_done(name)
                elif Lease.holder(self.root / ".leases" / f"{name}.json") is None:
                    self.submit(name)
                else:
                    self.retry_at[name] = time.time() + 10
                changed = True
        return changed

    def summary(self, report: bool) -> int:
        """Print the failed runs with their last log lines, the mismatches, the report line
        and the counts; 0 when none failed or mismatched, else 1."""
        root, status = self.root, self.status
        failed = [n for n, s in status.items() if s.state == "failed"]
        for name in failed:
            print(f"\nrun {name} failed after {status[name].attempts} attempts: "
                  f"{status[name].error}\nlast lines of {root / '.logs' / (name + '.log')}:")
            print("\n".join("  " + line for line in last_lines(root / ".logs" / f"{name}.log")))
        mismatched = [n for n, s in status.items() if s.state == "mismatch"]
        for name in mismatched:
            print(f"\nrun {name} not adopted: {root / name} holds a run of another config "
                  f"({describe_mismatch(status[name].differences)}); it was not counted, "
                  "resumed or touched: move it out of the sweep's root to run this grid point "
                  "there")
        done = [root / n for n, s in status.items() if s.state == "done"]
        stopped = [n for n, s in status.items() if s.state in ("stopped", "queued", "waiting")]
        if self.stopping:
            print(f"\nstopped: {len(stopped)} runs not finished; their checkpoints stay and "
                  "the same command resumes them")
        reported = _sweep_report(root, done) if report and done else ""
        print(f"sweep {self.sweep.name}: {len(done)} done, {len(failed)} failed, "
              f"{len(mismatched)} mismatch" + (f", {len(stopped)} stopped" * self.stopping)
              + reported)
        if failed or mismatched or self.full_disk:
            return 1
        return 3 if self.stopping and stopped else 0


def _sweep_report(root: Path, done: list[Path]) -> str:
    """Write ROOT/report over the done runs and print where; returns what the summary line
    adds (how many runs the report holds, or that there is none)."""
    try:
        result = report_command.report([str(p) for p in done], root / "report")
    except AldaError as exc:
        print(f"\nno report: {exc}")
        return ", no report"
    counted = int(result.get("runs", len(done)))  # the runs its tables hold
    left = f" ({len(done) - counted} of the {len(done)} done runs left out, see " \
        "report.md)" if counted < len(done) else ""
    print(f"report over {counted} run{'s' * (counted != 1)}{left}: "
          f"{root / 'report' / 'report.md'}")
    return f", {counted} in the report"
