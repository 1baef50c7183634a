"""End to end: a tiny run, its run directory, SIGTERM, the NaN guard, and the run
directory's protection (kills and resume: tests/test_faults.py)."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from alda.cli import main
from alda.errors import AldaError
from alda.run.checkpoint_files import load_checkpoint
from alda.run.loop import DivergenceError, Schedule, Trainer, make_config
from alda.run.summary import finish_run

# 40 agent steps per episode (action repeat 25), 32x32 frames, small heads: seconds a run.
TINY = ["env.task=cartpole-balance", "env.action_repeat=25", "env.image_size=32",
        "train.seed_steps=20", "train.seed_updates=4", "train.batch_size=8",
        "train.eval_episodes=1", "train.eval_suites=[train]", "train.log_every=20",
        "agent.hidden_dim=32", "agent.embedding_size=32", "train.threads=1",
        "train.analysis_frames=0"]


def tiny(*extra: str):
    return make_config("cpu", TINY + list(extra))


def finished(cfg, run: Path) -> dict:
    """A run to its end and then its summary, as `alda train` runs them."""
    with Trainer(cfg, run, quiet=True) as trainer:
        outcome = trainer.run()
        return finish_run(cfg, run, outcome, trainer.agent, trainer.env, trainer.evaluator,
                          quiet=True)


def stop_after_update(trainer: Trainer, at: int) -> None:
    """Make `trainer` act as if SIGTERM arrived during its update at agent step `at`."""
    update = trainer.agent.update

    def stopping(replay, step):
        metrics = update(replay, step)
        if step == at:
            trainer._stop_signal = signal.SIGTERM
        return metrics

    trainer.agent.update = stopping


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def same_agent(a: Path, b: Path) -> None:
    """The newest checkpoints of two runs hold the same agent (weights and optimiser
    state) bit for bit: the CSVs' six digits would hide a difference in the last bits."""
    def newest(run: Path) -> dict:
        path = sorted((run / "checkpoints").glob("*.pt"))[-1]
        return torch.load(path, weights_only=True)["agent"]

    def walk(x, y, where: str) -> None:
        if isinstance(x, dict):
            assert x.keys() == y.keys(), where
            for k in x:
                walk(x[k], y[k], f"{where}/{k}")
        elif isinstance(x, (list, tuple)):
            assert len(x) == len(y), where
            for i, (u, v) in enumerate(zip(x, y)):
                walk(u, v, f"{where}[{i}]")
        elif isinstance(x, torch.Tensor):
            assert torch.equal(x, y), where
        else:
            assert x == y, where

    walk(newest(a), newest(b), "agent")


def test_tiny_run_writes_a_complete_run_directory(tmp_path):
    cfg = tiny("train.steps=80", "train.eval_every=40", "train.checkpoint_every=40",
               "train.analysis_frames=20", "note=Solve it with the learning preset.")
    summary = finished(cfg, tmp_path / "run")
    run = tmp_path / "run"
    # The run ends with the analysis of its last step and the preset's note.
    for name in ("reconstructions.png", "traversals.png", "q_values.png", "state_probe.csv"):
        assert (run / "analysis" / name).is_file(), name
    text = (run / "summary.md").read_text()
    assert "analysis/ (alda analyze of step 80)" in text
    assert text.rstrip().endswith("Solve it with the learning preset.")
    for name in ("config.yaml", "meta.json", "train.csv", "eval.csv", "curves.png",
                 "summary.md", "summary.json"):
        assert (run / name).is_file(), name
    # The run records the allocator setting it ran with (the alda command tunes it).
    from alda.perf.runtime import allocator_state

    assert json.loads((run / "meta.json").read_text())["allocator"] == allocator_state()
    ckpts = sorted((run / "checkpoints").glob("step_*.pt"))
    assert [p.name for p in ckpts] == ["step_000000040.pt", "step_000000080.pt"]
    state = load_checkpoint(ckpts[-1])
    assert state["step"] == 80 and state["episode"] == 2
    evals = rows(run / "eval.csv")
    assert {(r["policy"], int(r["step"])) for r in evals} == {
        ("random", 0), ("agent", 0), ("agent", 40), ("agent", 80)}
    train = rows(run / "train.csv")
    assert [int(r["step"]) for r in train] == [20, 40, 60, 80]
    assert float(train[-1]["psnr"]) > 0 and "critic_loss" in train[-1]
    assert set(summary["suites"]["train"]) >= {"random", "untrained", "final", "best"}


def test_existing_run_directory_is_never_overwritten(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "precious.txt").write_text("mine")
    with pytest.raises(AldaError, match="already exists"):
        Trainer(tiny("train.steps=1"), run, quiet=True)
    assert (run / "precious.txt").read_text() == "mine"
    Trainer(tiny("train.steps=1"), run, force=True, quiet=True)  # --force moves it aside
    aside = [p for p in tmp_path.iterdir() if p.name.startswith("run.old-")]
    assert len(aside) == 1 and (aside[0] / "precious.txt").read_text() == "mine"


def test_nan_loss_stops_with_a_diagnostic_and_keeps_the_checkpoint(tmp_path, monkeypatch):
    cfg = tiny("train.steps=200", "train.checkpoint_every=40", "train.eval_episodes=0")
    trainer = Trainer(cfg, tmp_path / "run", quiet=True)
    original = trainer.agent.update

    def poisoned(replay, step):
        metrics = original(replay, step)
        if step >= 50:
            metrics["critic_loss"] = float("nan")
        return metrics

    monkeypatch.setattr(trainer.agent, "update", poisoned)
    with pytest.raises(DivergenceError, match="critic_loss = nan") as err:
        trainer.run()
    assert "step 50" in str(err.value)
    good = sorted((tmp_path / "run" / "checkpoints").glob("step_*.pt"))
    assert [p.name for p in good] == ["step_000000040.pt"]
    load_checkpoint(good[0])  # intact


def _cli(args: list[str], **kw) -> subprocess.Popen:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "alda.cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)


@pytest.mark.slow
def test_sigterm_checkpoints_and_says_how_to_resume(tmp_path):
    run = tmp_path / "run"
    proc = _cli(["train", "--out", str(run), *TINY, "train.steps=100000",
                 "train.eval_episodes=0"])
    deadline = time.time() + 120
    while not (run / "train.csv").exists() and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    out = proc.communicate(timeout=120)[0]
    assert proc.returncode == 3, out
    assert f"alda train --resume {run}" in out
    state = load_checkpoint(sorted((run / "checkpoints").glob("step_*.pt"))[-1])
    assert 20 <= state["step"] < 100000
    assert not list(run.glob("summary.*")) and not (run / "curves.png").exists()


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path / "r"), "train.stpes=3"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("alda: error: unknown config key") and err.count("\n") == 1
    assert main(["train", "--resume", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["eval", str(tmp_path / "missing.pt")]) == 2
    assert "checkpoint not found" in capsys.readouterr().err
    foreign = tmp_path / "foreign.pt"
    torch.save({"a": 1}, foreign)
    assert main(["eval", str(foreign)]) == 2
    assert "not an alda checkpoint" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path / "r"), "env.task=walker-fly"]) == 2
    assert "unknown task" in capsys.readouterr().err


def test_resume_falls_back_past_a_corrupted_checkpoint(tmp_path, capsys):
    run = tmp_path / "run"
    cfg = tiny("train.steps=80", "train.checkpoint_every=40", "train.eval_episodes=0")
    Trainer(cfg, run, quiet=True).run()
    newest = sorted((run / "checkpoints").glob("step_*.pt"))[-1]
    data = bytearray(newest.read_bytes())
    data[len(data) // 3] ^= 0xFF
    newest.write_bytes(bytes(data))
    assert main(["train", "--resume", str(run)]) == 0
    out = capsys.readouterr().out
    assert "skipping" in out and "corrupted" in out
    assert "resumed from" in out and "step_000000040.pt" in out
    assert load_checkpoint(sorted((run / "checkpoints").glob("step_*.pt"))[-1])["step"] == 80


def test_refuses_to_start_without_disk_for_replay_and_checkpoints(tmp_path, monkeypatch):
    import shutil

    real = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage",
                        lambda p: real(p)._replace(free=10_000_000))  # 10 MB free
    with pytest.raises(AldaError, match=r"not enough disk .* planned .* GB .* free 0\.01 GB"):
        Trainer(tiny("train.steps=100000", "train.buffer_capacity=100000"), tmp_path / "r",
                quiet=True)


@pytest.mark.slow
def test_evaluation_in_worker_processes_matches_in_process():
    from alda.agents import make
    from alda.evaluate import Evaluator

    cfg = tiny()
    torch.manual_seed(0)
    agent = make("alda", (9, 32, 32), 1, cfg.agent)
    local = Evaluator(cfg.env, ["train", "color_hard"], seed=3)
    pooled = Evaluator(cfg.env, ["train", "color_hard"], seed=3, workers=2)
    try:
        # 3 episodes on 2 workers: each suite is split into chunks (0-1, 2), and the
        # returns come back in episode order, equal to the in-process ones.
        a = local.evaluate(agent, episodes=3)
        b = pooled.evaluate(agent, episodes=3)
    finally:
        local.close()
        pooled.close()
    assert [r.suite for r in b] == ["train", "color_hard"]
    assert [r.returns for r in a] == [r.returns for r in b]
    assert len(set(a[0].returns)) == 3  # different reset seeds, so order is checked


def test_episode_chunks_cover_every_episode_once():
    from alda.evaluate import episode_chunks

    assert episode_chunks(10, 2) == [(0, 5), (5, 5)]
    assert episode_chunks(10, 3) == [(0, 4), (4, 3), (7, 3)]
    assert episode_chunks(2, 4) == [(0, 1), (1, 1)]
    assert episode_chunks(5, 0) == [(0, 5)]


def test_a_finished_run_can_be_extended_on_resume(tmp_path, capsys):
    run = tmp_path / "run"
    Trainer(tiny("train.steps=40", "train.checkpoint_every=40", "train.eval_episodes=0"),
            run, quiet=True).run()
    assert main(["train", "--resume", str(run), "train.batch_size=4"]) == 2
    assert "cannot change on --resume" in capsys.readouterr().err
    assert main(["train", "--resume", str(run), "train.steps=80"]) == 0
    assert load_checkpoint(sorted((run / "checkpoints").glob("step_*.pt"))[-1])["step"] == 80
    assert "steps: 80" in (run / "config.yaml").read_text()
    assert list(run.glob("config.before-resume-*.yaml"))  # the old config is kept
    assert [int(r["step"]) for r in rows(run / "train.csv")] == [20, 40, 60, 80]


def test_time_limit_stops_at_an_episode_end_with_a_final_evaluation(tmp_path):
    # Episodes are 40 agent steps here (1000 / action repeat 25); a limit that is already
    # spent stops the run at the first episode end.
    cfg = tiny("train.steps=200", "train.eval_every=1000", "train.checkpoint_every=1000",
               "train.time_limit_min=0.0001")
    summary = finished(cfg, tmp_path / "run")
    assert summary["stopped_by_time_limit"]["step"] == 40
    evals = rows(tmp_path / "run" / "eval.csv")
    assert {(r["policy"], int(r["step"])) for r in evals} == {
        ("random", 0), ("agent", 0), ("agent", 40)}
    ckpts = sorted((tmp_path / "run" / "checkpoints").glob("step_*.pt"))
    assert [p.name for p in ckpts] == ["step_000000040.pt"]
    assert load_checkpoint(ckpts[-1])["step"] == 40


def test_negative_time_limit_is_refused():
    with pytest.raises(AldaError, match="time_limit_min must be >= 0"):
        tiny("train.time_limit_min=-1")


def test_a_run_always_ends_with_an_evaluation_of_its_last_step(tmp_path):
    cfg = tiny("train.steps=60", "train.eval_every=40", "train.checkpoint_every=1000")
    Trainer(cfg, tmp_path / "run", quiet=True).run()
    evals = rows(tmp_path / "run" / "eval.csv")
    assert sorted(int(r["step"]) for r in evals if r["policy"] == "agent") == [0, 40, 60]


def test_shifted_suites_are_evaluated_on_their_own_schedule_and_at_the_last_step(tmp_path):
    """shifted_eval_every=80 with eval_every=40: `train` at every evaluation, the shifted
    suites at 0, 80 and the run's last step (100, no multiple of either) only, each once."""
    cfg = tiny("train.steps=100", "train.eval_every=40", "train.shifted_eval_every=80",
               "train.checkpoint_every=1000", "train.eval_suites=[train,color_hard]")
    Trainer(cfg, tmp_path / "run", quiet=True).run()
    evals = [(int(r["step"]), r["suite"]) for r in rows(tmp_path / "run" / "eval.csv")
             if r["policy"] == "agent"]
    assert evals == [(0, "train"), (0, "color_hard"), (40, "train"), (80, "train"),
                     (80, "color_hard"), (100, "train"), (100, "color_hard")]


def test_each_suite_named_in_suite_eval_every_follows_its_own_interval():
    """The comparison's schedule: `train` every 2,000 steps, color_hard every 4,000
    (shifted_eval_every), video_hard every 16,000 (suite_eval_every), all at step 0."""
    sched = Schedule(steps=16000, seed_steps=1000, seed_updates=50, eval_every=2000,
                     evaluate=True, log_every=250, checkpoint_every=2000, time_limit_min=0,
                     shifted_eval_every=4000, suite_eval_every={"video_hard": 16000})
    suites = ["train", "color_hard", "video_hard"]
    due = {step: sched.suites_due(step, suites, "train") for step in range(0, 16001, 2000)}
    assert due[0] == due[16000] == suites
    assert due[2000] == due[6000] == due[14000] == ["train"]
    assert due[4000] == due[8000] == due[12000] == ["train", "color_hard"]
    # Without shifted_eval_every, an unnamed shifted suite is evaluated every time.
    sched.shifted_eval_every = None
    assert sched.suites_due(2000, suites, "train") == ["train", "color_hard"]


def test_meta_records_the_precision_auto_chose_and_why(tmp_path, monkeypatch):
    import alda.perf.fastpath as fastpath

    monkeypatch.setattr(fastpath, "cpu_bf16_flags", lambda: ())  # a CPU without bf16
    cfg = tiny("train.steps=30", "train.eval_episodes=0", "speed.precision=auto")
    trainer = Trainer(cfg, tmp_path / "run", quiet=True)
    meta = json.loads((tmp_path / "run" / "meta.json").read_text())
    assert trainer.precision == meta["precision"] == "fp32"
    assert "no native bfloat16" in meta["precision_reason"]
    assert trainer.agent.fast.precision(torch.device("cpu")) == "fp32"
    trainer.evaluator.close()
    monkeypatch.setattr(fastpath, "cpu_bf16_flags", lambda: ("amx_bf16",))
    trainer = Trainer(cfg, tmp_path / "run2", quiet=True)
    meta = json.loads((tmp_path / "run2" / "meta.json").read_text())
    assert meta["precision"] == "bf16" and "amx_bf16" in meta["precision_reason"]
    assert trainer.agent.fast.precision(torch.device("cpu")) == "bf16"
    trainer.evaluator.close()
    # Set explicitly, it is taken as set, and said so.
    other = Trainer(tiny("agent_name=sac", "train.steps=30", "train.eval_episodes=0",
                         "speed.precision=bf16"), tmp_path / "run3", quiet=True)
    meta = json.loads((tmp_path / "run3" / "meta.json").read_text())
    assert meta["precision"] == "bf16" and meta["precision_reason"] == (
        "speed.precision=bf16 as set")
    other.evaluator.close()


def test_an_extended_run_keeps_its_last_evaluation_and_evaluates_on_schedule(tmp_path):
    """A finished run resumed with more steps keeps the evaluation of its old last step
    and evaluates again on the schedule (it used to evaluate never again)."""
    common = ["env.task=cartpole-balance", "env.action_repeat=25", "env.image_size=32",
              "train.seed_steps=20", "train.seed_updates=2", "train.batch_size=8",
              "train.eval_episodes=1", "train.eval_suites=[train]", "train.eval_every=40",
              "train.log_every=20", "train.threads=1", "train.analysis_frames=0",
              "agent.hidden_dim=16", "agent.embedding_size=16"]
    run = tmp_path / "run"
    Trainer(make_config("cpu", common + ["train.steps=60"]), run, quiet=True).run()
    Trainer(make_config("cpu", common + ["train.steps=100"]), run, resume=True,
            quiet=True).run()
    with open(run / "eval.csv") as f:
        steps = [int(r["step"]) for r in csv.DictReader(f) if r["policy"] == "agent"]
    assert steps == [0, 40, 60, 80, 100]


def test_meta_json_records_the_code_commit_and_what_started_the_run(tmp_path, monkeypatch):
    from alda.run import directory as rundir

    repo = Path(rundir.__file__).resolve().parent
    head = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"],
                          capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("the alda code here is not a git checkout")
    monkeypatch.setenv(rundir.COMMAND_ENV, "alda sweep grid point p of ROOT: alda train ...")
    Trainer(tiny("train.steps=10", "train.eval_every=10", "train.checkpoint_every=10"),
            tmp_path / "run", quiet=True).run()
    meta = json.loads((tmp_path / "run" / "meta.json").read_text())
    assert meta["code"]["commit"] == head.stdout.strip()
    assert isinstance(meta["code"]["dirty"], bool)
    assert meta["command"] == "alda sweep grid point p of ROOT: alda train ..."
    # Code outside any git checkout (an installed wheel) says so instead of guessing.
    monkeypatch.setattr(rundir, "__file__", str(tmp_path / "site" / "alda" / "rundir.py"))
    (tmp_path / "site" / "alda").mkdir(parents=True)
    assert rundir.code_version()["commit"] is None
