"""`alda sweep SWEEP.yaml --out ROOT`: a grid of runs fanned out as Ray tasks.

A sweep file names the grid (tasks, agents, seeds and any config key), the settings every
run shares, the resources of one run and its budget (sweeps/README.md). Each grid point is
an ordinary run directory `ROOT/<name>`, exactly what `alda train --out` makes; the sweep's
own files live beside them: `ROOT/sweep.yaml` (the file it was started from), `ROOT/.leases`
and `ROOT/.logs/<name>.log` (each run's console output, all attempts).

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
then reported with its last log lines while the others go on.
"""

from __future__ import annotations

import contextlib
import difflib
import hashlib
import itertools
import json
import os
import re
import shutil
import socket
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from alda.errors import AldaError

SWEEP_KEYS = ("name", "preset", "tasks", "agents", "seeds", "grid", "settings",
              "agent_settings", "resources", "budget", "max_retries")
RESOURCE_KEYS = ("cpus", "gpus")
BUDGET_KEYS = ("steps", "time_limit_min")
LEASE_TIMEOUT_S = 120.0  # a lease whose heartbeat is older than this is stale
HEARTBEAT_S = 15.0


# ------------------------------------------------------------------------ the sweep file
@dataclass
class RunSpec:
    """One grid point: its directory name and the config overrides that make it."""

    name: str
    preset: str
    overrides: list[str]


@dataclass
class Sweep:
    name: str
    runs: list[RunSpec]
    cpus: float
    gpus: float
    max_retries: int
    text: str  # the sweep file as written (kept in ROOT/sweep.yaml)
    digest: str = ""

    def __post_init__(self) -> None:
        self.digest = hashlib.sha256(self.text.encode()).hexdigest()


def _unknown(kind: str, key: str, accepted: tuple[str, ...] | list[str]) -> AldaError:
    close = difflib.get_close_matches(key, accepted, n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    return AldaError(f"unknown {kind} {key!r}{hint}; accepted: {', '.join(accepted)}")


def _as_list(value: Any, key: str) -> list[Any]:
    values = value if isinstance(value, list) else [value]
    if not values:
        raise AldaError(f"sweep key {key!r} is an empty list")
    return values


def _value_text(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip() \
        if isinstance(value, (list, dict)) else str(value)


def _expand(value: Any, where: str) -> Any:
    """$NAME and ${NAME} in a string value come from the environment (a dataset's path
    differs from one cluster to the next); an unset one is an error."""
    if not isinstance(value, str):
        return value
    expanded = os.path.expandvars(value)
    left = re.search(r"\$\{?([A-Za-z_][A-Za-z0-9_]*)", expanded)
    if left:
        raise AldaError(f"{where} uses the environment variable {left.group(1)}, which is "
                        "not set")
    return expanded


def _run_name(point: dict[str, Any], short: dict[str, str]) -> str:
    parts = []
    for key, value in point.items():
        text = _value_text(value)
        parts.append(text if key in ("env.task", "agent_name") else
                     f"seed{text}" if key == "train.seed" else f"{short[key]}={text}")
    return re.sub(r"[^A-Za-z0-9_.=+-]", "_", "__".join(parts))


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file: every key, every run's config, every task and
    agent. Raises one AldaError naming the first problem; nothing is started."""
    path = Path(path)
    if not path.is_file():
        raise AldaError(f"sweep file not found: {path}")
    text = path.read_text()
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise AldaError(f"{path} is not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise AldaError(f"{path}: a sweep file is a mapping of {', '.join(SWEEP_KEYS)}")
    for key in data:
        if key not in SWEEP_KEYS:
            raise _unknown("sweep key", key, SWEEP_KEYS)
    resources = data.get("resources") or {}
    budget = data.get("budget") or {}
    for key in resources:
        if key not in RESOURCE_KEYS:
            raise _unknown("resource", key, RESOURCE_KEYS)
    for key in budget:
        if key not in BUDGET_KEYS:
            raise _unknown("budget key", key, BUDGET_KEYS)
    cpus, gpus = float(resources.get("cpus", 1)), float(resources.get("gpus", 0))
    if cpus <= 0 or gpus < 0 or (gpus > 1 and gpus != int(gpus)):
        raise AldaError(f"resources: cpus must be > 0 and gpus >= 0 (a fraction only below "
                        f"1), got cpus={cpus:g}, gpus={gpus:g}")
    max_retries = int(data.get("max_retries", 2))
    if max_retries < 0:
        raise AldaError(f"max_retries must be >= 0, got {max_retries}")

    axes: dict[str, list[Any]] = {}
    for key, config_key in (("tasks", "env.task"), ("agents", "agent_name"),
                            ("seeds", "train.seed")):
        if key in data:
            axes[config_key] = _as_list(data[key], key)
    for key, values in (data.get("grid") or {}).items():
        axes[str(key)] = _as_list(values, f"grid.{key}")
    settings = data.get("settings") or {}
    if not isinstance(settings, dict):
        raise AldaError("sweep key 'settings' is a mapping of config keys to values")
    shared = [f"{k}={_value_text(_expand(v, f'settings.{k}'))}" for k, v in settings.items()]
    shared += [f"train.{k}={v}" for k, v in budget.items()]
    per_agent = data.get("agent_settings") or {}
    if not isinstance(per_agent, dict) or not all(isinstance(v, dict)
                                                  for v in per_agent.values()):
        raise AldaError("sweep key 'agent_settings' maps agent names to config settings")
    for agent in per_agent:
        if str(agent) not in [str(a) for a in axes.get("agent_name", [])]:
            raise AldaError(f"agent_settings names {agent!r}, which is not among the sweep's "
                            "agents")
    threads = max(1, int(cpus))
    preset = data.get("preset", "cpu")
    if isinstance(preset, dict):  # each agent's own preset (its agent-specific settings)
        agents = [str(a) for a in axes.get("agent_name", [])]
        missing = [a for a in agents if a not in preset]
        if not agents or missing:
            raise AldaError("preset maps agents to presets, so every agent of the sweep "
                            f"needs one; missing: {', '.join(missing) or 'an agents list'}")

    short = {k: k.rsplit(".", 1)[-1] for k in axes}
    if len(set(short.values())) < len(short):  # two keys end alike: name them in full
        short = {k: k for k in axes}
    runs = []
    for combo in itertools.product(*axes.values()) if axes else [()]:
        point = dict(zip(axes, combo))
        own = per_agent.get(point.get("agent_name"), {})
        overrides = shared + [f"{k}={_value_text(_expand(v, f'agent_settings.{k}'))}"
                              for k, v in own.items()]
        overrides += [f"{k}={_value_text(v)}" for k, v in point.items()] + [
            f"train.threads={threads}"]
        chosen = preset[str(point["agent_name"])] if isinstance(preset, dict) else preset
        if isinstance(chosen, dict):  # the agent's preset per task
            task = str(point.get("env.task"))
            if task not in chosen:
                raise AldaError(f"preset of {point['agent_name']} names no preset for "
                                f"task {task}; it has {', '.join(map(str, chosen))}")
            chosen = chosen[task]
        runs.append(RunSpec(_run_name(point, short) or "run", str(chosen), overrides))
    _validate_runs(runs)
    return Sweep(str(data.get("name", path.stem)), runs, cpus, gpus, max_retries, text)


def _validate_runs(runs: list[RunSpec]) -> None:
    from alda.envs.dmc import parse_task
    from alda.train import make_config

    names = [r.name for r in runs]
    if len(set(names)) < len(names):
        raise AldaError("two grid points would share a run directory name: "
                        f"{sorted(n for n in set(names) if names.count(n) > 1)[0]}")
    tasks = set()
    for r in runs:
        try:
            cfg = make_config(r.preset, r.overrides)
        except AldaError as exc:
            raise AldaError(f"run {r.name}: {exc}") from None
        tasks.add(cfg.env.task)
    for task in sorted(tasks):
        parse_task(task)


# ------------------------------------------------------------------------ run directories
def run_state(run: Path) -> str:
    """done (summary.json written at its end), resumable (a checkpoint), aborted (a
    directory with no checkpoint yet) or new."""
    if (run / "summary.json").is_file():
        return "done"
    if list((run / "checkpoints").glob("step_*.pt")):
        return "resumable"
    if run.exists() and any(run.iterdir()):
        return "aborted"
    return "new"


def check_root(root: Path, sweep: Sweep) -> None:
    """ROOT holds this sweep's runs or nothing yet; another sweep file's is refused."""
    saved = root / "sweep.yaml"
    if saved.is_file():
        if hashlib.sha256(saved.read_bytes()).hexdigest() != sweep.digest:
            raise AldaError(f"{root} holds the runs of another sweep file ({saved} differs "
                            "from this one); use another --out, or the sweep file it was "
                            "started with")
        return
    if root.is_dir():
        names = {r.name for r in sweep.runs}
        foreign = [p.name for p in root.iterdir() if not p.name.startswith(".")
                   and p.name not in names and p.name != "report"]
        if foreign:
            raise AldaError(f"{root} already holds other files ({', '.join(sorted(foreign)[:3])}"
                            "); a sweep needs its own --out folder")


def check_resources(sweep: Sweep, nodes: list[dict[str, float]]) -> None:
    """Some node must offer one run's CPUs and GPUs."""
    if not any(n.get("CPU", 0) >= sweep.cpus and n.get("GPU", 0) >= sweep.gpus for n in nodes):
        have = ", ".join(f"{n.get('CPU', 0):g} CPUs/{n.get('GPU', 0):g} GPUs" for n in nodes)
        raise AldaError(f"no node can run one of this sweep's runs: each needs "
                        f"{sweep.cpus:g} CPUs and {sweep.gpus:g} GPUs; the nodes have {have}")


def local_resources() -> list[dict[str, float]]:
    """What a local Ray instance started here would offer."""
    gpus = 0
    with contextlib.suppress(Exception):
        import torch

        gpus = torch.cuda.device_count()
    return [{"CPU": float(os.cpu_count() or 1), "GPU": float(gpus)}]


# -------------------------------------------------------------------------------- leases
def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class Lease:
    """The right to run one run directory: `ROOT/.leases/<name>.json` with host, pid, a
    token and a heartbeat refreshed by a thread. Stale when its process is gone (same
    host) or its heartbeat is older than LEASE_TIMEOUT_S (any host)."""

    def __init__(self, path: Path):
        self.path, self.token = path, uuid.uuid4().hex
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _record(self) -> bytes:
        return json.dumps({"host": socket.gethostname(), "pid": os.getpid(),
                           "token": self.token, "heartbeat": time.time()}).encode()

    @staticmethod
    def holder(path: Path) -> dict[str, Any] | None:
        """The live holder of a lease file, or None when absent or stale."""
        try:
            held = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        if held.get("host") == socket.gethostname() and not _pid_alive(int(held["pid"])):
            return None
        if time.time() - float(held.get("heartbeat", 0)) > LEASE_TIMEOUT_S:
            return None
        return held

    @classmethod
    def acquire(cls, path: Path) -> Lease | None:
        lease = cls(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if cls.holder(path) is not None:
                return None
            lease._write()  # replace the stale one
        else:
            with os.fdopen(fd, "wb") as f:
                f.write(lease._record())
        time.sleep(0.05)  # two takers of one stale lease: the last writer keeps it
        try:
            if json.loads(path.read_text()).get("token") != lease.token:
                return None
        except (OSError, ValueError):
            return None
        lease._thread = threading.Thread(target=lease._beat, daemon=True)
        lease._thread.start()
        return lease

    def _write(self) -> None:
        tmp = self.path.with_name(self.path.name + f".{self.token}.tmp")
        tmp.write_bytes(self._record())
        os.replace(tmp, self.path)

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            with contextlib.suppress(OSError):
                self._write()

    def release(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError, ValueError):
            if json.loads(self.path.read_text()).get("token") == self.token:
                self.path.unlink()


# ------------------------------------------------------------------------- one run (task)
def execute_run(root: str, spec: dict[str, Any]) -> dict[str, Any]:
    """Run one grid point to its end, in this process: a new run, or `--resume` of an
    unfinished one. Returns {"status": done | busy | stopped}; raises when training
    fails (the driver retries)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from alda.runtime import tune_allocator
    from alda.train import Trainer, make_config, resume_config

    tune_allocator()
    root_dir, name = Path(root), spec["name"]
    lease = Lease.acquire(root_dir / ".leases" / f"{name}.json")
    if lease is None:
        return {"status": "busy"}
    run = root_dir / name
    log = root_dir / ".logs" / f"{name}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    try:
        state = run_state(run)
        if state == "done":
            return {"status": "done"}
        with open(log, "a", buffering=1) as out, contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(out):
            print(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {state} run on "
                  f"{socket.gethostname()} pid {os.getpid()}", flush=True)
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
                    trainer = Trainer(make_config(spec["preset"], spec["overrides"]), run)
                result = trainer.run()
            except Exception as exc:  # into the run's log, for the driver's report
                print(f"alda: error: {type(exc).__name__}: {exc}", flush=True)
                raise
        return {"status": "stopped" if result.get("stopped") else "done"}
    finally:
        lease.release()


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
    state: str = "queued"  # queued, running, waiting (alive elsewhere), done, failed
    attempts: int = 0
    error: str = ""


def progress_table(root: Path, sweep: Sweep, status: dict[str, Status]) -> str:
    counts = {s: sum(1 for x in status.values() if x.state == s)
              for s in ("queued", "running", "waiting", "done", "failed")}
    lines = [f"sweep {sweep.name}: " + ", ".join(f"{v} {k}" for k, v in counts.items() if v),
             f"{'run':<44} {'state':<8} {'step':>7} {'steps/s':>8}  latest evaluation"]
    for spec in sweep.runs:
        st, p = status[spec.name], run_progress(root / spec.name)
        evals = ", ".join(f"{k} {v:.1f}" for k, v in (p.get("eval") or {}).items())
        step = str(p["step"]) if "step" in p else "-"
        rate = f"{p['steps_per_s']:.2f}" if "steps_per_s" in p else "-"
        tries = f" (attempt {st.attempts})" if st.attempts > 1 else ""
        lines.append(f"{spec.name[:44]:<44} {st.state:<8} {step:>7} {rate:>8}  {evals}{tries}")
    return "\n".join(lines)


# -------------------------------------------------------------------------------- driver
def run_sweep(path: str | Path, root: str | Path, address: str | None = None,
              refresh_s: float = 30.0, report: bool = True) -> int:
    """Validate, then run every unfinished grid point on Ray; 0 when all are done."""
    sweep = load_sweep(path)
    root = Path(root)
    check_root(root, sweep)
    if address is None:
        check_resources(sweep, local_resources())
    try:
        import ray
    except ImportError:
        raise AldaError("alda sweep needs Ray: pip install 'ray>=2.9' (or the project's "
                        "'[sweep]' extra)") from None
    ray.init(address=address, include_dashboard=False, log_to_driver=False)
    try:
        if address is not None:
            check_resources(sweep, [n["Resources"] for n in ray.nodes() if n.get("Alive")])
        root.mkdir(parents=True, exist_ok=True)
        if not (root / "sweep.yaml").exists():
            (root / "sweep.yaml").write_text(sweep.text)
        return _drive(ray, root, sweep, refresh_s, report)
    finally:
        ray.shutdown()


def _drive(ray: Any, root: Path, sweep: Sweep, refresh_s: float, report: bool) -> int:
    task = ray.remote(execute_run).options(num_cpus=sweep.cpus, num_gpus=sweep.gpus,
                                           max_retries=0)
    status = {s.name: Status() for s in sweep.runs}
    specs = {s.name: s for s in sweep.runs}
    futures: dict[Any, str] = {}
    retry_at: dict[str, float] = {}

    def submit(name: str) -> None:
        status[name].attempts += 1
        status[name].state = "running"
        spec = specs[name]
        futures[task.remote(str(root), {"name": name, "preset": spec.preset,
                                        "overrides": spec.overrides})] = name

    for name in specs:
        if run_state(root / name) == "done":
            status[name].state = "done"  # skipped: never opened for writing
        elif Lease.holder(root / ".leases" / f"{name}.json") is not None:
            status[name].state, retry_at[name] = "waiting", time.time()
        else:
            submit(name)
    print(progress_table(root, sweep, status), flush=True)
    last_print = time.time()
    while futures or retry_at:
        ready, _ = ray.wait(list(futures), num_returns=1, timeout=min(refresh_s, 5.0))
        changed = False
        for ref in ready:
            name = futures.pop(ref)
            changed = True
            try:
                result = ray.get(ref)
            except Exception as exc:  # the task raised, or its worker died
                message = str(exc).strip().splitlines()
                status[name].error = message[-1] if message else type(exc).__name__
                if status[name].attempts <= sweep.max_retries:
                    submit(name)
                else:
                    status[name].state = "failed"
                continue
            if result["status"] == "done":
                status[name].state = "done"
            elif result["status"] == "busy":  # alive elsewhere: look again later
                status[name].state, retry_at[name] = "waiting", time.time() + 10
                status[name].attempts -= 1
            else:  # stopped by a signal to its worker: resume it
                submit(name)
        for name, when in list(retry_at.items()):
            if time.time() >= when:
                del retry_at[name]
                if run_state(root / name) == "done":
                    status[name].state = "done"
                elif Lease.holder(root / ".leases" / f"{name}.json") is None:
                    submit(name)
                else:
                    retry_at[name] = time.time() + 10
                changed = True
        if changed or time.time() - last_print >= refresh_s:
            print(progress_table(root, sweep, status), flush=True)
            last_print = time.time()
    failed = [n for n, s in status.items() if s.state == "failed"]
    for name in failed:
        print(f"\nrun {name} failed after {status[name].attempts} attempts: "
              f"{status[name].error}\nlast lines of {root / '.logs' / (name + '.log')}:")
        print("\n".join("  " + line for line in last_lines(root / ".logs" / f"{name}.log")))
    done = [root / n for n, s in status.items() if s.state == "done"]
    if report and done:
        from alda.report import report as write_report

        write_report([str(p) for p in done], root / "report")
        print(f"report over {len(done)} runs: {root / 'report' / 'report.md'}")
    print(f"sweep {sweep.name}: {len(done)} done, {len(failed)} failed")
    return 0 if not failed else 1
