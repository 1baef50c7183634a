"""Hostile run directories: a log cut in half a row, a checkpoint without its checksum, a
checkpoint of another run among the run's own, a lock on a read-only or full filesystem
or holding values no lock has. Nothing is silently wrong or lost, and no traceback."""

from __future__ import annotations

import errno
import json
import os
import shutil
import socket
import time
from pathlib import Path

import pytest
from test_train import rows, tiny

from alda.cli import main
from alda.errors import AldaError
from alda.run import lease as lease_module
from alda.run.checkpoint_files import load_checkpoint, save_checkpoint
from alda.run.directory import config_from_run, lock_run_dir
from alda.run.logs import CSVLog
from alda.run.loop import Trainer

WALL = ("steps_per_s", "updates_per_s", "elapsed_s")


def _same(a: list[dict], b: list[dict]) -> None:
    assert [int(r["step"]) for r in a] == [int(r["step"]) for r in b]
    for x, y in zip(a, b):
        assert {k: v for k, v in x.items() if k not in WALL} == {
            k: v for k, v in y.items() if k not in WALL}


def _whole(path: Path) -> None:
    """Every row of the CSV has the header's number of fields; the file ends a line."""
    text = path.read_text()
    assert text.endswith("\n")
    lines = [line for line in text.splitlines() if line]
    width = lines[0].count(",")
    assert all(line.count(",") == width for line in lines), text


@pytest.fixture(scope="module")
def _trained(tmp_path_factory):
    run = tmp_path_factory.mktemp("hostile") / "run"
    Trainer(tiny("train.steps=80", "train.checkpoint_every=40", "train.eval_episodes=0",
                 "train.deterministic=true"), run, quiet=True).run()
    return run


@pytest.fixture()
def run(_trained, tmp_path):
    """A finished 80-step run (checkpoints at 40 and 80, train.csv rows 20..80)."""
    return Path(shutil.copytree(_trained, tmp_path / "run"))


# ------------------------------------------------------------ 1. a log cut mid-row


def test_a_half_row_is_dropped_and_the_next_row_starts_on_its_own_line(tmp_path):
    path = tmp_path / "train.csv"
    path.write_text("step,loss,psnr\r\n20,0.5,30\r\n40,0.25,3")
    log = CSVLog(path)
    assert [r["step"] for r in log.rows] == ["20"]
    [cut] = log.damaged
    assert cut.line == 3 and cut.step() == 40 and "cut off (3 of 3 fields" in cut.why
    log.truncate_after(100)
    log.write({"step": 60, "loss": 0.125, "psnr": 31.0})
    assert path.read_bytes() == b"step,loss,psnr\r\n20,0.5,30\r\n60,0.125,31\r\n"
    # Rows glued together (23 fields where the header has 12) and a step that is no
    # number are damaged too, wherever they are.
    path.write_text("step,a\r\n20,1\r\n40,1,60,2\r\nabc,3\r\n80,4\r\n")
    log = CSVLog(path)
    assert [r["step"] for r in log.rows] == ["20", "80"]
    assert [d.line for d in log.damaged] == [3, 4]


def test_a_resume_onto_a_train_csv_cut_in_its_last_row_loses_no_row(run, capsys):
    """The row of step 80 cut in half: the step-80 checkpoint holds that step, so the
    resume takes the step-40 one and writes rows 60 and 80 again, as they were."""
    before = rows(run / "train.csv")
    text = (run / "train.csv").read_text()
    (run / "train.csv").write_text(text[: len(text) - len(text.splitlines()[-1]) // 2 - 2])
    assert main(["train", "--resume", str(run), "train.steps=80"]) == 0
    out = capsys.readouterr().out
    assert "skipping step_000000080.pt: it holds the step of train.csv line 5 (the row " \
           "of step 80: the last row is cut off" in out
    assert f"resumed from {run / 'checkpoints' / 'step_000000040.pt'} at step 40" in out
    _whole(run / "train.csv")
    _same(rows(run / "train.csv"), before)  # deterministic: the uninterrupted run's rows


def test_a_half_row_after_the_checkpoint_is_dropped_and_written_again(run, capsys):
    """A kill while appending the row of step 100 (after the step-80 checkpoint): the
    resume goes on from step 80, drops the half row and writes row 100 on its own line
    (it used to glue the next row onto it, a 23-field line, losing one)."""
    with open(run / "train.csv", "a", newline="") as f:
        f.write("100,3,")
    assert main(["train", "--resume", str(run), "train.steps=120"]) == 0
    out = capsys.readouterr().out
    assert f"resumed from {run / 'checkpoints' / 'step_000000080.pt'} at step 80" in out
    assert "train.csv line 6 is damaged (the row of step 100: the last row is cut off" in out
    _whole(run / "train.csv")
    assert [int(r["step"]) for r in rows(run / "train.csv")] == [20, 40, 60, 80, 100, 120]


def test_a_damaged_row_before_the_only_checkpoint_is_named_as_lost(run, capsys):
    for suffix in (".pt", ".pt.sha256", ".replay.json"):
        (run / "checkpoints" / f"step_000000040{suffix}").unlink()
    lines = (run / "train.csv").read_text().splitlines(keepends=True)
    lines[3] = lines[3][:10] + "\r\n"  # the row of step 60, cut, with a newline after
    (run / "train.csv").write_text("".join(lines))
    trainer = Trainer(config_from_run(run), run, resume=True, quiet=True)
    trainer._lock.release()
    out = capsys.readouterr().out
    assert "no checkpoint comes before the damaged log rows; resuming from " \
           "step_000000080.pt after all: train.csv line 4 (the row of step 60" in out
    assert "(lost)" in out
    _whole(run / "train.csv")
    assert [int(r["step"]) for r in rows(run / "train.csv")] == [20, 40, 80]


# ------------------------------------------------ 2. a checkpoint without its .sha256


def test_a_recorded_checkpoint_without_its_checksum_is_damaged(run, capsys):
    path = run / "checkpoints" / "step_000000080.pt"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01  # bit-flipped, and its checksum gone
    path.write_bytes(bytes(data))
    path.with_name(path.name + ".sha256").unlink()
    assert main(["eval", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"checkpoint {path} is damaged: its checksum file step_000000080.pt.sha256 is " \
           "missing, and the run wrote one" in err
    assert main(["train", "--resume", str(run), "train.steps=84"]) == 0
    out = capsys.readouterr().out
    assert "skipping step_000000080.pt: checkpoint" in out and "checksum file" in out
    assert f"resumed from {run / 'checkpoints' / 'step_000000040.pt'} at step 40" in out


def test_a_loose_checkpoint_without_its_checksum_loads_with_a_line_saying_so(tmp_path,
                                                                            capsys):
    path = save_checkpoint(tmp_path / "handed_over.pt", {"step": 3, "config": {}})
    path.with_name(path.name + ".sha256").unlink()
    assert load_checkpoint(path)["step"] == 3
    assert f"checkpoint {path} is not verified (no .sha256 beside it)" in \
        capsys.readouterr().out
    # With its checksum, nothing is said.
    save_checkpoint(path, {"step": 3, "config": {}})
    load_checkpoint(path)
    assert "not verified" not in capsys.readouterr().out


def test_the_checksum_is_written_before_the_checkpoint(tmp_path, monkeypatch):
    """A process killed between the two writes leaves no checkpoint without checksum."""
    import alda.run.checkpoint_files

    order = []
    real = alda.run.checkpoint_files.atomic_write_bytes
    monkeypatch.setattr(alda.run.checkpoint_files, "atomic_write_bytes",
                        lambda p, *a: (order.append(p.name), real(p, *a)))
    save_checkpoint(tmp_path / "c.pt", {"step": 1, "config": {}})
    assert order == ["c.pt.sha256", "c.pt"]


# -------------------------------------------- 3. a checkpoint of another run skipped


def _foreign(run: Path, change) -> Path:
    """A checkpoint of another run at step 100, copied in with its checksum only."""
    state = load_checkpoint(run / "checkpoints" / "step_000000080.pt")
    state.pop("format")
    state["step"] = 100
    state["replay_manifest"] = {"file": "step_000000100.replay.json", "sha256": "0" * 64}
    change(state)
    return save_checkpoint(run / "checkpoints" / "step_000000100.pt", state)


@pytest.mark.parametrize("change, reason", [
    (lambda s: s["config"]["train"].update(seed=7),
     "it was trained with another config than {run}/config.yaml (train.seed: 7 in the "
     "checkpoint, 0 now): another run's checkpoint"),
    (lambda s: s.update(agent_name="sac"),
     "it is a checkpoint of another agent ('sac'; this run's is 'alda')"),
])
def test_a_foreign_checkpoint_is_skipped_for_its_real_reason(run, capsys, change, reason):
    _foreign(run, change)
    assert main(["train", "--resume", str(run), "train.steps=84"]) == 0
    out = capsys.readouterr().out
    assert "skipping step_000000100.pt: " + reason.format(run=run) in out
    assert "replay" not in out.split("skipping step_000000100.pt")[1].splitlines()[0]
    assert f"resumed from {run / 'checkpoints' / 'step_000000080.pt'} at step 80" in out


# ------------------------------------------------------------------ 4. run.lock


def _refusing(err: int, what: str):
    """os.open (or os.fdopen's write) failing with `err` for run.lock only."""
    real_open, real_fdopen = os.open, os.fdopen

    class Full:
        def __init__(self, f):
            self.f = f

        def write(self, data):
            raise OSError(err, os.strerror(err))

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    def fake_open(path, *args, **kwargs):
        if what == "open" and str(path).endswith("run.lock"):
            raise OSError(err, os.strerror(err), str(path))
        return real_open(path, *args, **kwargs)

    def fake_fdopen(fd, *args, **kwargs):
        f = real_fdopen(fd, *args, **kwargs)
        return Full(f) if what == "write" else f

    return fake_open, fake_fdopen


@pytest.mark.parametrize("err, what, says", [
    (errno.EROFS, "open", "the filesystem is read-only"),
    (errno.ENOSPC, "write", "the disk is full"),
])
def test_a_read_only_or_full_filesystem_is_one_error_naming_the_directory(
        tmp_path, monkeypatch, err, what, says):
    fake_open, fake_fdopen = _refusing(err, what)
    monkeypatch.setattr(lease_module.os, "open", fake_open)
    monkeypatch.setattr(lease_module.os, "fdopen", fake_fdopen)
    run = tmp_path / "run"
    run.mkdir()
    with pytest.raises(AldaError) as exc:
        lock_run_dir(run)
    assert str(exc.value).startswith(f"cannot use run directory {run}: {says} (writing "
                                     "run.lock)")
    assert not (run / "run.lock").exists()  # no 0-byte lock left behind
    assert not list(run.iterdir())


def test_resume_on_a_read_only_filesystem_is_one_line(run, monkeypatch, capsys):
    fake_open, _ = _refusing(errno.EROFS, "open")
    monkeypatch.setattr(lease_module.os, "open", fake_open)
    assert main(["train", "--resume", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"cannot use run directory {run}: the filesystem is read-only" in err


HOST = socket.gethostname()
BAD_LOCKS = {
    "heartbeat_abc": (json.dumps({"host": HOST, "pid": 1, "heartbeat": "abc"}),
                      "its heartbeat is 'abc', not a time"),
    "pid_1e400": (json.dumps({"host": HOST, "pid": 1, "heartbeat": time.time()}).replace(
        '"pid": 1', '"pid": 1e400'),
                  "its pid is inf, not a process id"),
    "heartbeat_1e300": (json.dumps({"host": HOST, "pid": 1, "heartbeat": 1e300}),
                        "its heartbeat 1e+300 lies in the future"),
    "heartbeat_nan": (json.dumps({"host": HOST, "pid": 1, "heartbeat": float("nan")}),
                      "its heartbeat is nan, not a time"),
    "pid_negative": (json.dumps({"host": HOST, "pid": -1, "heartbeat": time.time()}),
                     "its pid is -1, not a process id"),
    "pid_huge": (json.dumps({"host": HOST, "pid": 2**70, "heartbeat": time.time()}),
                 f"its pid is {2**70}, not a process id"),
    "not_json": ("{half a lock", "it is not JSON"),
    "empty": ("", "it is empty"),
    "a_list": ("[1, 2]", "it holds a JSON list, not a lease"),
}


@pytest.mark.parametrize("name", sorted(BAD_LOCKS))
def test_a_damaged_lock_is_said_and_taken_over_as_stale(tmp_path, capsys, name):
    text, why = BAD_LOCKS[name]
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.lock").write_text(text)
    lease = lock_run_dir(run)
    try:
        out = capsys.readouterr().out
        assert f"alda: warning: {run / 'run.lock'} is damaged ({why}); taking it over " \
               "as a stale lock" in out
        held = json.loads((run / "run.lock").read_text())
        assert held["pid"] == os.getpid() and held["token"] == lease.token
    finally:
        lease.release()
    assert not (run / "run.lock").exists()


def test_a_file_under_the_runs_own_checkpoint_name_is_moved_aside_not_overwritten(
        tmp_path, capsys):
    from alda.run.checkpoint_files import CheckpointDir

    folder = CheckpointDir(tmp_path / "checkpoints", keep=2)
    folder.save(50, {"step": 50, "config": {}})
    theirs = save_checkpoint(tmp_path / "checkpoints" / "step_000000100.pt",
                             {"step": 100, "config": {"note": "theirs"}})
    ours = folder.save(100, {"step": 100, "config": {"note": "ours"}})
    assert load_checkpoint(ours)["config"] == {"note": "ours"}
    aside = [p for p in theirs.parent.glob("step_000000100.foreign-*.pt")]
    assert len(aside) == 1 and (aside[0].parent / (aside[0].name + ".sha256")).exists()
    assert load_checkpoint(aside[0])["config"] == {"note": "theirs"}
    assert "was not written by this run" in capsys.readouterr().out
    # the run's own checkpoint at a step it wrote before is rewritten in place, as always
    folder.save(100, {"step": 100, "config": {"note": "ours again"}})
    assert len(list(theirs.parent.glob("*.foreign-*.pt"))) == 1
