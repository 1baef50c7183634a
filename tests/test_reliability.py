"""Nothing a user wrote is lost, nothing silently wrong: one live process per run
directory, rotation that deletes only the run's own checkpoints, resumes that refuse an
edited run (docs/reliability.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_train import TINY, tiny  # the tiny run settings the training tests share

from alda.cli import main
from alda.errors import AldaError
from alda.run.loop import Trainer


def _cli(args: list[str]) -> subprocess.Popen:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "alda.cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _wait_for(path, timeout=120.0):
    deadline = time.time() + timeout
    while not path.exists() and time.time() < deadline:
        time.sleep(0.05)
    assert path.exists(), path


@pytest.mark.slow
def test_a_run_directory_is_owned_by_one_live_process(tmp_path):
    """A second `alda train --out X`, and `--resume X`, while X trains are refused with
    one line naming the holder; once the holder is killed its lock is stale."""
    run = tmp_path / "run"
    first = _cli(["train", "--out", str(run), *TINY, "train.steps=100000",
                  "train.eval_episodes=0", "train.checkpoint_every=40"])
    try:
        _wait_for(run / "checkpoints" / "step_000000040.pt")
        for args in (["train", "--out", str(run), *TINY],
                     ["train", "--resume", str(run)],
                     ["train", "--out", str(run), "--force", *TINY]):
            second = _cli(args)
            out = second.communicate(timeout=120)[0]
            assert second.returncode == 2, out
            assert f"run directory {run} is in use by another alda process" in out
            assert f"pid {first.pid}" in out and "since" in out
            assert "Traceback" not in out
        assert first.poll() is None  # untouched, still training
        assert not list(tmp_path.glob("run.old-*"))  # --force moved nothing aside
    finally:
        first.kill()
        first.communicate(timeout=60)
    # Killed (no chance to release): the lock is stale and a resume takes it over.
    assert (run / "run.lock").exists()
    newest = int(sorted((run / "checkpoints").glob("step_*.pt"))[-1].stem.split("_")[1])
    resumed = _cli(["train", "--resume", str(run), f"train.steps={newest + 40}"])
    out = resumed.communicate(timeout=300)[0]
    assert resumed.returncode == 0, out
    assert not (run / "run.lock").exists()  # released at the end


def test_the_lock_is_released_when_a_run_fails_to_start(tmp_path):
    run = tmp_path / "run"
    with pytest.raises(AldaError):
        Trainer(tiny("env.colors=" + str(tmp_path / "none.json")), run, quiet=True)
    assert not (run / "run.lock").exists()


@pytest.mark.slow
def test_rotation_deletes_only_the_checkpoints_the_run_wrote(tmp_path):
    import shutil

    run = tmp_path / "run"
    ckpts = run / "checkpoints"
    Trainer(tiny("train.steps=80", "train.checkpoint_every=40", "train.eval_episodes=0",
                 "train.keep_checkpoints=1"), run, quiet=True).run()
    assert [p.name for p in ckpts.glob("step_*.pt")] == ["step_000000080.pt"]
    # The user keeps a copy of it, beside the run's own files...
    for suffix in (".pt", ".pt.sha256"):
        shutil.copy(ckpts / f"step_000000080{suffix}", ckpts / f"step_000000080_best{suffix}")
    assert main(["train", "--resume", str(run), "train.steps=160"]) == 0
    # ... and rotation, which removed the run's step 80 and 120, left the copy alone.
    assert sorted(p.name for p in ckpts.glob("step_*.pt")) == [
        "step_000000080_best.pt", "step_000000160.pt"]
    assert (ckpts / "step_000000080_best.pt.sha256").exists()
    assert json.loads((ckpts / "written.json").read_text()) == ["step_000000160.pt"]


@pytest.fixture(scope="module")
def _trained(tmp_path_factory):
    run = tmp_path_factory.mktemp("trained") / "run"
    Trainer(tiny("train.steps=60", "train.checkpoint_every=40", "train.eval_episodes=0"),
            run, quiet=True).run()
    return run


@pytest.fixture()
def finished_run(_trained, tmp_path):
    """A finished 60-step run of its own (a copy of one trained once for the module)."""
    import shutil

    return Path(shutil.copytree(_trained, tmp_path / "run"))


@pytest.mark.parametrize("edit, named", [
    (("train", "batch_size", 16), "train.batch_size: 8 in the checkpoint, 16 now"),
    (("agent", "beta", 10.0), "agent.beta: 100.0 in the checkpoint, 10.0 now"),
    (("env", "task", "cartpole-swingup"), "env.task: 'cartpole-balance' in the checkpoint"),
])
def test_an_edited_run_config_is_refused_on_resume_naming_the_keys(finished_run, capsys,
                                                                   edit, named):
    import yaml

    path = finished_run / "config.yaml"
    data = yaml.safe_load(path.read_text())
    section, key, value = edit
    data[section][key] = value
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    rows = (finished_run / "train.csv").read_text()
    assert main(["train", "--resume", str(finished_run), "train.steps=100"]) == 2
    err = capsys.readouterr().err
    assert "differs from the config step_000000060.pt was trained with" in err and named in err
    assert (finished_run / "train.csv").read_text() == rows  # nothing ran, nothing changed


def test_a_lower_learning_rate_on_resume_is_applied_and_recorded(finished_run, capsys):
    assert main(["train", "--resume", str(finished_run), "train.steps=80",
                 "agent.critic_lr=0.0003"]) == 0
    assert "agent.critic_lr=0.0003 (was 0.001)" in capsys.readouterr().out
    meta = json.loads((finished_run / "meta.json").read_text())
    [resume] = meta["resumes"]
    assert resume["step"] == 60
    assert resume["changed"]["agent.critic_lr"] == {"before": 0.001, "after": 0.0003}
    assert resume["changed"]["train.steps"] == {"before": 60, "after": 80}
    from alda.agents import load_agent

    loaded = load_agent(finished_run / "checkpoints" / "step_000000080.pt")
    assert loaded.agent.critic_optimizer.param_groups[0]["lr"] == pytest.approx(3e-4)
    assert loaded.config.agent.critic_lr == pytest.approx(3e-4)


def test_a_run_of_the_layout_before_the_speed_section_resumes_and_may_change_precision(
        finished_run, capsys):
    import yaml

    # config.yaml as a run written when the speed switches were agent keys holds it.
    cfg = yaml.safe_load((finished_run / "config.yaml").read_text())
    cfg["agent"].update(cfg.pop("speed"))
    (finished_run / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    assert main(["train", "--resume", str(finished_run), "train.steps=80",
                 "speed.precision=bf16"]) == 0
    assert "speed.precision='bf16' (was 'fp32')" in capsys.readouterr().out
    meta = json.loads((finished_run / "meta.json").read_text())
    assert meta["resumes"][0]["changed"]["speed.precision"] == {"before": "fp32",
                                                                "after": "bf16"}
    assert yaml.safe_load((finished_run / "config.yaml").read_text())["speed"][
        "precision"] == "bf16"
    # What would change the computation's layout is not a resume's to change.
    assert main(["train", "--resume", str(finished_run), "train.steps=90",
                 "speed.channels_last_layers=[encoder.convs.0]"]) == 2
    assert "speed.channels_last_layers cannot change on --resume" in capsys.readouterr().err


def test_a_budget_below_the_step_reached_is_refused_and_config_kept(finished_run, capsys):
    before = (finished_run / "config.yaml").read_text()
    assert main(["train", "--resume", str(finished_run), "train.steps=20"]) == 2
    err = capsys.readouterr().err
    assert "train.steps=20 is below the step this run has reached (60" in err
    assert (finished_run / "config.yaml").read_text() == before
    assert not list(finished_run.glob("config.before-resume-*"))


@pytest.mark.parametrize("text, message", [
    ("", "is empty, not the run's config"),
    ("- a\n- b\n", "is a list, not the run's config"),
    ("train:\n\tsteps: 3\n", "is not valid YAML"),
])
def test_a_damaged_run_config_is_one_clear_error(finished_run, capsys, text, message):
    (finished_run / "config.yaml").write_text(text)
    assert main(["train", "--resume", str(finished_run)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
