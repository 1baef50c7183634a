"""distracting_cs: the Distracting Control Suite as DMCGB configures it (docs/method.md).

Three dynamic distractions at one intensity ``s`` (0.025 in the paper):

* background: the skybox texture shows frames of one video per episode (from the first N
  videos of the source), starting at a random frame in a random direction, advancing
  every 2 simulator steps and reversing at either end; floor alpha per domain;
* camera: a random walk in velocity on a sphere around the camera's look-at point, within
  angle/zoom limits that scale with ``s`` (upper quadrant except for reacher), plus roll;
* colour: every material's RGB drawn around its original within +-s, then a random walk
  of std 0.03*s per simulator step.

The skybox texture is shrunk once at construction (the video replaces it entirely) so that
re-uploading it each agent step stays cheap.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from alda.envs.dmc import Distraction, PixelDMC, XmlAssets, edit_texture
from alda.envs.rendering import upload_texture
from alda.envs.videos import VideoSource
from alda.errors import AldaError

# Number of background videos by intensity; 0.3 and above use all of them.
NUM_VIDEOS = {0.025: 2, 0.05: 2, 0.1: 4, 0.15: 6, 0.2: 8}
GROUND_ALPHA = {
    "walker": 1.0, "cheetah": 1.0, "humanoid": 1.0, "quadruped": 1.0,
    "cartpole": 0.3, "finger": 0.3, "ball_in_cup": 0.3,
    "reacher": 0.0,
}
FRAME_EVERY = 2  # simulator steps per background frame


def num_videos(intensity: float, available: int) -> int:
    return min(available, NUM_VIDEOS.get(intensity, available))


class DCSBackground(Distraction):
    def __init__(self, domain: str, source: VideoSource, intensity: float, sky_size: int):
        self.domain = domain
        self.source = source
        self.n_videos = num_videos(intensity, len(source))
        self.sky_size = int(sky_size)
        self.ground_alpha = GROUND_ALPHA.get(domain, 1.0)
        self.video_index = -1
        self.frame_index = 0
        self.direction = 1
        self._frames: np.ndarray | None = None
        self._dirty = False

    def edit_model(self, model: XmlAssets) -> XmlAssets:
        s = str(self.sky_size)
        model, found = edit_texture(model, "skybox", width=s, height=s)
        if not found:
            raise AldaError(f"distracting_cs needs a 'skybox' texture; {self.domain} has none")
        return model

    def setup(self, env: PixelDMC, model_source: Callable[[], XmlAssets]) -> None:
        self.physics = env.physics
        model = env.physics.model
        self.tex_id = model.name2id("skybox", "texture")
        self.adr = int(model.tex_adr[self.tex_id])
        w, h = int(model.tex_width[self.tex_id]), int(model.tex_height[self.tex_id])
        self.nch = int(model.tex_nchannel[self.tex_id])
        self.faces = h // w  # a cube texture stores its 6 faces one below the other
        self.grid_mat = model.name2id("grid", "material")

    def reset(self, rng: np.random.Generator) -> None:
        if self.grid_mat >= 0:
            self.physics.model.mat_rgba[self.grid_mat, 3] = self.ground_alpha
        self.video_index = int(rng.integers(self.n_videos))
        self._frames = self.source.frames(self.video_index, self.sky_size, self.sky_size)
        self.frame_index = int(rng.integers(len(self._frames)))
        self.direction = int(rng.choice([-1, 1]))
        self._dirty = True

    def substep(self, rng: np.random.Generator, sim_step: int) -> None:
        if sim_step % FRAME_EVERY or self._frames is None or len(self._frames) < 2:
            return
        nxt = self.frame_index + self.direction
        if not 0 <= nxt < len(self._frames):  # bounce off either end
            self.direction = -self.direction
            nxt = self.frame_index + self.direction
        self.frame_index = nxt
        self._dirty = True

    def before_render(self) -> None:
        if not self._dirty or self._frames is None:
            return
        # Mirrored: the cube face the task cameras look at shows texels right-to-left.
        frame = self._frames[self.frame_index, :, ::-1]
        size = self.sky_size * self.sky_size
        view = self.physics.model.tex_data[self.adr : self.adr + self.faces * size * self.nch]
        view = view.reshape(self.faces, size, self.nch)
        view[:, :, :3] = frame.reshape(1, size, 3)  # the same frame on every face
        upload_texture(self.physics, self.tex_id)
        self._dirty = False

    def describe(self) -> str:
        return (f"distracting_cs background: first {self.n_videos} of "
                f"{self.source.description}")


def _cart2sphere(v: np.ndarray) -> np.ndarray:
    r = float(np.linalg.norm(v))
    return np.array([r, np.arctan2(v[1], v[0]), np.arctan2(np.hypot(v[0], v[1]), v[2])])


def _sphere2cart(s: np.ndarray) -> np.ndarray:
    r, h, v = s
    return np.array([r * np.sin(v) * np.cos(h), r * np.sin(v) * np.sin(h), r * np.cos(v)])


def _clip_range(lim: tuple, start: float, lo: float, hi: float) -> tuple[float, float]:
    """Intersect a range with [lo, hi]; a camera starting outside keeps its start value
    (clipped into [lo, hi]) instead of an empty range."""
    a, b = max(lim[0], lo), min(lim[1], hi)
    if a > b:
        a = b = float(np.clip(start, lo, hi))
    return a, b


def _look_at(target: np.ndarray, position: np.ndarray, keep_up: bool) -> np.ndarray:
    """Camera rotation (columns = camera x, y, z in world) looking from position at target.

    MuJoCo cameras look along their -z axis. ``keep_up`` keeps the camera's x axis
    horizontal (no roll); otherwise the smallest rotation from looking straight down is
    used, which stays smooth above the target (reacher's top-down camera).
    """
    forward = target - position
    forward = forward / max(np.linalg.norm(forward), 1e-9)
    if keep_up:
        up = np.array([0.0, 0.0, 1.0])
        x = np.cross(forward, up)
        if np.linalg.norm(x) < 1e-6:  # looking straight up or down
            x = np.cross(forward, np.array([0.0, 1.0, 0.0]))
        x /= np.linalg.norm(x)
        z = -forward
        y = np.cross(z, x)
        return np.stack([x, y, z], axis=1)
    start = np.array([0.0, 0.0, -1.0])
    axis = np.cross(start, forward)
    sin, cos = np.linalg.norm(axis), float(np.dot(start, forward))
    if sin < 1e-9:
        return np.eye(3) if cos > 0 else np.diag([1.0, -1.0, -1.0])
    return _axis_angle(axis / sin, np.arctan2(sin, cos))


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


class DCSCamera(Distraction):
    """Spherical random walk of the render camera (with roll), scaled by intensity."""

    def __init__(self, domain: str, intensity: float) -> None:
        s = float(intensity)
        self.h_delta = self.v_delta = self.roll_delta = np.pi / 2 * s
        self.vel_std, self.max_vel = 0.1 * s, 0.4 * s
        self.roll_std, self.max_roll_vel = np.pi / 300 * s, np.pi / 50 * s
        self.zoom_in, self.zoom_out = 0.5 * s, 1.5 * s
        self.upper_quadrant = domain != "reacher"
        self.path: list[np.ndarray] = []  # (radius, azimuth, polar, roll) per render
        self.intensity = s

    def describe(self) -> str:
        return f"camera motion at {self.intensity}"

    def setup(self, env: PixelDMC, model_source: Callable[[], XmlAssets]) -> None:
        self.physics = env.physics
        self.cam = env.camera_id
        if self.cam < 0:
            raise AldaError(f"distracting_cs needs a model camera; {env.task_name} has none")
        mode = int(self.physics.model.cam_mode[self.cam])
        if mode not in (0, 1, 2):  # fixed, track, trackcom
            raise AldaError(
                "distracting_cs camera motion supports fixed, track and trackcom cameras; "
                f"camera {self.cam} of {env.task_name} has mode {mode}"
            )
        self.fixed = mode == 0

    def _agent_centre(self) -> np.ndarray:
        return np.array(self.physics.data.subtree_com[1])

    def _lookat_point(self) -> np.ndarray:
        """A point on the unmodified camera's axis, as far away as the agent."""
        data = self.physics.data
        pos = np.array(data.cam_xpos[self.cam])
        dist = np.linalg.norm(pos - self._agent_centre())
        return pos + data.cam_xmat[self.cam].reshape(3, 3) @ np.array([0.0, 0.0, -dist])

    def reset(self, rng: np.random.Generator) -> None:
        start = np.array(self.physics.data.cam_xpos[self.cam])
        self.fixed_target = self._lookat_point()
        if not self.fixed:
            start = start - self._agent_centre()
        r, h, v = _cart2sphere(start)
        self.vel_scale = r / 4.0  # slower motion for cameras closer than the usual 4 m
        self.h_lim = (h - self.h_delta, h + self.h_delta)
        self.v_lim = (v - self.v_delta, v + self.v_delta)
        if self.upper_quadrant:
            self.v_lim = _clip_range(self.v_lim, v, 0.0, np.pi / 2)
            self.h_lim = _clip_range(self.h_lim, h, -np.pi, 0.0)
        self.r_lim = (max(r * (1 - self.zoom_in), 0.0), r * (1 + self.zoom_out))
        self.roll_lim = (-self.roll_delta, self.roll_delta)
        self.sphere = np.array([
            rng.uniform(*self.r_lim), rng.uniform(*self.h_lim), rng.uniform(*self.v_lim)
        ])
        self.roll = rng.uniform(*self.roll_lim)
        direction = rng.normal(size=3)
        self.vel = direction / max(np.linalg.norm(direction), 1e-9) * rng.uniform(0, self.max_vel)
        self.roll_vel = rng.uniform(-self.max_roll_vel, self.max_roll_vel)
        self.path = []
        self._walk(rng)

    def substep(self, rng: np.random.Generator, sim_step: int) -> None:
        self._walk(rng)

    def _walk(self, rng: np.random.Generator) -> None:
        noise = rng.normal(size=4)
        limit = self.max_vel * self.vel_scale
        self.vel = self.vel + noise[:3] * self.vel_std * self.vel_scale
        speed = np.linalg.norm(self.vel)
        if speed > limit:
            self.vel *= limit / speed
        self.roll_vel = float(np.clip(self.roll_vel + noise[3] * self.roll_std,
                                      -self.max_roll_vel, self.max_roll_vel))
        here = _sphere2cart(self.sphere)
        nxt = _cart2sphere(here + self.vel)
        nxt = np.array([np.clip(nxt[0], *self.r_lim), np.clip(nxt[1], *self.h_lim),
                        np.clip(nxt[2], *self.v_lim)])
        self.vel = _sphere2cart(nxt) - here  # what is left of the velocity after clipping
        self.sphere = nxt
        roll = float(np.clip(self.roll + self.roll_vel, *self.roll_lim))
        self.roll_vel, self.roll = roll - self.roll, roll

    def before_render(self) -> None:
        data = self.physics.data
        self._saved = (np.array(data.cam_xpos[self.cam]), np.array(data.cam_xmat[self.cam]))
        position = _sphere2cart(self.sphere)
        if self.fixed:
            target = self.fixed_target
        else:
            target = self._lookat_point()
            position = position + self._agent_centre()
        rot = _look_at(target, position, keep_up=self.upper_quadrant)
        rot = rot @ _axis_angle(np.array([0.0, 0.0, 1.0]), self.roll)
        data.cam_xpos[self.cam] = position
        data.cam_xmat[self.cam] = rot.ravel()
        self.path.append(np.concatenate([self.sphere, [self.roll]]))

    def after_render(self) -> None:
        # Physics owns cam_xpos/cam_xmat; restore them so the next look-at is unbiased.
        data = self.physics.data
        data.cam_xpos[self.cam], data.cam_xmat[self.cam] = self._saved


class DCSColor(Distraction):
    """All material colours within +-s of their originals, random-walking each sim step."""

    def __init__(self, intensity: float) -> None:
        self.max_delta = float(intensity)
        self.step_std = 0.03 * float(intensity)

    def describe(self) -> str:
        return f"material colours +-{self.max_delta}"

    def setup(self, env: PixelDMC, model_source: Callable[[], XmlAssets]) -> None:
        self.physics = env.physics
        original = np.array(self.physics.model.mat_rgba[:, :3])
        self.low = np.clip(original - self.max_delta, 0.0, 1.0)
        self.high = np.clip(original + self.max_delta, 0.0, 1.0)
        self.current = original

    def reset(self, rng: np.random.Generator) -> None:
        self.current = self.low + rng.random(self.low.shape) * (self.high - self.low)

    def substep(self, rng: np.random.Generator, sim_step: int) -> None:
        step = rng.normal(0.0, self.step_std, self.current.shape)
        self.current = np.clip(self.current + step, self.low, self.high)

    def before_render(self) -> None:
        self.physics.model.mat_rgba[:, :3] = self.current


def dcs_distractions(
    domain: str, intensity: float, source: VideoSource, image_size: int
) -> list[Distraction]:
    sky = int(min(512, max(128, 2 * image_size)))
    return [
        DCSBackground(domain, source, intensity, sky),
        DCSCamera(domain, intensity),
        DCSColor(intensity),
    ]
