"""alda sweep: validation before anything starts, leases, and sweeps/smoke.yaml on a local
Ray instance killed midway (driver and one worker, SIGKILL) and run again."""

import contextlib
import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from alda.errors import AldaError
from alda.sweep import Lease, check_root, load_sweep, run_state, run_sweep

SMOKE = Path(__file__).resolve().parents[1] / "sweeps" / "smoke.yaml"


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "sweep.yaml"
    path.write_text(text)
    return path


BASE = "tasks: [cartpole-balance]\nagents: [alda]\nseeds: [1]\n"


@pytest.mark.parametrize("text, message", [
    (BASE + "seeeds: [2]\n", "unknown sweep key 'seeeds' (did you mean seeds?)"),
    ("tasks: [cartpole-balance]\nagents: [alda, dreamer]\n", "unknown agent 'dreamer'"),
    ("tasks: [cartpole-juggle]\nagents: [alda]\n", "unknown task 'cartpole-juggle'"),
    (BASE + "grid:\n  agent.betta: [1, 10]\n", "unknown config key 'agent.betta'"),
    (BASE + "resources:\n  cpu: 1\n", "unknown resource 'cpu' (did you mean cpus?)"),
    (BASE + "budget:\n  hours: 3\n", "unknown budget key 'hours'"),
    (BASE + "resources:\n  gpus: 1.5\n", "a fraction only below 1"),
    ("tasks: [cartpole-balance]\ngrid:\n  agent_name: []\n", "is an empty list"),
])
def test_a_bad_sweep_file_is_one_clear_error(tmp_path, text, message):
    with pytest.raises(AldaError, match=re.escape(message)):
        load_sweep(write(tmp_path, text))


def test_the_grid_expands_every_axis_into_named_runs(tmp_path):
    sweep = load_sweep(write(tmp_path, BASE.replace("[1]", "[1, 2]") +
                             "grid:\n  agent.beta: [10, 100]\nbudget:\n  steps: 50\n"))
    assert [r.name for r in sweep.runs] == [
        "cartpole-balance__alda__seed1__beta=10", "cartpole-balance__alda__seed1__beta=100",
        "cartpole-balance__alda__seed2__beta=10", "cartpole-balance__alda__seed2__beta=100"]
    assert "agent.beta=100" in sweep.runs[1].overrides
    assert "train.steps=50" in sweep.runs[0].overrides


def test_a_refused_sweep_starts_nothing(tmp_path):
    import ray

    root = tmp_path / "root"
    bad = write(tmp_path, BASE + "resources:\n  cpus: 4096\n")
    with pytest.raises(AldaError, match="no node can run one of this sweep's runs: each "
                                        "needs 4096 CPUs"):
        run_sweep(bad, root)
    assert not root.exists() and not ray.is_initialized()


def test_a_root_of_another_sweep_is_refused(tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    (root / "sweep.yaml").write_text("name: other\n")
    with pytest.raises(AldaError, match="holds the runs of another sweep file"):
        check_root(root, load_sweep(write(tmp_path, BASE)))
    (root / "sweep.yaml").unlink()
    (root / "my-notes").mkdir()
    with pytest.raises(AldaError, match="already holds other files"):
        check_root(root, load_sweep(write(tmp_path, BASE)))


def test_a_live_lease_blocks_and_a_dead_ones_does_not(tmp_path):
    path = tmp_path / "run.json"
    first = Lease.acquire(path)
    assert first is not None and Lease.acquire(path) is None  # held by this live process
    first.release()
    assert not path.exists()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    held = json.loads(Lease(path)._record())
    path.write_text(json.dumps({**held, "pid": int(dead)}))
    taken = Lease.acquire(path)  # its process is gone: stale
    assert taken is not None
    taken.release()
    path.write_text(json.dumps({**held, "host": "elsewhere", "heartbeat": time.time() - 1e4}))
    assert Lease.acquire(path) is not None  # no heartbeat for hours: stale


def _snapshot(run: Path) -> dict[str, tuple[int, int]]:
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for p in run.rglob("*")
            if p.is_file()}


def _lease_pid(root: Path, name: str) -> int | None:
    try:
        return int(json.loads((root / ".leases" / f"{name}.json").read_text())["pid"])
    except (OSError, ValueError, KeyError):
        return None


def test_smoke_sweep_killed_midway_finishes_every_run_exactly_once(tmp_path):
    root = tmp_path / "smoke"
    cmd = [sys.executable, "-m", "alda.cli", "sweep", str(SMOKE), "--out", str(root),
           "--refresh", "5"]
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    names = [r.name for r in load_sweep(SMOKE).runs]
    driver = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, start_new_session=True)
    victim = None
    deadline = time.time() + 400
    # Midway: one run done, another alive past its first checkpoint.
    while time.time() < deadline and driver.poll() is None and victim is None:
        time.sleep(0.2)
        if not any(run_state(root / n) == "done" for n in names):
            continue
        for n in names:
            pid = _lease_pid(root, n)
            if pid and run_state(root / n) == "resumable":
                victim = (n, pid)
                break
    assert victim is not None, driver.communicate()[0] if driver.poll() is not None else ""
    os.kill(victim[1], signal.SIGKILL)  # one worker
    time.sleep(1.0)
    os.kill(driver.pid, signal.SIGKILL)  # the driver
    driver.wait()
    time.sleep(3.0)  # the Ray instance it started follows it down
    finished = {n: _snapshot(root / n) for n in names if run_state(root / n) == "done"}
    assert finished and victim[0] not in finished

    # What of that Ray instance outlives its driver (its dashboard and runtime-env agents)
    # is in the driver's process group.
    with contextlib.suppress(ProcessLookupError):
        os.killpg(driver.pid, signal.SIGKILL)
    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    assert "sweep smoke: 4 done, 0 failed" in again.stdout
    for n in names:
        run = root / n
        assert run_state(run) == "done"
        with open(run / "train.csv", newline="") as f:
            steps = [int(r["step"]) for r in csv.DictReader(f)]
        assert steps == sorted(set(steps)) and steps[-1] == 120  # one run, no repeated rows
        with open(run / "eval.csv", newline="") as f:
            keys = [(r["step"], r["suite"], r["policy"]) for r in csv.DictReader(f)]
        assert len(keys) == len(set(keys))
    for n, before in finished.items():  # the second invocation did not touch them
        assert _snapshot(root / n) == before
    assert sorted(p.name for p in root.iterdir() if not p.name.startswith(".")) == sorted(
        names + ["report", "sweep.yaml"])
    assert not list((root / ".leases").iterdir())
    assert (root / "report" / "report.md").is_file()


@pytest.mark.parametrize("path", sorted(SMOKE.parent.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_sweep_file_validates(path, tmp_path, monkeypatch):
    from PIL import Image

    Image.new("RGB", (16, 16)).save(tmp_path / "place.jpg")
    monkeypatch.setenv("PLACES365_DIR", str(tmp_path))  # SVEA's overlay images
    sweep = load_sweep(path)
    assert sweep.runs and len({r.name for r in sweep.runs}) == len(sweep.runs)


def test_main_sweep_is_the_papers_grid_with_each_agents_preset(tmp_path, monkeypatch):
    monkeypatch.setenv("PLACES365_DIR", str(tmp_path))
    from PIL import Image

    Image.new("RGB", (16, 16)).save(tmp_path / "place.jpg")
    runs = {r.name: r for r in load_sweep(SMOKE.parent / "main.yaml").runs}
    assert len(runs) == 4 * 6 * 5
    assert runs["finger-spin__alda__seed3"].preset == "finger_spin"
    assert runs["finger-spin__darla__seed3"].preset == "darla_finger_spin"
    assert f"agent.overlay_images={tmp_path}" in runs["walker-walk__svea__seed1"].overrides


@pytest.mark.parametrize("text, message", [
    (BASE + "agent_settings:\n  svea:\n    agent.shift_pad: 2\n",
     "agent_settings names 'svea', which is not among the sweep's agents"),
    (BASE + "preset:\n  sac: sac_walker_walk\n", "missing: alda"),
    (BASE + "settings:\n  env.videos: ${ALDA_TEST_UNSET_DIR}\n",
     "uses the environment variable ALDA_TEST_UNSET_DIR, which is not set"),
])
def test_presets_and_settings_per_agent_are_checked(tmp_path, text, message):
    with pytest.raises(AldaError, match=re.escape(message)):
        load_sweep(write(tmp_path, text))


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="needs a machine without CUDA")
def test_a_run_that_keeps_failing_is_retried_then_reported_and_the_others_finish(tmp_path):
    # train.device=cuda passes validation and fails when the run starts, on this machine.
    text = SMOKE.read_text().replace("agents: [alda, sac]", "agents: [alda]").replace(
        "seeds: [1, 2]", "seeds: [1]").replace("max_retries: 2", "max_retries: 1")
    text = text.replace("  steps: 120", "  steps: 40")
    text += "grid:\n  train.device: [cpu, cuda]\n"
    path = write(tmp_path, text)
    out = subprocess.run([sys.executable, "-m", "alda.cli", "sweep", str(path), "--out",
                          str(tmp_path / "root"), "--no-report"], capture_output=True,
                         text=True, timeout=600,
                         env=dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")))
    assert out.returncode == 1, out.stdout[-2000:] + out.stderr[-2000:]
    failed = "cartpole-balance__alda__seed1__device=cuda"
    assert f"run {failed} failed after 2 attempts" in out.stdout
    assert "train.device=cuda but CUDA is not available" in out.stdout  # its last log lines
    assert "sweep smoke: 1 done, 1 failed" in out.stdout
    assert run_state(tmp_path / "root" / "cartpole-balance__alda__seed1__device=cpu") == "done"
