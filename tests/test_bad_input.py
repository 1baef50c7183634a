"""Bad input is one clear error line (issue 27): impossible settings, damaged colour
files, overlay images and checkpoints, unwritable outputs, a full disk, and the `eval`,
`analyze` and `report` options; a setting is refused before any run folder is written
(docs/reliability.md, "Bad input")."""

from __future__ import annotations

import dataclasses
import errno
import json
import shutil
from pathlib import Path

import pytest
import torch

from alda.cli import main
from alda.errors import AldaError
from alda.run.checkpoint_files import load_checkpoint, save_checkpoint
from alda.run.loop import Trainer, make_config

# 40 agent steps per episode (action repeat 25), 32x32 frames, small heads: seconds a run.
TINY = ["train.steps=30", "train.eval_episodes=0", "train.seed_steps=10",
        "train.seed_updates=4", "env.action_repeat=25", "env.image_size=32",
        "agent.hidden_dim=16", "agent.embedding_size=16", "train.batch_size=4",
        "train.threads=1", "train.analysis_frames=0", "train.log_every=10"]


def one_error_line(capsys) -> str:
    """The CLI's stderr: exactly one line, `alda: error: ...`."""
    err = capsys.readouterr().err
    assert err.startswith("alda: error: ") and err.count("\n") == 1, err
    return err


def train_refused(tmp_path: Path, capsys, *overrides: str) -> str:
    """`alda train` with these settings exits 2 with one line and writes no run folder."""
    out = tmp_path / "run"
    assert main(["train", "--config", "cpu", "--out", str(out), *TINY, *overrides]) == 2
    assert not out.exists()
    return one_error_line(capsys)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """An 80-step run with checkpoints at steps 40 and 80 (each test copies it)."""
    run = tmp_path_factory.mktemp("tiny") / "run"
    cfg = make_config("cpu", TINY + ["train.steps=80", "train.checkpoint_every=40",
                                     "train.eval_episodes=1", "train.eval_suites=[train]"])
    Trainer(cfg, run, quiet=True).run()
    return run


@pytest.fixture
def run_copy(tiny_run, tmp_path) -> Path:
    shutil.copytree(tiny_run, tmp_path / "run")
    return tmp_path / "run"


# ----------------------------------------------------------- 1. impossible settings


@pytest.mark.parametrize("override, message", [
    ("agent.actor_lr=-1", "agent.actor_lr is a learning rate and must be > 0, got -1.0"),
    ("agent.critic_lr=0", "agent.critic_lr is a learning rate and must be > 0, got 0.0"),
    ("agent.encoder_lr=.nan", "agent.encoder_lr must be a finite number, got nan"),
    ("agent.beta=.inf", "agent.beta must be a finite number, got inf"),
    ("train.time_limit_min=.inf", "train.time_limit_min must be a finite number, got inf"),
    ("train.threads=-3", "train.threads must be >= 0 (0: torch's default), got -3"),
    ("train.seed=-1", "train.seed must be an integer from 0 to 2**63 - 1, got -1"),
    ("env.intensity=-5", "env.intensity (the distracting_cs difficulty) must be one of "
                         "0.025, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, got -5.0"),
])
def test_an_impossible_setting_is_one_line_before_any_run_folder(tmp_path, capsys,
                                                                 override, message):
    assert message in train_refused(tmp_path, capsys, override)


def test_every_agents_learning_rates_must_be_positive_and_finite():
    from alda.agents import config_classes

    for name, cls in sorted(config_classes().items()):
        for f in dataclasses.fields(cls):
            if not f.name.endswith("_lr"):
                continue
            for bad, said in (("-1", "must be > 0"), ("0", "must be > 0"),
                              (".inf", "must be a finite number"),
                              (".nan", "must be a finite number")):
                with pytest.raises(AldaError, match=f"agent.{f.name} .*{said}"):
                    make_config("cpu", [f"agent_name={name}", f"agent.{f.name}={bad}"])


@pytest.mark.parametrize("overrides, part", [
    # The replay holds at most steps + 10% transitions: 10^10 of 32x32 frames.
    (["train.buffer_capacity=10000000000", "train.steps=10000000000"],
     "replay: 10000000000 frames x 3x32x32 bytes = 30720.0 GB"),
    (["train.buffer_capacity=10000000000", "train.batch_size=100000000"],
     "2 x 100000000 x 9x32x32 x 4 bytes = 7372.8 GB"),
])
def test_a_buffer_or_batch_beyond_the_machines_memory_is_refused(tmp_path, capsys,
                                                                overrides, part):
    err = train_refused(tmp_path, capsys, *overrides)
    assert "of memory" in err and part in err and "more than this machine's" in err


def test_the_memory_estimate_counts_what_the_run_allocates(monkeypatch):
    import alda.config

    monkeypatch.setattr(alda.config, "total_memory", lambda: 2 * 10**9)  # a 2 GB machine
    # 100,000 transitions of 64x64 frames: 1.2 GB, fits; 200,000 (2.5 GB) do not.
    make_config("cpu", ["train.steps=100000", "train.buffer_capacity=100000"])
    with pytest.raises(AldaError, match=r"need about 2\.5 GB of memory .* machine's 2\.0 GB"):
        make_config("cpu", ["train.steps=200000", "train.buffer_capacity=200000"])
    # A capacity above what the run can collect is not allocated, so it is no problem.
    make_config("cpu", ["train.steps=1000", "train.buffer_capacity=10000000000"])


def test_several_problems_are_still_one_line():
    with pytest.raises(AldaError) as err:
        make_config("cpu", ["train.threads=-3", "train.seed=-1"])
    assert str(err.value).startswith("invalid config (2 problems): train.threads")
    assert "\n" not in str(err.value)


# --------------------------------------------------------------- 2. colour files


GOOD = {"self_rgb": [0.1, 0.2, 0.3], "skybox_rgb": [0.4, 0.5, 0.6],
        "grid_rgb1": [0.7, 0.8, 0.9], "grid_rgb2": [1, 0, 0.5]}


@pytest.mark.parametrize("content, named", [
    ([GOOD, {**GOOD, "self_rgb": "abc"}], "preset 1, key 'self_rgb': expected 3 numbers in "
                                          "[0, 1] (red, green, blue), got 'abc'"),
    ([GOOD, {**GOOD, "grid_rgb1": [[0.1, 0.2], [0.3]]}], "preset 1, key 'grid_rgb1'"),
    ([GOOD, {**GOOD, "skybox_rgb": [0.1, 1.5, 0.2]}], "preset 1, key 'skybox_rgb'"),
    ([GOOD, {**GOOD, "grid_rgb2": [0.1, -0.2, 0.2]}], "preset 1, key 'grid_rgb2'"),
    ([GOOD, {**GOOD, "self_rgb": [True, 0, 0]}], "preset 1, key 'self_rgb'"),
    ([GOOD, {k: v for k, v in GOOD.items() if k != "grid_rgb2"}],
     "preset 1: key 'grid_rgb2' is missing (each preset needs self_rgb, skybox_rgb"),
    ([GOOD, 7], "preset 1: a preset must be a mapping with keys self_rgb"),
    (GOOD, "holds a dict, not a list of presets"),
    ([], "holds an empty list (no presets), not a list of presets"),
])
def test_a_bad_colour_file_names_the_file_the_preset_and_the_key(tmp_path, capsys,
                                                                 content, named):
    from alda.envs.colors import load_presets

    path = tmp_path / "colors.json"
    path.write_text(json.dumps(content))
    with pytest.raises(AldaError) as err:
        load_presets(path)
    assert f"colour presets file {str(path)!r}" in str(err.value) and named in str(err.value)
    # As a setting (the cpu preset evaluates color_hard): refused before the run folder.
    err = train_refused(tmp_path, capsys, f"env.colors={path}")
    assert f"env.colors: colour presets file {str(path)!r}" in err and named in err


# ------------------------------------------------------------ 3. overlay images


def test_an_overlay_image_too_large_to_decode_is_one_error_naming_it(tmp_path, monkeypatch):
    from PIL import Image

    from alda.augmentations import Overlay

    Image.new("RGB", (64, 64), (10, 20, 30)).save(tmp_path / "huge.png")
    # Pillow refuses images of more than twice MAX_IMAGE_PIXELS (a decompression bomb).
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 100)
    with pytest.raises(AldaError, match="cannot read overlay image .*huge.png: it is too "
                                        "large to decode"):
        Overlay(tmp_path, image_size=8)


# ----------------------------------------------------------------- 4. checkpoints


def _resave(path: Path, change) -> None:
    """Rewrite a checkpoint with `change(state)` applied, with a matching checksum."""
    state = load_checkpoint(path)
    state.pop("format")
    change(state)
    save_checkpoint(path, state)


def _poison(state) -> None:
    weights = state["agent"]["networks"]
    key = next(k for k, v in weights.items() if v.is_floating_point() and v.numel() > 1)
    weights[key] = weights[key].clone()
    weights[key].view(-1)[0] = float("nan")


DAMAGE = {
    "sidecar_null": (lambda p: p.with_name(p.name + ".sha256").write_text("null"),
                     "checksum file is corrupted"),
    "sidecar_list": (lambda p: p.with_name(p.name + ".sha256").write_text("[1, 2]"),
                     "checksum file is corrupted"),
    "sidecar_without_keys": (lambda p: p.with_name(p.name + ".sha256").write_text(
        '{"size": 3}'), "checksum file is corrupted"),
    "empty": (lambda p: p.write_bytes(b""), "is empty (0 bytes)"),
    "empty_without_sidecar": (lambda p: (p.write_bytes(b""), p.with_name(
        p.name + ".sha256").unlink()), "is empty (0 bytes)"),
    "no_step": (lambda p: _resave(p, lambda s: s.pop("step")), "is incomplete: it has no step"),
    "no_config": (lambda p: _resave(p, lambda s: s.pop("config")),
                  "is incomplete: it has no config"),
    "nan_weights": (lambda p: _resave(p, _poison), "holds non-finite values (nan or inf)"),
}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_a_damaged_checkpoint_is_one_error_for_eval(run_copy, capsys, damage):
    path = run_copy / "checkpoints" / "step_000000080.pt"
    damage_it, message = DAMAGE[damage]
    damage_it(path)
    with pytest.raises(AldaError, match="step_000000080.pt"):
        load_checkpoint(path)
    assert main(["eval", str(path)]) == 2
    err = one_error_line(capsys)
    assert str(path) in err and message in err


def test_non_finite_weights_are_named_by_their_key(run_copy):
    path = run_copy / "checkpoints" / "step_000000080.pt"
    _resave(path, _poison)
    with pytest.raises(AldaError, match=r"is damaged: agent\.networks\.\S+ holds non-finite "
                                        r"values \(nan or inf\)"):
        load_checkpoint(path)


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_resume_falls_back_past_a_damaged_newest_checkpoint(run_copy, capsys, damage):
    path = run_copy / "checkpoints" / "step_000000080.pt"
    DAMAGE[damage][0](path)
    # A few steps past the intact checkpoint show the run goes on from there.
    assert main(["train", "--resume", str(run_copy), "train.steps=84"]) == 0
    out = capsys.readouterr().out
    assert "skipping step_000000080.pt" in out
    assert f"resumed from {run_copy / 'checkpoints' / 'step_000000040.pt'} at step 40" in out
    assert load_checkpoint(sorted((run_copy / "checkpoints").glob("step_*.pt"))[-1])[
        "step"] == 84


# ------------------------------------------------------- 5. --out and --force


READ_ONLY = Path("/sys/alda-test-run")  # /sys refuses new entries, even to root


@pytest.mark.skipif(not Path("/sys").is_dir(), reason="no /sys here")
def test_an_out_in_a_read_only_place_is_one_line(tmp_path, capsys):
    out = READ_ONLY / "run"
    assert main(["train", "--config", "cpu", "--out", str(out), *TINY]) == 2
    err = one_error_line(capsys)
    assert f"--out {out}: cannot write the run directory" in err
    assert "give an --out in a writable place" in err and not out.exists()


def test_an_unwritable_out_is_one_line(tmp_path, capsys, monkeypatch):
    def refused(self, *args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", str(self))

    monkeypatch.setattr(Path, "mkdir", refused)
    out = tmp_path / "run"
    assert main(["train", "--config", "cpu", "--out", str(out), *TINY]) == 2
    err = one_error_line(capsys)
    assert f"--out {out}: cannot write the run directory (Permission denied)" in err


def test_an_out_that_is_a_file_is_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    out.write_text("not a folder")
    assert main(["train", "--config", "cpu", "--out", str(out), *TINY]) == 2
    assert "is a file, not a directory" in one_error_line(capsys)
    assert out.read_text() == "not a folder"


def test_write_metadata_failing_is_one_error(tmp_path, monkeypatch):
    from alda.run.directory import write_metadata

    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    cfg = make_config("cpu")
    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(AldaError, match=r"cannot write .*config.yaml: the disk is full"):
        write_metadata(tmp_path, cfg, torch.device("cpu"))


def test_force_moves_aside_under_a_free_name(tmp_path, monkeypatch, capsys):
    import time

    from alda.run.directory import prepare_run_dir

    monkeypatch.setattr(time, "strftime", lambda fmt, *a: "20250101-000000")
    run = tmp_path / "run"
    taken = tmp_path / "run.old-20250101-000000"
    taken.mkdir()
    (taken / "older.txt").write_text("older")
    for n, text in ((2, "first"), (3, "second")):
        run.mkdir()
        (run / "mine.txt").write_text(text)
        prepare_run_dir(run, force=True)
        aside = tmp_path / f"run.old-20250101-000000-{n}"
        assert (aside / "mine.txt").read_text() == text
        assert f"moved existing {run} to {aside}" in capsys.readouterr().out
        shutil.rmtree(run)
    assert (taken / "older.txt").read_text() == "older"  # never overwritten


# ------------------------------------------------------------- 6. a full disk


class _FullDisk:
    """A file whose every write puts half of it on the disk, then finds the disk full."""

    def __init__(self, f):
        self.f = f

    def write(self, text):
        self.f.write(text[: len(text) // 2])
        self.f.flush()
        raise OSError(errno.ENOSPC, "No space left on device")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()


def test_a_full_disk_while_logging_is_one_error_and_leaves_the_file_whole(tmp_path,
                                                                          monkeypatch):
    import alda.run.logs
    from alda.run.logs import CSVLog

    path = tmp_path / "train.csv"
    log = CSVLog(path)
    log.write({"step": 1, "loss": 0.5})
    before = path.read_bytes()
    monkeypatch.setattr(alda.run.logs, "open", lambda *a, **k: _FullDisk(open(*a, **k)),
                        raising=False)
    for row in ({"step": 2, "loss": 0.25},  # appended
                {"step": 2, "loss": 0.25, "psnr": 30.0}):  # a new column: rewritten
        with pytest.raises(AldaError) as err:
            log.write(row)
        assert str(err.value) == (f"disk full while writing {path}: the run stopped and can "
                                  "be resumed from its last checkpoint once space is freed: "
                                  f"alda train --resume {tmp_path}")
        assert path.read_bytes() == before and not list(tmp_path.glob("*.tmp"))
        assert len(log.rows) == 1 and log.fields == ["step", "loss"]
    monkeypatch.undo()
    assert len(CSVLog(path).rows) == 1


def test_a_full_disk_during_training_is_one_line(tmp_path, capsys, monkeypatch):
    import alda.run.logs

    monkeypatch.setattr(alda.run.logs, "open", lambda *a, **k: _FullDisk(open(*a, **k)),
                        raising=False)
    out = tmp_path / "run"
    assert main(["train", "--config", "cpu", "--out", str(out), *TINY]) == 2
    err = one_error_line(capsys)
    assert "disk full while writing" in err and f"alda train --resume {out}" in err
    assert not list(out.glob("*.tmp"))


# -------------------------------------------------------------------- 7. eval


@pytest.mark.parametrize("args, message", [
    (["--episodes", "-1"], "--episodes must be >= 1 (leave it out for the run's own "
                           "train.eval_episodes), got -1"),
    (["--episodes", "0"], "--episodes must be >= 1"),
    (["--video", "{run}"], "--video {run} is a directory; give a file path"),
    (["--video", "{run}/eval.csv/first.mp4"], "{run}/eval.csv is a file, not a directory"),
])
def test_eval_refuses_bad_options_in_one_line(tiny_run, capsys, args, message):
    ckpt = tiny_run / "checkpoints" / "step_000000080.pt"
    args = [a.format(run=tiny_run) for a in args]
    assert main(["eval", str(ckpt), *args]) == 2
    assert message.format(run=tiny_run) in one_error_line(capsys)


@pytest.mark.skipif(not Path("/sys").is_dir(), reason="no /sys here")
def test_eval_refuses_a_video_in_a_read_only_place(tiny_run, capsys):
    ckpt = tiny_run / "checkpoints" / "step_000000080.pt"
    assert main(["eval", str(ckpt), "--video", str(READ_ONLY / "first.mp4")]) == 2
    assert "--video /sys/alda-test-run/first.mp4: cannot write in /sys" in one_error_line(
        capsys)


# ----------------------------------------------------------------- 8. analyze


@pytest.mark.parametrize("args, message", [
    (["--frames", "0"], "--frames must be >= 1"),
    (["--frames", "-3"], "--frames must be >= 1"),
    (["--out", "{run}/eval.csv"], "--out {run}/eval.csv is a file; give a directory"),
    (["--out", "/sys/alda-test-analysis"], "--out /sys/alda-test-analysis: cannot write in "
                                           "/sys"),
])
def test_analyze_refuses_bad_options_in_one_line(tiny_run, capsys, args, message):
    if "/sys" in message and not Path("/sys").is_dir():
        pytest.skip("no /sys here")
    ckpt = tiny_run / "checkpoints" / "step_000000080.pt"
    args = [a.format(run=tiny_run) for a in args]
    assert main(["analyze", str(ckpt), *args]) == 2
    assert message.format(run=tiny_run) in one_error_line(capsys)


# ------------------------------------------------------------------ 9. report


@pytest.mark.parametrize("content", ["", "step,suite,policy,return_mean,return_std,"
                                         "episodes,elapsed_s\n"])
def test_report_of_a_run_without_evaluations(run_copy, tmp_path, capsys, content):
    (run_copy / "eval.csv").write_text(content)
    out = tmp_path / "report"
    assert main(["report", str(run_copy), "--out", str(out)]) == 2
    err = one_error_line(capsys)
    assert f"nothing to report: {run_copy} has no evaluation of the agent in eval.csv" in err
    assert not out.exists()


def test_report_skips_and_lists_a_run_without_evaluations(tiny_run, tmp_path, capsys):
    import yaml

    empty = tmp_path / "empty"
    shutil.copytree(tiny_run, empty)
    (empty / "eval.csv").write_text("step,suite,policy,return_mean\n")
    config = yaml.safe_load((empty / "config.yaml").read_text())
    config["env"]["task"] = "walker-walk"  # alone on its task: nothing to draw
    (empty / "config.yaml").write_text(yaml.safe_dump(config))
    assert main(["report", str(tiny_run), str(empty), "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert f"alda: skipping {empty}: its eval.csv holds no evaluation of the agent yet" in out
    assert f"(1 runs; skipped {empty}: no evaluation yet)" in out


@pytest.mark.parametrize("args, message", [
    (["--reps", "0"], "--reps must be >= 1 (bootstrap resamples; default 2000), got 0"),
    (["--reps", "-5"], "--reps must be >= 1"),
    (["--out", "{run}/eval.csv"], "--out {run}/eval.csv is a file; give a directory"),
])
def test_report_refuses_bad_options_in_one_line(tiny_run, tmp_path, capsys, args, message):
    args = [a.format(run=tiny_run) for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "r")]
    assert main(["report", str(tiny_run), *args]) == 2
    assert message.format(run=tiny_run) in one_error_line(capsys)
    assert not (tmp_path / "r").exists()


# ------------------------------------------------------- 10. a preset's base file


def test_a_presets_relative_base_is_found_beside_it(tmp_path, monkeypatch):
    from alda.config import load_preset

    presets = tmp_path / "presets"
    presets.mkdir()
    (presets / "common.yaml").write_text("train:\n  steps: 1234\n  batch_size: 16\n")
    (presets / "mine.yaml").write_text("base: common.yaml\ntrain:\n  batch_size: 8\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert load_preset(str(presets / "mine.yaml")) == {"train": {"steps": 1234,
                                                                 "batch_size": 8}}
    cfg = make_config(str(presets / "mine.yaml"))
    assert (cfg.train.steps, cfg.train.batch_size) == (1234, 8)
    # Relative to the working directory too, and a loop through the folder is found.
    monkeypatch.chdir(tmp_path)
    assert load_preset("presets/mine.yaml")["train"]["steps"] == 1234
    (presets / "common.yaml").write_text("base: ../presets/mine.yaml\n")
    with pytest.raises(AldaError, match="'base' chain loops back"):
        load_preset("presets/mine.yaml")
