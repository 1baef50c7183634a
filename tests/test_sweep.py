"""alda sweep: validation before anything starts, leases, adopting only runs of the grid
point's config, the driver's report, and sweeps/smoke.yaml on a local Ray instance killed
midway (driver and one worker, SIGKILL) and run again."""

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
import yaml

from alda import cli
from alda.errors import AldaError
from alda.run.directory import COMMAND_ENV
from alda.run.lease import Lease
from alda.sweep.driver import _drive, run_sweep, workers_at_driver_priority
from alda.sweep.execution import (
    WORKER_NICENESS_ENV,
    execute_run,
    niceness_warning,
    stop_file,
    thread_niceness,
)
from alda.sweep.root import ABSENT, check_root, config_mismatch, run_state
from alda.sweep.spec import load_sweep, select_runs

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


@pytest.mark.parametrize("text, message", [
    (BASE + "resources:\n  cpus: abc\n", 'resources.cpus must be a number > 0, got "abc"'),
    (BASE + "resources: [1]\n", "sweep key 'resources' must be a mapping (cpus and gpus of "
                                 "one run, e.g. {cpus: 2, gpus: 0.5}), got [1]"),
    (BASE + "max_retries: many\n", 'max_retries must be a whole number >= 0, got "many"'),
    (BASE + "max_retries: -1\n", "max_retries must be a whole number >= 0, got -1"),
    (BASE + "max_retries: 1.5\n", "max_retries must be a whole number >= 0, got 1.5"),
    (BASE + "grid: [1, 2]\n", "sweep key 'grid' must be a mapping (config keys to lists of "
                               "values, e.g. {agent.beta: [1, 10]}), got [1, 2]"),
    (BASE + "settings: [a]\n", "sweep key 'settings' must be a mapping (config keys to "
                                'values, e.g. {train.batch_size: 128}), got ["a"]'),
    (BASE + "budget:\n  steps: abc\n",
     'budget.steps must be a whole number of agent steps from 1 to 10**9, got "abc"'),
    (BASE + "budget: [1]\n", "sweep key 'budget' must be a mapping"),
    (BASE + "resources:\n  cpus: .nan\n", "resources.cpus must be a number > 0, got NaN"),
    (BASE + "1: 2\n", "unknown sweep key '1'; accepted: name, preset"),
    ("", "a sweep file is a mapping of name, preset, tasks, agents, seeds, grid, settings, "
         "agent_settings, resources, budget, max_retries, imports; got an empty file"),
    ("- tasks: [cartpole-balance]\n", "a sweep file is a mapping of name, preset, tasks, "
                                       "agents, seeds, grid, settings, agent_settings, "
                                       "resources, budget, max_retries, imports; got a list"),
], ids=["cpus-abc", "resources-list", "retries-many", "retries-negative", "retries-float",
        "grid-list", "settings-list", "steps-abc", "budget-list", "cpus-nan", "key-number",
        "empty-file", "yaml-list"])
def test_a_bad_value_is_one_error_naming_the_key_the_value_and_what_is_accepted(
        tmp_path, text, message):
    with pytest.raises(AldaError, match=re.escape(message)) as caught:
        load_sweep(write(tmp_path, text))
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize("grid, message", [
    ("grid:\n  agent.beta: [10, 10.0]\n",
     "grid.agent.beta lists 10 and 10.0, one value once validated (agent.beta=10.0): grid "
     "points cartpole-balance__alda__seed1__beta=10 and cartpole-balance__alda__seed1__beta="
     "10.0 would be two runs of one config; list each value once"),
    ("seeds: [1, 1]\n", "seeds lists 1 twice: grid points cartpole-balance__alda__seed1 and "
                        "cartpole-balance__alda__seed1 would be two runs of one config"),
], ids=["beta-10-and-10.0", "seed-twice"])
def test_grid_values_equal_once_validated_are_refused(tmp_path, grid, message):
    text = "tasks: [cartpole-balance]\nagents: [alda]\n" + (
        grid if grid.startswith("seeds") else "seeds: [1]\n" + grid)
    with pytest.raises(AldaError, match=re.escape(message)):
        load_sweep(write(tmp_path, text))


def _tree(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


@pytest.mark.parametrize("case", ["out-is-a-file", "out-under-a-file", "refresh-negative",
                                  "refresh-zero"])
def test_a_bad_out_or_refresh_is_one_line_before_ray_starts(tmp_path, capsys, case):
    import ray

    sweep = write(tmp_path, BASE)
    (tmp_path / "notes.txt").write_text("mine\n")
    out = {"out-is-a-file": tmp_path / "notes.txt",
           "out-under-a-file": tmp_path / "notes.txt" / "root"}.get(case, tmp_path / "root")
    refresh = {"refresh-negative": "-1", "refresh-zero": "0"}.get(case, "30")
    before = _tree(tmp_path)
    capsys.readouterr()
    assert cli.main(["sweep", str(sweep), "--out", str(out), "--refresh", refresh]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("alda: error: "), err
    assert "Traceback" not in err
    expected = {"out-is-a-file": f"--out {out} is a file, not a folder",
                "out-under-a-file": f"--out {out} lies under {tmp_path / 'notes.txt'}, which "
                                    "is a file, not a folder",
                "refresh-negative": "--refresh must be a number of seconds > 0, got -1",
                "refresh-zero": "--refresh must be a number of seconds > 0, got 0"}[case]
    assert expected in lines[0]
    assert not ray.is_initialized()
    assert _tree(tmp_path) == before and (tmp_path / "notes.txt").read_text() == "mine\n"


def _place_run(run: Path, config: dict, summary: bool = True) -> None:
    """A finished-looking run directory put there by hand."""
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    (run / "eval.csv").write_text("step,suite,policy,return_mean\n0,train,agent,1.0\n")
    if summary:
        (run / "summary.json").write_text(json.dumps({"step": 40}))


def _other_seed(config: dict, seed: int = 2) -> dict:
    return {**config, "train": {**config["train"], "seed": seed}}


def test_a_run_of_another_config_at_a_grid_points_path_is_a_mismatch(tmp_path):
    spec = load_sweep(write(tmp_path, BASE + "budget:\n  steps: 50\n")).runs[0]
    run = tmp_path / "root" / spec.name
    _place_run(run, _other_seed(spec.config))
    assert config_mismatch(run, spec.config) == [("train.seed", 2, 1)]
    # What a resume may change is no mismatch: a raised budget, threads, device.
    resumed = {**spec.config, "train": {**spec.config["train"], "steps": 500, "threads": 8,
                                        "device": "cuda"}}
    (run / "config.yaml").write_text(yaml.safe_dump(resumed, sort_keys=False))
    assert config_mismatch(run, spec.config) == []
    # A reworded note (a preset's free text) changes nothing the run computes.
    (run / "config.yaml").write_text(yaml.safe_dump({**resumed, "note": "reworded"},
                                                    sort_keys=False))
    assert config_mismatch(run, spec.config) == []
    (run / "config.yaml").unlink()
    assert config_mismatch(run, spec.config) == [("config.yaml", "missing", ABSENT)]
    assert config_mismatch(tmp_path / "root" / "nothing-here", spec.config) == []


def test_a_run_written_before_the_speed_section_is_its_grid_points_run(tmp_path):
    spec = load_sweep(write(tmp_path, BASE + "budget:\n  steps: 50\n")).runs[0]
    assert "speed" in spec.config  # the grid point as config.yaml holds it now
    # The same run, as a run of the older layout recorded it: the speed keys under agent.
    speed = spec.config["speed"]
    old = {k: v for k, v in spec.config.items() if k != "speed"}
    old["agent"] = {**spec.config["agent"], **speed, "reuse_encoder_pass": True}  # removed
    run = tmp_path / "root" / spec.name
    _place_run(run, old)
    assert config_mismatch(run, spec.config) == []
    # ... and a real difference inside it is still one.
    old["agent"]["channels_last_layers"] = ["encoder.convs.0"]
    (run / "config.yaml").write_text(yaml.safe_dump(old, sort_keys=False))
    assert config_mismatch(run, spec.config) == [
        ("speed.channels_last_layers", ["encoder.convs.0"], [])]


def test_the_task_leaves_a_mismatched_run_untouched(tmp_path, monkeypatch):
    monkeypatch.delenv(COMMAND_ENV, raising=False)  # restored after the test
    spec = load_sweep(write(tmp_path, BASE + "budget:\n  steps: 50\n")).runs[0]
    root = tmp_path / "root"
    _place_run(root / spec.name, _other_seed(spec.config), summary=False)  # "aborted"
    before = _snapshot(root / spec.name)
    result = execute_run(str(root), {"name": spec.name, "preset": spec.preset,
                                     "overrides": spec.overrides})
    assert result == {"status": "mismatch", "differences": [("train.seed", 2, 1)]}
    assert _snapshot(root / spec.name) == before and not (root / ".aborted").exists()
    assert not list((root / ".leases").iterdir())
    # A run the worker starts records the grid point as its command, not Ray's argv.
    assert os.environ[COMMAND_ENV].startswith(
        f"alda sweep grid point {spec.name} of {root}: alda train --config {spec.preset} "
        f"--out {root / spec.name} ")


class _NoRay:
    """Stands in for Ray where the driver must start no task."""

    def remote(self, fn):
        return self

    def options(self, **kwargs):
        return self

    def wait(self, refs, **kwargs):
        raise AssertionError("no task should run")


def test_the_driver_reports_a_mismatch_and_neither_counts_nor_touches_it(tmp_path, capsys):
    sweep = load_sweep(write(tmp_path, BASE.replace("[1]", "[1, 3]")))
    root = tmp_path / "root"
    mine, other = sweep.runs
    _place_run(root / mine.name, mine.config)  # this grid point's run, finished
    _place_run(root / other.name, _other_seed(other.config))  # seed 2 where seed 3 goes
    before = {n: _snapshot(root / n) for n in (mine.name, other.name)}
    assert _drive(_NoRay(), root, sweep, 30.0, report=False) == 1
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith(other.name))
    assert "mismatch" in row and "train.seed: 2 in the run, 3 in the sweep" in row
    assert f"run {other.name} not adopted: {root / other.name} holds a run of another " \
           "config (train.seed: 2 in the run, 3 in the sweep)" in out
    assert out.strip().splitlines()[-1] == "sweep sweep: 1 done, 0 failed, 1 mismatch"
    assert {n: _snapshot(root / n) for n in before} == before


def test_a_stale_lease_of_a_finished_run_is_cleared_and_a_live_one_kept(tmp_path, capsys):
    # A worker killed between writing summary.json and releasing its lease leaves it.
    sweep = load_sweep(write(tmp_path, BASE.replace("[1]", "[1, 3]")))
    root = tmp_path / "root"
    for spec in sweep.runs:
        _place_run(root / spec.name, spec.config)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    stale, live = (root / ".leases" / f"{s.name}.json" for s in sweep.runs)
    held = json.loads(Lease(stale)._record())
    stale.parent.mkdir()
    stale.write_text(json.dumps({**held, "pid": int(dead)}))
    live.write_text(json.dumps(held))  # this process: alive
    before = {s.name: _snapshot(root / s.name) for s in sweep.runs}
    assert _drive(_NoRay(), root, sweep, 30.0, report=False) == 0
    assert not stale.exists() and live.exists()
    assert {s.name: _snapshot(root / s.name) for s in sweep.runs} == before
    assert "sweep sweep: 2 done, 0 failed, 0 mismatch" in capsys.readouterr().out


def test_the_drivers_report_line_counts_the_runs_the_report_holds(tmp_path, capsys,
                                                                   monkeypatch):
    import alda.report.command

    sweep = load_sweep(write(tmp_path, BASE.replace("[1]", "[1, 3]")))
    root = tmp_path / "root"
    for spec in sweep.runs:
        _place_run(root / spec.name, spec.config)
    given = []

    def fake_report(paths, out, **kwargs):  # the report leaves one run out
        given.append(paths)
        return {"runs": 1, "loaded": len(paths), "figures": []}

    monkeypatch.setattr(alda.report.command, "report", fake_report)
    assert _drive(_NoRay(), root, sweep, 30.0, report=True) == 0
    out = capsys.readouterr().out
    assert len(given[0]) == 2
    assert f"report over 1 run (1 of the 2 done runs left out, see report.md): " \
           f"{root / 'report' / 'report.md'}" in out
    assert out.strip().splitlines()[-1] == \
        "sweep sweep: 2 done, 0 failed, 0 mismatch, 1 in the report"

    def no_report(paths, out, **kwargs):
        raise AldaError("alda report needs at least one run directory")

    monkeypatch.setattr(alda.report.command, "report", no_report)
    assert _drive(_NoRay(), root, sweep, 30.0, report=True) == 0
    out = capsys.readouterr().out
    assert "no report: alda report needs at least one run directory" in out
    assert out.strip().splitlines()[-1] == "sweep sweep: 2 done, 0 failed, 0 mismatch, no report"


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
    # Comments and layout may change under a sweep; a value may not, and the error names
    # the keys that changed.
    (root / "sweep.yaml").write_text("# started with this comment\n" + BASE.replace(": ", ":  "))
    check_root(root, load_sweep(write(tmp_path, BASE)))
    (root / "sweep.yaml").write_text(BASE.replace("seeds: [1]", "seeds: [1, 2]"))
    with pytest.raises(AldaError, match=r"differs from this one in seeds\)"):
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


def _start_smoke_sweep(tmp_path: Path):
    """sweeps/smoke.yaml's driver started in its own session (its Ray instance in its
    process group): root, command, environment, run names and the driver's process."""
    root = tmp_path / "smoke"
    cmd = [sys.executable, "-m", "alda.cli", "sweep", str(SMOKE), "--out", str(root),
           "--refresh", "5"]
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    names = [r.name for r in load_sweep(SMOKE).runs]
    driver = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, start_new_session=True)
    return root, cmd, env, names, driver


@pytest.mark.slow
def test_smoke_sweep_killed_midway_finishes_every_run_exactly_once(tmp_path):
    root, cmd, env, names, driver = _start_smoke_sweep(tmp_path)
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
    # every attempt of every run trained at the driver's niceness, not Ray's +15
    headers = [line for n in names
               for line in (root / ".logs" / f"{n}.log").read_text().splitlines()
               if line.startswith("--- ")]
    assert len(headers) > len(names)  # the killed runs' attempts too
    assert all(line.endswith(f" nice {thread_niceness()}") for line in headers), headers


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


@pytest.mark.slow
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


def test_only_selects_grid_points_by_name_and_a_stray_pattern_is_one_error(tmp_path, capsys):
    path = write(tmp_path, "tasks: [cartpole-balance]\nagents: [alda, sac]\nseeds: [1, 2]\n")
    sweep = load_sweep(path)
    assert [r.name for r in select_runs(sweep, ["*__sac__*", "*alda__seed2"]).runs] == [
        "cartpole-balance__alda__seed2", "cartpole-balance__sac__seed1",
        "cartpole-balance__sac__seed2"]  # the file's order, not the patterns'
    assert select_runs(sweep, []) is sweep
    kept = select_runs(sweep, ["*seed1"])
    assert kept.digest == sweep.digest  # still the same sweep: one root takes every part
    with pytest.raises(AldaError, match=r"--only '\*__ppo__\*' matches none of the "
                       r"sweep's 4 runs.*cartpole-balance__alda__seed1"):
        select_runs(sweep, ["*__ppo__*"])
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out"), "--check",
                     "--only", "*__alda__*"]) == 0
    listed = [line.split(":")[0].strip() for line in capsys.readouterr().out.splitlines()[1:]]
    assert listed == ["cartpole-balance__alda__seed1", "cartpole-balance__alda__seed2"]
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out"),
                     "--only", "*__ppo__*"]) == 2
    assert "matches none" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # nothing started, nothing written


def test_a_driver_waiting_only_on_runs_held_elsewhere_sleeps_instead_of_spinning(
        tmp_path, monkeypatch):
    # ray.wait([]) returns at once: the driver that had only a lease held by another
    # process to wait on used a whole core. It must sleep until the run's next look.
    from alda.sweep import driver as sweep_module

    spec = load_sweep(write(tmp_path, BASE)).runs[0]
    driver = sweep_module._Driver(_NoRay(), tmp_path / "root", load_sweep(write(tmp_path, BASE)))
    driver.retry_at = {spec.name: time.time() + 3.0}
    naps = []
    monkeypatch.setattr(sweep_module.time, "sleep", lambda s: naps.append(s))
    looks = iter([False, False, True])

    def look_again():
        if next(looks):
            driver.retry_at.clear()
        return False

    monkeypatch.setattr(driver, "look_again", look_again)
    monkeypatch.setattr(sweep_module, "progress_table", lambda *a: "")
    driver.wait_all(refresh_s=30.0)  # _NoRay.wait would raise: no task is in flight
    assert len(naps) == 3 and all(0.0 < s <= 3.0 for s in naps)


def _checkpoints(tmp_path):
    from types import SimpleNamespace

    from alda.run.checkpoints import RunCheckpoints

    cfg = SimpleNamespace(train=SimpleNamespace(keep_checkpoints=2))
    return SimpleNamespace(checkpoints=RunCheckpoints(cfg, tmp_path / "run", parts=None))


def test_the_drivers_stop_request_reaches_the_run_once_even_after_its_own_signal(
        tmp_path, capsys):
    from alda.sweep.execution import stops_when_asked

    trainer = _checkpoints(tmp_path)
    path = tmp_path / "run.stop"
    with stops_when_asked(trainer, path, every_s=0.01):
        time.sleep(0.1)
        assert not trainer.checkpoints.stop_requested  # no file, no stop
        path.write_text("driver")
        deadline = time.time() + 5
        while not trainer.checkpoints.stop_requested and time.time() < deadline:
            time.sleep(0.01)
    assert trainer.checkpoints.stop_signal == signal.SIGTERM
    assert "the sweep's driver asked this run to stop" in capsys.readouterr().out

    # Ctrl-C reaches the run's process and its driver: the driver's request that follows
    # the run's own SIGINT is not a second signal ("stop at once" would lose the step).
    trainer = _checkpoints(tmp_path)
    trainer.checkpoints._on_signal(signal.SIGINT, None)
    with stops_when_asked(trainer, path, every_s=0.01):
        time.sleep(0.1)  # the watcher sees the file; it must not raise or re-request
    assert trainer.checkpoints.stop_signal == signal.SIGINT
    with pytest.raises(KeyboardInterrupt):  # a second real signal still stops at once
        trainer.checkpoints._on_signal(signal.SIGTERM, None)


def test_a_task_started_after_its_driver_was_stopped_returns_untouched(tmp_path):
    spec = load_sweep(write(tmp_path, BASE + "budget:\n  steps: 50\n")).runs[0]
    root = tmp_path / "root"
    (root / ".leases").mkdir(parents=True)
    (root / ".leases" / f"{spec.name}.stop").write_text("driver")
    assert execute_run(str(root), {"name": spec.name, "preset": spec.preset,
                                   "overrides": spec.overrides}) == {"status": "stopped"}
    assert not (root / spec.name).exists()  # nothing started, nothing written
    assert sorted(p.name for p in (root / ".leases").iterdir()) == [f"{spec.name}.stop"]


class _HeldRay:
    """Stands in for Ray: tasks are submitted and stay in flight until `end` gives them a
    result (a dict, or an exception for a worker that died)."""

    def __init__(self):
        self.submitted, self.results = [], {}

    def remote(self, fn):
        return self

    def options(self, **kwargs):
        return self

    def remote_call(self, root, spec):
        ref = (spec["name"], len(self.submitted))
        self.submitted.append(ref)
        return ref

    def end(self, ref, result):
        self.results[ref] = result

    def wait(self, refs, num_returns=1, timeout=None):
        ready = [r for r in refs if r in self.results][:num_returns]
        if not ready:
            time.sleep(0.01)
        return ready, [r for r in refs if r not in ready]

    def get(self, ref):
        result = self.results.pop(ref)
        if isinstance(result, Exception):
            raise result
        return result


def held_driver(sweep, root: Path):
    """A sweep driver over `_HeldRay`: (the driver, its stand-in Ray)."""
    from alda.sweep import driver as sweep_module

    ray = _HeldRay()
    driver = sweep_module._Driver(ray, root, sweep)
    driver.task = type("Task", (), {"remote": staticmethod(ray.remote_call)})()
    return driver, ray


def test_a_stopped_driver_asks_its_runs_to_stop_and_starts_nothing_more(tmp_path, capsys):
    sweep = load_sweep(write(tmp_path, BASE.replace("[1]", "[1, 2, 3]")))
    root = tmp_path / "root"
    driver, ray = held_driver(sweep, root)
    one, two, three = (s.name for s in sweep.runs)
    stale = stop_file(root, one)  # left by an earlier driver killed mid-stop
    stale.parent.mkdir(parents=True)
    stale.write_text("old driver")
    driver.start()
    assert not stale.exists()  # a new driver's run is not stopped by an old request
    first, second, third = ray.submitted

    # A signal to one run's own worker (a preemption) ends it as stopped: resumed.
    ray.end(first, {"status": "stopped"})
    driver.finished(first)
    assert [r[0] for r in ray.submitted] == [one, two, three, one]
    resumed = ray.submitted[-1]

    driver.stop()  # SIGTERM to the driver
    assert sorted(p.name for p in (root / ".leases").iterdir()) == sorted(
        f"{n}.stop" for n in (one, two, three))
    ray.end(resumed, {"status": "stopped"})  # checkpointed on the driver's request
    ray.end(second, {"status": "done"})  # finished before it could stop
    ray.end(third, RuntimeError("worker died"))  # no retry while stopping
    driver.wait_all(refresh_s=30.0)
    assert len(ray.submitted) == 4  # nothing resubmitted or retried
    assert {n: s.state for n, s in driver.status.items()} == {
        one: "stopped", two: "done", three: "stopped"}
    assert not list((root / ".leases").iterdir())  # its stop requests are gone
    assert driver.summary(report=False) == 3  # as a stopped `alda train`
    out = capsys.readouterr().out
    assert "stopped: 2 runs not finished; their checkpoints stay and the same command " \
           "resumes them" in out
    assert out.strip().splitlines()[-1] == "sweep sweep: 1 done, 0 failed, 0 mismatch, " \
                                           "2 stopped"


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM to the driver", "Ctrl-C to the process group"])
def test_a_stopped_smoke_sweep_checkpoints_its_runs_and_resumes_them(tmp_path, how):
    root, cmd, env, names, driver = _start_smoke_sweep(tmp_path)
    victim, deadline = None, time.time() + 400
    while time.time() < deadline and driver.poll() is None and victim is None:
        time.sleep(0.2)  # a run alive past its first checkpoint
        victim = next((n for n in names if _lease_pid(root, n)
                       and run_state(root / n) == "resumable"), None)
    assert victim is not None, driver.communicate()[0] if driver.poll() is not None else ""
    if how == "SIGTERM to the driver":
        os.kill(driver.pid, signal.SIGTERM)
    else:  # what a terminal's Ctrl-C does: the driver, Ray and its workers all get it
        os.killpg(driver.pid, signal.SIGINT)
    out, _ = driver.communicate(timeout=300)
    assert driver.returncode == 3, out[-3000:]
    assert "asking the" in out and "stopped: " in out and "the same command resumes" in out
    log = (root / ".logs" / f"{victim}.log").read_text()
    assert "checkpoint written to" in log.split("---")[-1], log[-2000:]
    assert "KeyboardInterrupt" not in log and "Traceback" not in log
    assert {run_state(root / n) for n in names} <= {"done", "resumable", "new"}
    assert run_state(root / victim) == "resumable"
    assert not list((root / ".leases").iterdir())  # leases and stop requests gone
    with contextlib.suppress(ProcessLookupError):
        os.killpg(driver.pid, signal.SIGKILL)  # what of Ray outlives its driver

    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    assert "sweep smoke: 4 done, 0 failed" in again.stdout
    for n in names:
        with open(root / n / "train.csv", newline="") as f:
            steps = [int(r["step"]) for r in csv.DictReader(f)]
        assert steps == sorted(set(steps)) and steps[-1] == 120


def test_a_submitted_run_is_queued_until_its_worker_holds_its_lease(tmp_path):
    # Ray holds a task that finds no free CPU; the table said "13 running" of a sweep
    # whose two cores ran two runs. Running means the run's lease is held.
    from alda.sweep import driver as sweep_module

    sweep = load_sweep(write(tmp_path, BASE.replace("[1]", "[1, 2, 3]")))
    root = tmp_path / "root"
    driver, _ = held_driver(sweep, root)
    one, two, three = (s.name for s in sweep.runs)
    driver.start()
    assert {s.state for s in driver.status.values()} == {"queued"}
    assert not driver.note_started()

    (root / ".leases").mkdir(parents=True, exist_ok=True)
    lease = Lease.acquire(root / ".leases" / f"{two}.json")  # its worker has started it
    try:
        assert driver.note_started()
        assert {n: s.state for n, s in driver.status.items()} == {
            one: "queued", two: "running", three: "queued"}
        table = sweep_module.progress_table(root, sweep, driver.status)
        assert table.splitlines()[0] == "sweep sweep: 2 queued, 1 running"
        assert not driver.note_started()  # nothing new
    finally:
        lease.release()


def test_the_table_gives_each_running_runs_eta_and_the_sweeps_time_left(tmp_path):
    # Long work shows its ETA: a running run's steps left at its pace, and the sweep's
    # steps left at the running runs' mean pace, as many at once as run now.
    from alda.sweep import driver as sweep_module
    from alda.sweep.driver import Status

    sweep = load_sweep(write(tmp_path, BASE.replace("[1]", "[1, 2, 3]")
                             + "budget:\n  steps: 10000\n"))
    root = tmp_path / "root"
    one, two, three = (s.name for s in sweep.runs)
    for name, step, rate in ((one, 4000, 2.0), (two, 1000, 1.0)):
        (root / name).mkdir(parents=True)
        (root / name / "train.csv").write_text(
            f"step,steps_per_s\n500,9.0\n{step},{rate}\n")
    status = {one: Status("running"), two: Status("running"), three: Status("queued")}
    lines = sweep_module.progress_table(root, sweep, status).splitlines()
    assert lines[0] == "sweep sweep: 1 queued, 2 running"
    # 6,000 + 9,000 + 10,000 steps left at 1.5 steps/s, two at a time: 8,333 s = 2.3 h
    assert lines[1] == ("left: 25,000 agent steps, about 2.3 h at the running runs' mean "
                        "pace (1.50 steps/s, 2 at a time; queued runs' own pace unknown)")
    rows = {line.split()[0]: line.split() for line in lines[3:]}
    assert rows[one][1:5] == ["running", "4000", "2.00", "50:00"]  # 6,000 steps at 2/s
    assert rows[two][1:5] == ["running", "1000", "1.00", "2:30:00"]  # 9,000 at 1/s
    assert rows[three][1:5] == ["queued", "-", "-", "-"]
    status[one] = status[two] = Status("done")  # nothing running: no estimate
    assert not sweep_module.progress_table(root, sweep, status).splitlines()[1].startswith(
        "left:")


def test_a_local_ray_instance_runs_its_workers_at_the_drivers_niceness(monkeypatch):
    # Ray's raylet starts its workers at +15 (19 at most), where a run beside any other
    # busy process loses its core; the instance alda sweep starts keeps the driver's.
    import ray

    monkeypatch.delenv(WORKER_NICENESS_ENV, raising=False)
    with workers_at_driver_priority(None):
        ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        assert WORKER_NICENESS_ENV not in os.environ  # only while the raylet started
        worker = ray.get(ray.remote(thread_niceness).remote())
    finally:
        ray.shutdown()
    assert worker == thread_niceness()


def test_a_given_worker_niceness_and_a_clusters_raylets_are_left_as_they_are(monkeypatch):
    monkeypatch.setenv(WORKER_NICENESS_ENV, "10")
    with workers_at_driver_priority(None):
        assert os.environ[WORKER_NICENESS_ENV] == "10"
    assert os.environ[WORKER_NICENESS_ENV] == "10"
    monkeypatch.delenv(WORKER_NICENESS_ENV)
    with workers_at_driver_priority("auto"):  # started by `ray start`, not by us
        assert WORKER_NICENESS_ENV not in os.environ


def test_a_run_at_rays_default_worker_niceness_is_warned_about():
    assert niceness_warning(0) is None and niceness_warning(14) is None
    for niceness in (15, 19):
        warning = niceness_warning(niceness)
        assert f"at nice {niceness}" in warning and "RAY_worker_niceness=0" in warning
