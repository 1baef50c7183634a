"""Faults tried on purpose: a stop mid-episode, kills at random moments and inside
checkpoint writes, a damaged replay chunk, the disk filling up. Each time the resumed run
must be the uninterrupted one (deterministic mode) and nothing may be left half-written."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_train import TINY, _cli, rows, same_agent, stop_after_update

from alda.envs import make_env
from alda.errors import AldaError
from alda.run.loop import Trainer, make_config

RUN = TINY + ["train.steps=200", "train.checkpoint_every=40", "train.eval_every=100",
              "train.deterministic=true"]

pytestmark = pytest.mark.slow  # long: .ci/run's second command


def same_rows(a: Path, b: Path) -> None:
    """Every row of two CSVs equal in every column that is not wall-clock."""
    ra, rb = rows(a), rows(b)
    assert len(ra) == len(rb), (len(ra), len(rb))
    keys = [k for k in ra[0] if k not in ("steps_per_s", "updates_per_s", "elapsed_s")]
    for x, y in zip(ra, rb):
        assert {k: x.get(k) for k in keys} == {k: y.get(k) for k in keys}


def leftovers(run: Path) -> list[str]:
    return [str(p.relative_to(run)) for p in run.rglob("*") if p.name.endswith(".tmp")]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("full") / "run"
    proc = _cli(["train", "--out", str(run), *RUN])
    assert proc.wait(timeout=600) == 0, proc.stdout.read()
    return run


@pytest.mark.parametrize("suite", ["train", "distracting_cs"])
def test_restore_episode_continues_the_episode_bit_for_bit(suite):
    # Through a distraction too: the background video's frame and the camera's drift are
    # state outside the physics that replaying the actions brings back.
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (12, 1))
    a = make_env("cartpole-balance", suite=suite, seed=3, image_size=32, action_repeat=8)
    obs, _ = a.reset(seed=11)
    for act in actions[:9]:
        obs, *_ = a.step(act)
    b = make_env("cartpole-balance", suite=suite, seed=3, image_size=32, action_repeat=8)
    assert b.restore_episode(11, actions[:9], obs)
    assert np.array_equal(a.simulator_state(), b.simulator_state())
    for act in actions[9:]:
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(act)
        assert np.array_equal(oa, ob) and ra == rb
        # Equal in layout too: a strided observation takes another conv kernel, whose
        # rounding would part the resumed run from the uninterrupted one.
        assert oa.flags.c_contiguous and ob.flags.c_contiguous


def test_a_stop_mid_episode_resumes_inside_it_exactly(tmp_path, uninterrupted, capsys):
    cfg = make_config("cpu", RUN)
    t = Trainer(cfg, tmp_path / "run", quiet=True)
    stop_after_update(t, 57)  # 17 steps into the second episode (40 steps each)
    assert t.run()["stopped"]
    Trainer(make_config("cpu", RUN), tmp_path / "run", resume=True).run()
    assert "at step 58, episode 1, 18 steps into the episode" in capsys.readouterr().out
    same_rows(uninterrupted / "train.csv", tmp_path / "run" / "train.csv")
    same_rows(uninterrupted / "eval.csv", tmp_path / "run" / "eval.csv")
    same_agent(uninterrupted, tmp_path / "run")


def test_soak_random_kills_and_kills_inside_checkpoint_writes(tmp_path, uninterrupted):
    run = tmp_path / "run"
    rng = np.random.default_rng(2026)
    # SIGKILL and SIGTERM at random moments after the run made progress, and kills inside
    # the two checkpoint writes (replay chunk, checkpoint file) between write and rename.
    faults = ["SIGKILL", "failpoint:replay_chunk_write:1", "SIGTERM", "SIGKILL",
              "failpoint:checkpoint_write:2", "SIGTERM", "SIGKILL"]
    seen = []
    for fault in faults + [None] * 4:
        env = dict(os.environ)
        if fault and fault.startswith("failpoint:"):
            env["ALDA_FAILPOINT"] = fault.split(":", 1)[1]
        args = ["train", "--resume", str(run)] if run.exists() else [
            "train", "--out", str(run), *RUN]
        proc = subprocess.Popen([sys.executable, "-m", "alda.cli", *args],
                                env={**env, "PYTHONUNBUFFERED": "1"},
                                stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        if fault in ("SIGKILL", "SIGTERM"):
            # Kill only once this process has made progress and a checkpoint exists.
            start = _last_step(run)
            deadline = time.time() + 300
            while (_last_step(run) <= start or not list(run.glob("checkpoints/*.pt"))) \
                    and proc.poll() is None and time.time() < deadline:
                time.sleep(0.05)
            time.sleep(rng.uniform(0.0, 1.5))
            if proc.poll() is None:
                proc.send_signal(getattr(signal, fault))
        code = proc.wait(timeout=600)
        seen.append((fault, code))
        if code == 0:
            break
    assert seen[-1][1] == 0, seen
    assert any(code == -9 for f, code in seen if f and f.startswith("failpoint")), seen
    same_rows(uninterrupted / "train.csv", run / "train.csv")
    same_rows(uninterrupted / "eval.csv", run / "eval.csv")
    assert leftovers(run) == []
    listed = {c for m in _manifests(run) for c in m}
    assert {p.name for p in (run / "replay").iterdir()} == listed


def _last_step(run: Path) -> int:
    try:
        return int(rows(run / "train.csv")[-1]["step"])
    except (OSError, IndexError, KeyError, TypeError, ValueError):  # none yet, or half a line
        return -1


def _manifests(run: Path) -> list[list[str]]:
    import json

    return [[c["file"] for c in json.loads(p.read_text())["chunks"]]
            for p in (run / "checkpoints").glob("*.replay.json")]


def test_a_damaged_chunk_falls_back_or_is_one_error_naming_it(tmp_path, capsys):
    run = tmp_path / "run"
    Trainer(make_config("cpu", TINY + ["train.steps=80", "train.checkpoint_every=40",
                                       "train.eval_episodes=0"]), run, quiet=True).run()
    chunks = sorted((run / "replay").iterdir())
    # The newest chunk belongs to the step-80 checkpoint only: resume falls back to 40.
    newest = chunks[-1]
    newest.write_bytes(newest.read_bytes()[:-10])
    cfg = make_config("cpu", TINY + ["train.steps=80", "train.eval_episodes=0"])
    Trainer(cfg, run, resume=True, quiet=True)
    out = capsys.readouterr().out
    assert f"skipping step_000000080.pt: replay chunk {newest} is truncated" in out
    # The first chunk is in every checkpoint: nothing to fall back to, one error naming it.
    data = bytearray(chunks[0].read_bytes())
    data[-1] ^= 1
    chunks[0].write_bytes(bytes(data))
    with pytest.raises(AldaError, match=f"no readable checkpoint.*{chunks[0].name} is damaged"):
        Trainer(cfg, run, resume=True, quiet=True)


@pytest.fixture
def small_disk(mount_small_disk):
    """A 160 MB filesystem of its own (tmpfs; conftest.mount_small_disk)."""
    return mount_small_disk(160)


def test_disk_full_during_a_checkpoint_keeps_the_previous_one(small_disk, uninterrupted):
    run = small_disk / "run"
    t = Trainer(make_config("cpu", RUN), run, quiet=True)
    update = t.agent.update
    ballast = small_disk / "ballast"

    def fill_disk_at_50(replay, step):
        if step == 50:  # after the step-40 checkpoint: leave 20 KB
            free = shutil.disk_usage(small_disk).free
            with open(ballast, "wb") as f:
                f.write(b"\0" * (free - 20_000))
        return update(replay, step)

    t.agent.update = fill_disk_at_50
    with pytest.raises(AldaError) as err:
        t.run()
    message = str(err.value)
    assert "disk full while writing the checkpoint of step 80" in message
    assert "needs about" in message and "step_000000040.pt) is intact" in message
    assert f"alda train --resume {run}" in message
    assert leftovers(run) == []
    assert [p.name for p in (run / "checkpoints").glob("*.pt")] == ["step_000000040.pt"]
    # Space freed, the run resumes from the intact checkpoint and is the uninterrupted one.
    ballast.unlink()
    Trainer(make_config("cpu", RUN), run, resume=True, quiet=True).run()
    same_rows(uninterrupted / "train.csv", run / "train.csv")
    same_rows(uninterrupted / "eval.csv", run / "eval.csv")


def test_a_checkpoint_with_the_old_full_buffer_copy_still_resumes(tmp_path, uninterrupted):
    from alda.replay import ReplayBuffer
    from alda.run.checkpoint_files import load_checkpoint, save_checkpoint
    from alda.run.replay_chunks import ReplayStore, read_manifest

    run = tmp_path / "run"
    t = Trainer(make_config("cpu", RUN + ["train.steps=80"]), run, quiet=True)
    t.run()
    # Rewrite the step-80 checkpoint as the format before chunks wrote it: the buffer
    # copied whole into step_N.buffer/, no manifest, no replay/ folder.
    path = run / "checkpoints" / "step_000000080.pt"
    state = load_checkpoint(path)
    ref = state.pop("replay_manifest")
    state.pop("format")
    replay = ReplayBuffer(t.replay.capacity, t.replay.frame_shape, t.replay.action_dim,
                          t.replay.frame_stack)
    ReplayStore(run / "replay").load(read_manifest(path.with_name(ref["file"]),
                                                   ref["sha256"]), replay)
    replay.save(path.with_suffix(".buffer"))
    save_checkpoint(path, state)
    (run / "checkpoints" / "step_000000040.pt").unlink()
    path.with_name(ref["file"]).unlink()
    shutil.rmtree(run / "replay")
    Trainer(make_config("cpu", RUN), run, resume=True, quiet=True).run()
    same_rows(uninterrupted / "train.csv", run / "train.csv")
    # The 80-step run ended with an evaluation of its last step, which it keeps.
    drop = {"elapsed_s"}
    extended = [r for r in rows(run / "eval.csv") if r["step"] != "80"]
    assert [{k: v for k, v in r.items() if k not in drop} for r in extended] == [
        {k: v for k, v in r.items() if k not in drop} for r in rows(uninterrupted / "eval.csv")]
