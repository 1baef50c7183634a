"""make_env basics: spaces, stacking, episodes, info, seeding, bad input, CLI (real renders)."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from alda.envs import SUITES, TASKS, default_action_repeat, make_env
from alda.errors import AldaError

DMCGB = Path(__file__).resolve().parents[2] / "shared" / "data" / "dmcgb"
needs_data = pytest.mark.skipif(not DMCGB.is_dir(), reason="../shared/data/dmcgb not present")


@pytest.fixture(scope="module")
def walker():
    return make_env("walker-walk", seed=0)


def test_spaces_reset_and_info(walker):
    assert walker.observation_space.shape == (9, 64, 64)
    assert walker.observation_space.dtype == np.uint8
    assert walker.action_space.shape == (6,) and walker.action_space.dtype == np.float32
    assert np.all(walker.action_space.low == -1) and np.all(walker.action_space.high == 1)
    obs, info = walker.reset(seed=1)
    assert obs.shape == (9, 64, 64) and obs.dtype == np.uint8
    # The stack starts as copies of the first frame; the newest frame is last.
    assert np.array_equal(obs[0:3], obs[6:9]) and np.array_equal(obs[3:6], obs[6:9])
    assert np.array_equal(obs[-3:], walker.render().transpose(2, 0, 1))
    assert info["state"].dtype == np.float64 and info["state"].ndim == 1
    assert info["state"].size == 24  # walker: orientations 14 + height 1 + velocity 9
    assert np.array_equal(info["physics_state"], walker.physics.get_state())


def test_step_stacks_newest_last(walker):
    obs, info = walker.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(3):
        nxt, reward, terminated, truncated, info2 = walker.step(rng.uniform(-1, 1, 6))
        assert np.array_equal(nxt[:-3], obs[3:])  # older frames shift towards the front
        assert not np.array_equal(nxt[-3:], obs[-3:])
        assert isinstance(reward, float) and 0.0 <= reward <= walker.action_repeat
        assert not terminated and not truncated
        assert info2["sim_steps"] == info["sim_steps"] + walker.action_repeat
        obs, info = nxt, info2
    assert not np.array_equal(info["state"], walker.reset(seed=2)[1]["state"][::-1])


def test_episode_is_1000_simulator_steps():
    env = make_env("cartpole-balance", seed=0)
    assert env.action_repeat == 4 and env.max_agent_steps == 250
    env.reset()
    steps, truncated, terminated = 0, False, False
    while not (truncated or terminated):
        _, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        steps += 1
    assert steps == 250 and truncated and not terminated and info["sim_steps"] == 1000
    with pytest.raises(RuntimeError):
        env.step(np.zeros(1))


def test_action_repeat_defaults_and_tasks():
    assert TASKS == ("walker-walk", "cartpole-balance", "finger-spin", "ball_in_cup-catch")
    assert default_action_repeat("finger-spin") == 2
    assert all(default_action_repeat(t) == 4 for t in TASKS if t != "finger-spin")
    finger = make_env("finger-spin", image_size=32, frame_stack=2)
    assert finger.action_repeat == 2 and finger.max_agent_steps == 500
    assert finger.reset()[0].shape == (6, 32, 32)
    cup = make_env("ball_in_cup-catch", action_repeat=8)
    assert cup.max_agent_steps == 125 and cup.reset()[0].shape == (9, 64, 64)
    assert make_env("quadruped-walk", image_size=32).camera_id == 2


def _rollout(env, actions, episodes=2, seed=None):
    frames = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed if ep == 0 else None)
        frames.append(obs)
        for a in actions:
            frames.append(env.step(a)[0])
    return np.stack(frames)


def test_seeding_is_deterministic_across_episodes():
    actions = np.random.default_rng(3).uniform(-1, 1, (4, 6))
    a = _rollout(make_env("walker-walk", seed=7), actions)
    b = _rollout(make_env("walker-walk", seed=7), actions)
    c = _rollout(make_env("walker-walk", seed=8), actions)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # reset(seed=...) restarts the same stream (gymnasium semantics).
    env = make_env("walker-walk", seed=99)
    assert np.array_equal(_rollout(env, actions, seed=7), a)
    assert np.array_equal(_rollout(env, actions, seed=7), a)


def _construct_in_child(queue):
    env = make_env("cartpole-balance", "distracting_cs", seed=1, image_size=32)
    queue.put(env.reset()[0].shape)


def test_constructs_in_a_spawned_process():
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_construct_in_child, args=(queue,))
    proc.start()
    shape = queue.get(timeout=120)
    proc.join(timeout=60)
    assert shape == (9, 32, 32) and proc.exitcode == 0


def _error(fn) -> str:
    with pytest.raises(AldaError) as exc:
        fn()
    return str(exc.value)


def test_bad_input_gives_one_clear_error(tmp_path):
    msg = _error(lambda: make_env("walker-wlak"))
    assert "unknown task" in msg and "walker-walk" in msg and "cartpole-balance" in msg
    assert "walker-walk" in _error(lambda: make_env("walker"))
    msg = _error(lambda: make_env("walker-walk", "colour_hard"))
    assert "unknown suite" in msg and all(s in msg for s in SUITES)
    msg = _error(lambda: make_env("walker-walk", "distracting_cs", intensity=0.07))
    assert "0.07" in msg and "0.025, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5" in msg
    missing = tmp_path / "nowhere"
    msg = _error(lambda: make_env("walker-walk", "video_hard", videos=missing))
    assert "does not exist" in msg and str(missing) in msg
    empty = tmp_path / "empty"
    empty.mkdir()
    msg = _error(lambda: make_env("walker-walk", "distracting_cs", videos=empty))
    assert "no videos found" in msg and ".mp4" in msg and "JPEGImages/480p" in msg
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "video0.mp4").write_bytes(os.urandom(4096))
    msg = _error(lambda: make_env("walker-walk", "video_easy", videos=bad))
    assert "cannot decode video" in msg and "video0.mp4" in msg
    msg = _error(lambda: make_env("walker-walk", "color_hard", colors=tmp_path / "c.json"))
    assert "does not exist" in msg
    (tmp_path / "empty.json").write_text("[]")
    assert "no presets" in _error(
        lambda: make_env("walker-walk", "color_easy", colors=tmp_path / "empty.json")
    )
    (tmp_path / "keys.json").write_text(json.dumps([{"self_rgb": [1, 0, 0]}]))
    assert "skybox_rgb" in _error(
        lambda: make_env("walker-walk", "color_easy", colors=tmp_path / "keys.json")
    )


class _Evil:
    def __reduce__(self):
        return (os.system, ("touch /tmp/alda-pwned-by-presets",))


def test_pt_presets_load_without_running_pickle_code(tmp_path):
    from alda.envs.colors import load_presets

    marker = Path("/tmp/alda-pwned-by-presets")
    marker.unlink(missing_ok=True)
    evil = tmp_path / "evil.pt"
    with evil.open("wb") as f:  # legacy torch.save layout: magic, version, sys info, object
        for part in (0x1950A86A20F9469CFC6C, 1001, {"protocol_version": 1001}, [_Evil()]):
            pickle.dump(part, f, protocol=2)
    msg = _error(lambda: load_presets(evil))
    assert "posix.system" in msg or "os.system" in msg
    assert not marker.exists()


@needs_data
def test_official_pt_and_json_presets_agree():
    from alda.envs.colors import load_presets

    for level in ("color_easy", "color_hard"):
        pt = load_presets(DMCGB / f"{level}.pt")
        js = load_presets(DMCGB / f"{level}.json")
        assert len(pt) == len(js) == 100
        for a, b in zip(pt, js, strict=True):
            assert np.allclose(a.skybox_rgb, b.skybox_rgb) and np.allclose(a.self_rgb, b.self_rgb)
            assert np.allclose(a.grid_rgb1, b.grid_rgb1) and np.allclose(a.grid_rgb2, b.grid_rgb2)


def test_own_presets_follow_the_spec_distribution(caplog):
    from alda.envs.colors import DEFAULTS, generated_presets, presets_for

    with caplog.at_level("INFO", logger="alda.envs"):
        presets, source = presets_for("color_hard", None)
    assert "no colour presets file given" in caplog.text and "not the benchmark" in source
    assert len(presets) == 100 and presets == generated_presets("color_hard")
    for level, std in (("color_easy", 0.1), ("color_hard", 0.2)):
        p = generated_presets(level)
        sky = np.array([x.skybox_rgb for x in p])
        assert np.all((sky >= 0) & (sky <= 1))
        assert np.allclose(np.median(sky, axis=0), DEFAULTS["skybox_rgb"], atol=0.06)
        assert abs(sky.std(axis=0).mean() - std) < 0.05
        g1, g2 = np.array([x.grid_rgb1 for x in p]), np.array([x.grid_rgb2 for x in p])
        assert np.allclose(g2, np.clip(g1 + 0.1, 0, 1))


def test_cli_show_and_errors(tmp_path, capsys):
    from alda.cli import main

    out = tmp_path / "grid.png"
    rc = main(["envs", "show", "walker-walk", "--suites", "train,color_hard", "--out",
               str(out), "--frames", "2", "--every", "2", "--size", "48", "--quiet"])
    assert rc == 0 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rc = main(["envs", "show", "walker-walk", "--suites", "train,nope", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "unknown suite 'nope'" in err[0]


def test_cli_bench_json(capsys):
    from alda.cli import main

    rc = main(["envs", "bench", "--suites", "train,color_easy", "--steps", "4", "--rounds",
               "2", "--json", "--quiet"])
    report = json.loads(capsys.readouterr().out)
    assert rc == 0 and set(report["suites"]) == {"train", "color_easy"}
    assert report["suites"]["train"]["vs_train"] == 1.0
    assert report["suites"]["color_easy"]["steps"] == 4 and report["machine"]["cores"]


def test_missing_gl_backend_is_one_clear_error(tmp_path):
    import subprocess
    import sys

    from alda.envs import rendering

    if rendering._osmesa_installed():
        pytest.skip("OSMesa is installed here; cannot provoke a missing backend")
    env = dict(os.environ, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa")
    proc = subprocess.run(
        [sys.executable, "-m", "alda.cli", "envs", "show", "cartpole-balance", "--out",
         str(tmp_path / "x.png")], env=env, capture_output=True, text=True, timeout=120,
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1
    assert "headless OpenGL" in lines[0] and "MUJOCO_GL=egl" in lines[0]
