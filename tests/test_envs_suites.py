"""The evaluation suites change the pixels they should, and only those (real renders)."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np
import pytest

from alda.envs import make_env
from alda.envs.colors import load_presets
from alda.envs.distracting import DCSBackground, DCSCamera, DCSColor
from alda.envs.videos import ProceduralVideos, VideoBackground

DMCGB = Path(__file__).resolve().parents[2] / "shared" / "data" / "dmcgb"
VIDEO_HARD = DMCGB / "video_hard"
needs_data = pytest.mark.skipif(not VIDEO_HARD.is_dir(), reason="../shared/data not present")


def _hook(env, cls):
    return next(d for d in env.distractions if isinstance(d, cls))


def _render_state_of(source_env, env) -> np.ndarray:
    """Render ``env`` in exactly the physics state ``source_env`` is in."""
    env.physics.set_state(source_env.physics.get_state())
    env.physics.forward()
    return env.render_current().astype(np.int32)


def _interior(mask: np.ndarray) -> np.ndarray:
    """Pixels whose 4 neighbours share the label: no anti-aliased edges."""
    m = mask.copy()
    m[1:] &= mask[:-1]
    m[:-1] &= mask[1:]
    m[:, 1:] &= mask[:, :-1]
    m[:, :-1] &= mask[:, 1:]
    m[[0, -1], :] = False
    m[:, [0, -1]] = False
    return m


def _regions(env) -> dict[str, np.ndarray]:
    """sky / floor / agent pixel masks from MuJoCo's segmentation of the train camera."""
    seg = env._camera.render(segmentation=True)[..., 0]
    model = env.physics.model
    floor = model.name2id("floor", "geom")
    self_mat = model.name2id("self", "material")
    agent_geoms = np.flatnonzero(model.geom_matid == self_mat)
    return {
        "sky": _interior(seg == -1),
        "floor": _interior(seg == floor),
        "agent": _interior(np.isin(seg, agent_geoms)),
    }


def _decode(path: Path, size: int) -> np.ndarray:
    with av.open(str(path)) as c:
        return np.stack([
            f.to_ndarray(format="rgb24", width=size, height=size, interpolation="AREA")
            for f in c.decode(video=0)
        ])


@pytest.fixture(scope="module")
def train():
    env = make_env("walker-walk", "train", seed=0)
    env.reset(seed=0)
    for a in np.random.default_rng(0).uniform(-1, 1, (12, 6)):  # a pose with floor in view
        env.step(a)
    return env


@pytest.fixture(scope="module")
def regions(train):
    r = _regions(train)
    assert all(m.sum() > 40 for m in r.values()), {k: int(m.sum()) for k, m in r.items()}
    return r


# ----------------------------------------------------------------------------- colours


@needs_data
def test_color_hard_preset_recolours_agent_sky_floor_only(train, regions):
    env = make_env("walker-walk", "color_hard", seed=0, colors=DMCGB / "color_hard.json")
    env.reset()
    hook = env.distractions[0]
    preset = load_presets(DMCGB / "color_hard.json")[3]
    hook.apply(preset)
    base = _render_state_of(train, train)
    img = _render_state_of(train, env)
    for name, mask in regions.items():
        diff = np.abs(img[mask] - base[mask]).mean()
        assert diff > 8, f"{name} did not change colour ({diff:.1f})"
    # Sky: the gradient is w * rgb1 (rgb2 = 0), so colour/train = preset/default per channel.
    sky = regions["sky"] & (base.min(axis=-1) > 20) & (base.max(axis=-1) < 250)
    ratio = np.median(img[sky] / base[sky], axis=0)
    expected = np.asarray(preset.skybox_rgb) / np.array([0.4, 0.6, 0.8])
    assert np.allclose(ratio, expected, rtol=0.08, atol=0.03), (ratio, expected)
    # The material of the agent carries the preset exactly.
    assert np.allclose(env.physics.named.model.mat_rgba["self", :3], preset.self_rgb)
    # In place: the same compiled model before and after.
    ptr = env.physics.model.ptr
    env.reset()
    assert env.physics.model.ptr == ptr


def test_color_easy_without_file_uses_own_presets():
    env = make_env("walker-walk", "color_easy", seed=1)
    hook = env.distractions[0]
    assert len(hook.presets) == 100 and "not the benchmark" in hook.source
    seen = set()
    for _ in range(4):
        env.reset()
        seen.add(hook.current)
    assert len(seen) > 1  # a preset per reset


# ----------------------------------------------------------------------------- DMCGB video


@needs_data
def test_video_easy_puts_video_frames_in_the_sky_only(train, regions):
    env = make_env("walker-walk", "video_easy", seed=0, videos=VIDEO_HARD)
    env.reset()
    hook = _hook(env, VideoBackground)
    frames = _decode(hook.source.paths[hook.video_index], 64)
    base = _render_state_of(train, train)
    img = _render_state_of(train, env)
    bg = frames[0].astype(np.int32)
    assert (img[regions["sky"]] == bg[regions["sky"]]).all(axis=-1).mean() > 0.98
    assert (img[regions["floor"]] == base[regions["floor"]]).all(axis=-1).mean() > 0.98
    assert (img[regions["agent"]] == base[regions["agent"]]).all(axis=-1).mean() > 0.98
    # One video frame per agent step, as DMCGB does.
    env.step(np.zeros(6))
    assert hook.frame_index == 1
    img = env.render().astype(np.int32)
    sky = _regions(env)["sky"]
    assert (img[sky] == frames[1].astype(np.int32)[sky]).all(axis=-1).mean() > 0.98


@needs_data
def test_video_hard_replaces_sky_and_floor(train, regions):
    env = make_env("walker-walk", "video_hard", seed=0, videos=DMCGB)  # DMCGB data dir
    env.reset()
    hook = _hook(env, VideoBackground)
    assert hook.source.folder == VIDEO_HARD
    bg = _decode(hook.source.paths[hook.video_index], 64)[0].astype(np.int32)
    base = _render_state_of(train, train)
    img = _render_state_of(train, env)
    assert (img[regions["sky"]] == bg[regions["sky"]]).all(axis=-1).mean() > 0.98
    assert (img[regions["floor"]] == bg[regions["floor"]]).all(axis=-1).mean() > 0.9
    assert (img[regions["agent"]] == base[regions["agent"]]).all(axis=-1).mean() > 0.98


def test_procedural_videos_are_reported_and_move(caplog):
    with caplog.at_level("WARNING", logger="alda.envs"):
        env = make_env("walker-walk", "video_easy", seed=0, image_size=32)
    assert "NOT the benchmark" in caplog.text
    hook = _hook(env, VideoBackground)
    assert isinstance(hook.source, ProceduralVideos) and not hook.source.is_benchmark
    frames = hook.source.frames(0, 32, 32).astype(np.int32)
    assert frames.shape == (ProceduralVideos.N_FRAMES, 32, 32, 3)
    step = np.abs(np.diff(frames, axis=0)).mean()
    assert 0.2 < step < 12  # moving, smoothly
    assert frames.std() > 15  # textured, not flat
    assert np.array_equal(frames, ProceduralVideos("video_easy", 10).frames(0, 32, 32))


# ----------------------------------------------------------------------------- distracting cs


@pytest.fixture(scope="module")
def dcs():
    videos = VIDEO_HARD if VIDEO_HARD.is_dir() else None
    env = make_env("walker-walk", "distracting_cs", seed=0, videos=videos, action_repeat=1)
    env.reset()
    return env


def test_distracting_cs_camera_moves_over_an_episode(dcs, train):
    cam = _hook(dcs, DCSCamera)
    dcs.reset(seed=3)
    for _ in range(40):
        dcs.step(np.zeros(6))
    path = np.array(cam.path)
    assert len(path) == 41
    assert np.ptp(path[:, 1:3], axis=0).max() > 1e-3  # azimuth / elevation change
    assert np.ptp(path[:, 3]) > 1e-4  # roll changes
    s = 0.025
    assert np.all(np.abs(path[:, 3]) <= np.pi / 2 * s + 1e-9)
    assert np.all(path[:, 2] <= np.pi / 2 + 1e-9)  # upper quadrant
    # Same physics state, two camera states: different pictures.
    first = dcs.render_current()
    cam.sphere = cam.sphere + np.array([0.0, 0.02, -0.02])
    assert not np.array_equal(first, dcs.render_current())


def test_distracting_cs_background_every_2_steps_and_reverses(dcs):
    bg = _hook(dcs, DCSBackground)
    dcs.reset(seed=5)
    n = len(bg._frames)
    bg.frame_index, bg.direction, bg._dirty = n - 3, 1, True
    seen = []
    for _ in range(8):
        dcs.step(np.zeros(6))  # action_repeat=1: one simulator step per agent step
        seen.append(bg.frame_index)
        # The texture uploaded for this render is that frame (mirrored for the camera).
        size = bg.sky_size
        tex = dcs.physics.model.tex_data[bg.adr : bg.adr + size * size * 3]
        assert np.array_equal(tex.reshape(size, size, 3), bg._frames[bg.frame_index, :, ::-1])
    assert seen == [n - 3, n - 2, n - 2, n - 1, n - 1, n - 2, n - 2, n - 3]
    bg.frame_index, bg.direction, bg._dirty = 1, -1, True
    seen = []
    for _ in range(4):
        dcs.step(np.zeros(6))
        seen.append(bg.frame_index)
    assert seen[-1] > 0 and 0 in seen and bg.direction == 1  # bounced at the start


@needs_data
def test_distracting_cs_shows_mp4_frames_in_the_sky(dcs):
    bg = _hook(dcs, DCSBackground)
    assert bg.n_videos == 2  # intensity 0.025 -> the first 2 videos
    dcs.reset(seed=1)
    frames = _decode(bg.source.paths[bg.video_index], bg.sky_size)
    assert bg.source.names[: bg.n_videos] == ["video0", "video4"]
    assert np.array_equal(bg._frames, frames)


def test_distracting_cs_colours_and_floor_alpha():
    env = make_env("cartpole-balance", "distracting_cs", seed=2, image_size=32)
    env.reset()
    colour = _hook(env, DCSColor)
    model = env.physics.model
    assert model.mat_rgba[model.name2id("grid", "material"), 3] == pytest.approx(0.3)
    start = colour.current.copy()
    for _ in range(5):
        env.step(np.zeros(1))
    assert not np.array_equal(start, colour.current)  # dynamic
    assert np.all(colour.current >= colour.low) and np.all(colour.current <= colour.high)
    assert np.all(colour.high - colour.low <= 2 * 0.025 + 1e-6)
    assert np.allclose(model.mat_rgba[:, :3], colour.current)


@pytest.fixture(scope="module")
def davis_tree(tmp_path_factory):
    """A DAVIS-2017 layout built from the shared video_hard frames (JPEGs written by PyAV)."""
    if not VIDEO_HARD.is_dir():
        pytest.skip("../shared/data not present")
    root = tmp_path_factory.mktemp("davis")
    for name, video in (("bmx-bumps", "video0.mp4"), ("bear", "video4.mp4"),
                        ("zz-extra", "video11.mp4")):
        folder = root / "DAVIS" / "JPEGImages" / "480p" / name
        folder.mkdir(parents=True)
        with av.open(str(VIDEO_HARD / video)) as c:
            for i, frame in enumerate(c.decode(video=0)):
                if i == 12:
                    break
                with av.open(str(folder / f"{i:05d}.jpg"), "w", format="image2") as out:
                    stream = out.add_stream("mjpeg")
                    stream.width, stream.height, stream.pix_fmt = 352, 352, "yuvj420p"
                    for packet in stream.encode(frame.reformat(format="yuvj420p")):
                        out.mux(packet)
                    for packet in stream.encode(None):
                        out.mux(packet)
    return root


def test_davis_tree_works_from_any_level(davis_tree):
    for path in (davis_tree, davis_tree / "DAVIS", davis_tree / "DAVIS" / "JPEGImages",
                 davis_tree / "DAVIS" / "JPEGImages" / "480p"):
        env = make_env("walker-walk", "distracting_cs", seed=0, image_size=32, videos=path)
        bg = _hook(env, DCSBackground)
        # Training-split order first: bear, bmx-bumps; then others.
        assert bg.source.names == ["bear", "bmx-bumps", "zz-extra"]
    env.reset()
    assert len(bg._frames) == 12
    jpg = sorted(bg.source.dirs[bg.video_index].glob("*.jpg"))[bg.frame_index]
    expected = _decode(jpg, bg.sky_size)[0]
    assert np.array_equal(bg._frames[bg.frame_index], expected)
    env.step(np.zeros(6))
    size = bg.sky_size
    tex = env.physics.model.tex_data[bg.adr : bg.adr + size * size * 3].reshape(size, size, 3)
    assert np.array_equal(tex, bg._frames[bg.frame_index, :, ::-1])
    # The DMCGB video suites read DAVIS trees too.
    env = make_env("walker-walk", "video_easy", seed=0, image_size=32, videos=davis_tree)
    assert env.reset()[0].shape == (9, 32, 32)


# ----------------------------------------------------------------------------- determinism


def _episodes(env, n=3, steps=2):
    obs = []
    for _ in range(n):
        obs.append(env.reset()[0])
        for _ in range(steps):
            obs.append(env.step(np.full(env.action_space.shape, 0.3, np.float32))[0])
    return np.stack(obs)


@pytest.mark.parametrize("suite", ["color_hard", "video_hard", "distracting_cs"])
def test_same_seed_same_pixels_other_seed_other_draws(suite):
    kwargs = {"image_size": 32}
    if suite != "color_hard" and VIDEO_HARD.is_dir():
        kwargs["videos"] = VIDEO_HARD
    a = make_env("cartpole-balance", suite, seed=11, **kwargs)
    b = make_env("cartpole-balance", suite, seed=11, **kwargs)
    assert np.array_equal(_episodes(a), _episodes(b))

    def draws(seed):
        env = make_env("cartpole-balance", suite, seed=seed, **kwargs)
        out = []
        for _ in range(6):
            env.reset()
            if suite == "color_hard":
                out.append(env.distractions[0].current)
            elif suite == "video_hard":
                out.append(_hook(env, VideoBackground).video_index)
            else:
                bg, cam = _hook(env, DCSBackground), _hook(env, DCSCamera)
                out.append((bg.video_index, bg.frame_index, tuple(cam.path[0].round(6))))
        return out

    assert draws(11) == draws(11)
    assert draws(11) != draws(12)
