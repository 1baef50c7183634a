"""alda sweep on a real multi-node Ray cluster (a head and two worker nodes on this
machine, each a `ray start --block` process; each worker node in a UTS namespace of its
own host name where `unshare` may, so its leases are another host's), with the faults a
cluster has: a node lost mid-run, the driver lost, a second driver on the same root, and
the root's disk filling up. Tiny runs of 120 steps that checkpoint every 40; the leases'
staleness is ALDA_LEASE_TIMEOUT_S=10 s instead of 120 s, so a lost node's leases go stale
quickly."""

from __future__ import annotations

import contextlib
import csv
import errno
import hashlib
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from test_faults import same_rows

from alda.errors import AldaError
from alda.run.directory import COMMAND_ENV
from alda.run.lease import Lease, pid_alive
from alda.sweep.driver import hold_root
from alda.sweep.execution import execute_run
from alda.sweep.root import run_state
from alda.sweep.spec import load_sweep

LEASE_TIMEOUT_S = "10"
SETTINGS = """\
name: cluster
preset: cpu
tasks: [cartpole-balance]
agents: [alda]
seeds: SEEDS
settings:
  env.action_repeat: 25      # 40 agent steps per episode
  env.image_size: 32
  train.seed_steps: 20
  train.seed_updates: 4
  train.batch_size: 8
  train.checkpoint_every: 40
  train.eval_every: 40
  train.eval_episodes: 1
  train.eval_suites: [train]
  train.log_every: 10
  train.analysis_frames: 0
  train.deterministic: true  # a resumed run equals the uninterrupted one, row for row
  agent.hidden_dim: 32
  agent.embedding_size: 32
budget:
  steps: 120
resources:
  cpus: 1
max_retries: 2
"""
SEED1 = "cartpole-balance__alda__seed1"
RAY = str(Path(sys.executable).parent / "ray")


def write_sweep(tmp_path: Path, seeds: list[int], extra: str = "") -> Path:
    path = tmp_path / "sweep.yaml"
    path.write_text(SETTINGS.replace("SEEDS", json.dumps(seeds)) + extra)
    return path


def node_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_ADDRESS")}
    return dict(env, ALDA_LEASE_TIMEOUT_S=LEASE_TIMEOUT_S, OMP_NUM_THREADS="1",
                MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONUNBUFFERED="1",
                RAY_USAGE_STATS_ENABLED="0")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def descendants(pid: int) -> list[int]:
    """`pid` and every process below it (from /proc: Ray's workers are in sessions of
    their own, not in their raylet's process group)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            fields = stat.read_text().rsplit(")", 1)[1].split()
            children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children.get(p, []))
    return out


def uts_namespaces() -> bool:
    return shutil.which("unshare") is not None and subprocess.run(
        ["unshare", "--uts", "hostname", "alda-probe"], capture_output=True).returncode == 0


class LocalCluster:
    """A Ray head (no CPUs: every run lands on a worker node) and worker nodes of one CPU
    each, in a temp dir and on ports of their own (never the default /tmp/ray, whose
    instances belong to others)."""

    def __init__(self) -> None:
        self.temp = Path(tempfile.mkdtemp(prefix="ray_alda_", dir="/tmp"))  # socket paths
        self.address = f"127.0.0.1:{free_port()}"
        self.uts = uts_namespaces()
        self.nodes: dict[str, subprocess.Popen] = {}
        self.count = 0
        self._start("head", ["--head", "--port", self.address.rsplit(":", 1)[1],
                             "--num-cpus", "0", "--include-dashboard", "false",
                             "--dashboard-port", str(free_port()),
                             "--ray-client-server-port", str(free_port())])

    def _start(self, name: str, args: list[str]) -> None:
        cmd = [RAY, "start", *args, "--node-ip-address", "127.0.0.1", "--temp-dir",
               str(self.temp), "--object-store-memory", str(80 * 2**20),
               "--dashboard-agent-listen-port", str(free_port()),
               "--metrics-export-port", str(free_port()), "--disable-usage-stats",
               "--block"]
        if name != "head" and self.uts:
            cmd = ["unshare", "--uts", "sh", "-c", f'hostname {name} && exec "$@"', "sh",
                   *cmd]
        log = self.temp / f"{name}.out"
        with open(log, "w") as out:
            proc = subprocess.Popen(cmd, env=node_env(), stdout=out, stderr=subprocess.STDOUT,
                                    start_new_session=True)
        self.nodes[name] = proc
        deadline = time.time() + 180
        while "Ray runtime started" not in log.read_text(errors="replace"):
            if proc.poll() is not None or time.time() > deadline:
                self.shutdown()
                raise RuntimeError(f"ray node {name} did not start:\n"
                                   + log.read_text(errors="replace")[-3000:])
            time.sleep(0.5)

    def workers(self) -> list[str]:
        return [n for n, p in self.nodes.items() if n != "head" and p.poll() is None]

    def ensure_workers(self, n: int) -> None:
        """Start worker nodes (one at a time: two raylets started at once race for a
        port) until `n` are alive."""
        while len(self.workers()) < n:
            self.count += 1
            self._start(f"alda-node-{self.count}", ["--address", self.address,
                                                    "--num-cpus", "1"])

    def node_of(self, pid: int) -> str | None:
        return next((n for n, p in self.nodes.items()
                     if p.poll() is None and pid in descendants(p.pid)), None)

    def kill(self, name: str) -> None:
        """The node lost: SIGKILL to its process group and every process below it."""
        proc = self.nodes[name]
        tree = descendants(proc.pid)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        for pid in tree:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        proc.wait(timeout=30)

    def shutdown(self) -> None:
        trees = {n: descendants(p.pid) for n, p in self.nodes.items() if p.poll() is None}
        for name in trees:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.nodes[name].pid, signal.SIGTERM)
        deadline = time.time() + 15
        while time.time() < deadline and any(p.poll() is None for p in self.nodes.values()):
            time.sleep(0.2)
        for name, tree in trees.items():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.nodes[name].pid, signal.SIGKILL)
            for pid in tree:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        for proc in self.nodes.values():
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=10)
        shutil.rmtree(self.temp, ignore_errors=True)


@pytest.fixture(scope="module")
def cluster():
    made = LocalCluster()
    try:
        yield made
    finally:
        made.shutdown()


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """Grid point seed 1 run to its end without a fault, by the sweep's own task."""
    root = tmp_path_factory.mktemp("reference")
    spec = load_sweep(write_sweep(root, [1])).runs[0]
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OMP_NUM_THREADS", "1")
        mp.setenv(COMMAND_ENV, "")  # execute_run sets the grid point's command here
        assert execute_run(str(root / "root"), {"name": spec.name, "preset": spec.preset,
                                                "overrides": spec.overrides}) == {
            "status": "done"}
    return root / "root" / spec.name


class Driver:
    """`alda sweep FILE --out ROOT --address ADDR` in a session of its own, its console
    in a file (a pipe nobody reads would fill)."""

    def __init__(self, path: Path, root: Path, address: str, tag: str = "driver"):
        self.cmd = [sys.executable, "-m", "alda.cli", "sweep", str(path), "--out", str(root),
                    "--address", address, "--refresh", "5", "--no-report"]
        self.out = path.parent / f"{tag}.out"  # beside the sweep file: not on ROOT's disk
        with open(self.out, "w") as f:
            self.proc = subprocess.Popen(self.cmd, env=node_env(), stdout=f,
                                         stderr=subprocess.STDOUT, start_new_session=True)
        self.pid = self.proc.pid

    def text(self) -> str:
        return self.out.read_text(errors="replace")

    def wait(self, timeout: float = 600) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f"the driver did not end in {timeout} s:\n"
                                 + self.text()[-4000:]) from None


def lease(root: Path, name: str) -> dict | None:
    try:
        return json.loads((root / ".leases" / f"{name}.json").read_text())
    except (OSError, ValueError):
        return None


def last_step(path: Path) -> int:
    try:
        with open(path, newline="") as f:
            return int(list(csv.DictReader(f))[-1]["step"])
    except (OSError, IndexError, KeyError, TypeError, ValueError):
        return -1


def checkpoint_steps(run: Path) -> list[int]:
    return sorted(int(p.stem.split("_")[1]) for p in (run / "checkpoints").glob("step_*.pt"))


def wait_until(condition, timeout: float, driver: Driver, what: str):
    deadline = time.time() + timeout
    while time.time() < deadline:
        got = condition()
        if got:
            return got
        assert driver.proc.poll() is None, f"the driver ended before {what}:\n" + \
            driver.text()[-4000:]
        time.sleep(0.1)
    raise AssertionError(f"no {what} in {timeout} s:\n" + driver.text()[-4000:])


def between_checkpoints(root: Path, name: str, cluster: LocalCluster):
    """(node, pid) of the run `name` once it has a checkpoint and trains past it."""
    held = lease(root, name)
    if not held:
        return None
    done, step = checkpoint_steps(root / name), last_step(root / name / "train.csv")
    if not done or step <= done[-1] or step >= 120:
        return None
    node = cluster.node_of(held["pid"])
    return (node, held["pid"]) if node else None


def attempts(root: Path, name: str) -> list[str]:
    """The header line of each attempt in the run's log: `--- TIME STATE run on HOST pid P`."""
    log = root / ".logs" / f"{name}.log"
    return [line for line in log.read_text().splitlines() if line.startswith("--- ")]


def snapshot(run: Path) -> dict[str, tuple[int, str]]:
    return {str(p.relative_to(run)): (p.stat().st_mtime_ns,
                                      hashlib.sha256(p.read_bytes()).hexdigest())
            for p in sorted(run.rglob("*")) if p.is_file()}


def unique_steps(run: Path, budget: int = 120) -> None:
    with open(run / "train.csv", newline="") as f:
        steps = [int(r["step"]) for r in csv.DictReader(f)]
    assert steps == sorted(set(steps)) and steps[-1] == budget, steps
    with open(run / "eval.csv", newline="") as f:
        keys = [(r["step"], r["suite"], r["policy"]) for r in csv.DictReader(f)]
    assert len(keys) == len(set(keys)), keys


@pytest.mark.slow
def test_a_lost_nodes_run_resumes_on_another_node_from_its_last_checkpoint(
        cluster, reference, tmp_path):
    cluster.ensure_workers(2)
    root = tmp_path / "root"
    driver = Driver(write_sweep(tmp_path, [1]), root, cluster.address)
    victim, pid = wait_until(lambda: between_checkpoints(root, SEED1, cluster), 480, driver,
                             "run between two checkpoints")
    cluster.kill(victim)
    lost_at = time.time()
    kept = checkpoint_steps(root / SEED1)
    assert last_step(root / SEED1 / "train.csv") > kept[-1]  # rows past it are lost
    # Another node takes the lease over once its heartbeat is stale (10 s here).
    taker = wait_until(lambda: (lease(root, SEED1) or {}).get("pid") not in (None, pid)
                       and lease(root, SEED1)["pid"], 120, driver, "lease taken over")
    took_s = time.time() - lost_at
    assert cluster.node_of(taker) not in (None, victim, "head")
    assert driver.wait() == 0, driver.text()[-4000:]
    out = driver.text()
    assert "sweep cluster: 1 done, 0 failed" in out, out[-3000:]
    assert f"run {SEED1}: attempt 1 failed (" in out  # its worker died with the node
    first, *later = attempts(root, SEED1)
    assert " new run on " in first and later, attempts(root, SEED1)
    assert " resumable run on " in later[-1] and f"pid {taker}" in later[-1]
    log = (root / ".logs" / f"{SEED1}.log").read_text()
    assert f"step_{kept[-1]:09d}.pt" in log.split(later[-1])[1]  # resumed from it
    same_rows(reference / "train.csv", root / SEED1 / "train.csv")
    same_rows(reference / "eval.csv", root / SEED1 / "eval.csv")
    assert not list((root / ".leases").iterdir())  # its lease and the driver's are gone
    assert took_s < 90, f"the lost node's lease took {took_s:.0f} s to be taken over"


@pytest.mark.slow
def test_a_driver_killed_with_runs_in_flight_then_run_again_loses_and_repeats_nothing(
        cluster, reference, tmp_path):
    cluster.ensure_workers(2)
    root = tmp_path / "root"
    # A short run that is done early and the long one (seed 1's 120 steps) in flight.
    path = write_sweep(tmp_path, [1], "grid:\n  train.steps: [40, 120]\n")
    short, long = [r.name for r in load_sweep(path).runs]
    assert long == SEED1 + "__steps=120"
    driver = Driver(path, root, cluster.address)
    wait_until(lambda: run_state(root / short) == "done"
               and between_checkpoints(root, long, cluster), 480, driver,
               "short run done and the long one between two checkpoints")
    old = lease(root, long)["pid"]
    os.kill(driver.pid, signal.SIGKILL)
    driver.proc.wait()
    finished = snapshot(root / short)
    assert run_state(root / long) == "resumable" and len(attempts(root, long)) == 1

    again = Driver(path, root, cluster.address, tag="again")
    old_gone = taken = None  # when the killed driver's task ended; when the run restarted
    deadline = time.time() + 300
    while again.proc.poll() is None and time.time() < deadline and taken is None:
        if old_gone is None and not pid_alive(old):
            old_gone = time.time()
        if (lease(root, long) or {}).get("pid") not in (None, old):
            taken = time.time()
        time.sleep(0.05)
    assert taken is not None and old_gone is not None and old_gone <= taken, again.text()
    assert again.wait() == 0, again.text()[-4000:]
    assert "sweep cluster: 2 done, 0 failed" in again.text(), again.text()[-3000:]
    # The done run skipped, never opened: not a byte or an mtime changed.
    assert snapshot(root / short) == finished and len(attempts(root, short)) == 1
    unique_steps(root / short, 40)
    # The one in flight resumed once, after the killed driver's task had ended (its
    # lease gone stale): the uninterrupted run's rows, none twice, none missing.
    first, second = attempts(root, long)
    assert " new run on " in first and " resumable run on " in second
    same_rows(reference / "train.csv", root / long / "train.csv")
    same_rows(reference / "eval.csv", root / long / "eval.csv")
    assert not list((root / ".leases").iterdir())  # the stale driver lease went too


@pytest.mark.slow
def test_a_second_driver_on_the_same_root_is_refused_naming_the_first(cluster, tmp_path):
    cluster.ensure_workers(2)
    root = tmp_path / "root"
    path = write_sweep(tmp_path, [1])
    first = Driver(path, root, cluster.address)
    wait_until(lambda: lease(root, SEED1), 480, first, "run in flight")
    second = Driver(path, root, cluster.address, tag="second")
    assert second.wait(timeout=120) == 2
    err = second.text().strip().splitlines()
    assert len(err) == 1 and err[0].startswith("alda: error: "), err
    assert f"{root} is in use by another alda sweep driver (host {socket.gethostname()}, " \
           f"pid {first.pid}, since " in err[0]
    assert "which runs 1 of these 1 runs (first cartpole-balance__alda__seed1)" in err[0]
    assert first.proc.poll() is None and lease(root, SEED1)  # untouched, still running
    os.kill(first.pid, signal.SIGTERM)  # stopped: its runs checkpoint, its lease goes
    assert first.wait() == 3, first.text()[-3000:]
    assert not list((root / ".leases").iterdir())


@pytest.fixture
def small_disk(mount_small_disk):
    """A 256 MB filesystem of its own (tmpfs; conftest.mount_small_disk)."""
    return mount_small_disk(256)


@pytest.mark.slow
def test_a_full_disk_stops_the_sweep_with_one_line_and_the_same_command_finishes_it(
        cluster, reference, small_disk, tmp_path):
    from alda.run.checkpoint_files import load_checkpoint

    cluster.ensure_workers(2)
    root = small_disk / "root"
    path = write_sweep(tmp_path, [1, 2])
    names = [r.name for r in load_sweep(path).runs]
    driver = Driver(path, root, cluster.address)
    wait_until(lambda: between_checkpoints(root, SEED1, cluster), 480, driver,
               "run between two checkpoints")
    filler = small_disk / "filler"
    try:  # leave 20 KB; the run writes meanwhile, so the disk may fill first: full too
        with open(filler, "wb") as f:
            f.write(b"\0" * (shutil.disk_usage(small_disk).free - 20_000))
    except OSError as exc:
        assert exc.errno == errno.ENOSPC, exc
    assert driver.wait() == 1, driver.text()[-4000:]
    out = driver.text()
    lines = [line for line in out.splitlines() if "is full" in line]
    assert len(lines) == 1, out[-4000:]
    assert lines[0].startswith(f"alda sweep: the disk of {root} is full (the filesystem "
                               f"tmpfs mounted at {small_disk}, "), lines[0]
    assert " MB free): run cartpole-balance__alda__seed" in lines[0]
    assert lines[0].endswith("the sweep stops and its runs keep their last checkpoints. "
                             "Free some space there, then run the same command again")
    assert "alda train --resume" not in lines[0]  # the advice is the sweep's command
    assert "Traceback" not in out and "failed after" not in out
    for n in names:  # every checkpoint left is whole; no partial file is left
        assert run_state(root / n) in ("resumable", "done"), n
        for ckpt in (root / n / "checkpoints").glob("step_*.pt"):
            load_checkpoint(ckpt)
        assert not [p for p in (root / n).rglob("*") if p.name.endswith(".tmp")]
    assert not [p for p in (root / ".leases").iterdir() if p.suffix != ".tmp"]

    filler.unlink()  # space freed: the same command finishes them
    again = Driver(path, root, cluster.address, tag="again")
    assert again.wait() == 0, again.text()[-4000:]
    assert "sweep cluster: 2 done, 0 failed" in again.text(), again.text()[-3000:]
    for n in names:
        unique_steps(root / n)
    same_rows(reference / "train.csv", root / SEED1 / "train.csv")
    same_rows(reference / "eval.csv", root / SEED1 / "eval.csv")


# ------------------------------------------------------- the driver's lease, without Ray
def _sweep(tmp_path: Path, seeds: list[int]):
    return load_sweep(write_sweep(tmp_path, seeds))


def test_a_driver_lease_is_refused_while_live_taken_over_when_stale_and_released(
        tmp_path):
    root = tmp_path / "root"
    sweep = _sweep(tmp_path, [1, 2])
    # Another live driver of the same runs: this one's process stands in for it.
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        theirs = root / ".leases" / f"driver.{socket.gethostname()}.{other.pid}.json"
        theirs.parent.mkdir(parents=True)
        record = {"host": socket.gethostname(), "pid": other.pid, "token": "x",
                  "since": time.time(), "heartbeat": time.time(),
                  "runs": [sweep.runs[1].name]}
        theirs.write_text(json.dumps(record))
        with pytest.raises(AldaError, match=re.escape(
                f"is in use by another alda sweep driver (host {socket.gethostname()}, pid "
                f"{other.pid}, since ")) as refused:
            hold_root(root, sweep)
        assert "runs 1 of these 2 runs (first cartpole-balance__alda__seed2)" in str(
            refused.value)
        assert sorted(p.name for p in theirs.parent.iterdir()) == [theirs.name]
        # Disjoint runs (--only): both drive the same root.
        from alda.sweep.spec import select_runs

        mine = hold_root(root, select_runs(sweep, ["*seed1"]))
        mine.release()
    finally:
        other.kill()
        other.wait()
    # Its process gone: the lease is stale, removed, and this driver's taken.
    mine = hold_root(root, sweep)
    assert [p.name for p in (root / ".leases").iterdir()] == [mine.path.name]
    assert json.loads(mine.path.read_text())["runs"] == [r.name for r in sweep.runs]
    mine.release()
    assert not list((root / ".leases").iterdir())


def test_a_lease_heartbeat_older_than_alda_lease_timeout_s_is_stale(tmp_path):
    code = ("import json, time, sys; from pathlib import Path; from alda.run import lease; "
            "p = Path(sys.argv[1]); p.write_text(json.dumps({'host': 'elsewhere', "
            "'pid': 1, 'token': 't', 'since': 0, 'heartbeat': time.time() - 12})); "
            "print(lease.LEASE_TIMEOUT_S, lease.HEARTBEAT_S, lease.Lease.holder(p) is None)")
    seen = {}
    for value in ("10", "60", "nonsense", "-1"):
        out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "x.json")],
                             env=dict(os.environ, ALDA_LEASE_TIMEOUT_S=value),
                             capture_output=True, text=True, check=True).stdout.split()
        seen[value] = out
    assert seen["10"] == ["10.0", "1.25", "True"]
    assert seen["60"] == ["60.0", "7.5", "False"]
    assert seen["nonsense"] == seen["-1"] == ["120.0", "15.0", "False"]
    assert Lease.holder(tmp_path / "absent.json") is None


def test_a_full_disk_is_told_apart_from_other_failures():
    import errno

    from alda.sweep.execution import disk_full_error

    try:
        try:
            raise AldaError("disk full while writing the checkpoint of step 80 in RUN: ...")
        except AldaError:
            print_failed = OSError(errno.ENOSPC, "No space left on device", "ROOT/.logs/x")
            raise print_failed from None
    except OSError as exc:
        assert disk_full_error(exc) == "No space left on device: ROOT/.logs/x"
    assert disk_full_error(AldaError("not enough disk for this run in RUN: ...")) == \
        "not enough disk for this run in RUN: ..."
    assert disk_full_error(AldaError("unknown agent 'x'")) is None
    assert disk_full_error(OSError(errno.EACCES, "Permission denied")) is None


def test_a_run_that_finds_the_disk_full_stops_the_sweep_without_retries(tmp_path, capsys):
    from test_sweep import held_driver

    sweep = _sweep(tmp_path, [1, 2, 3])
    root = tmp_path / "root"
    driver, ray = held_driver(sweep, root)
    one, two, three = (s.name for s in sweep.runs)
    driver.start()
    first, second, third = ray.submitted
    ray.end(first, {"status": "disk full", "error": "disk full while writing the checkpoint"
                    f" of step 80 in {root / one}: it needs about 29.1 MB and 0.0 MB are "
                    "free; the previous checkpoint (step_000000040.pt) is intact. Free "
                    f"some space, then: alda train --resume {root / one}"})
    driver.finished(first)
    assert sorted(p.name for p in (root / ".leases").iterdir()) == [f"{two}.stop",
                                                                   f"{three}.stop"]
    ray.end(second, {"status": "disk full", "error": "disk full while writing train.csv"})
    ray.end(third, RuntimeError("Traceback ...\nAldaError: disk full while writing x"))
    driver.wait_all(refresh_s=30.0)
    assert len(ray.submitted) == 3  # nothing retried: the same disk would be full
    assert {s.state for s in driver.status.values()} == {"stopped"}
    assert driver.summary(report=False) == 1
    out = capsys.readouterr().out
    full = [line for line in out.splitlines() if "is full" in line]
    assert len(full) == 1 and f"run {one} stopped (disk full while writing the checkpoint " \
        "of step 80" in full[0] and "(step_000000040.pt) is intact)" in full[0], full
    assert "failed after" not in out and "resubmitted" not in out


def test_a_released_lease_is_not_written_back_by_a_heartbeat_in_progress(tmp_path,
                                                                         monkeypatch):
    # Seen on the cluster: a task that returned within a heartbeat of taking its lease
    # left the lease file behind (released while its heartbeat was being written).
    from alda.run import lease as lease_module

    monkeypatch.setattr(lease_module, "HEARTBEAT_S", 0.01)
    write = Lease._write

    def slow_write(self):
        time.sleep(0.3)
        write(self)

    monkeypatch.setattr(Lease, "_write", slow_write)
    held = Lease.acquire(tmp_path / "x.json")
    time.sleep(0.1)  # its heartbeat is inside a write now
    held.release()
    time.sleep(0.5)
    assert not (tmp_path / "x.json").exists()
