"""Video sources for the video suites and distracting_cs, and the DMCGB video backgrounds.

Sources:

* :class:`Mp4Folder`: a folder of ``*.mp4`` files, DMCGB layout (``<dir>/video_hard/
  video0.mp4 ...``; the folder itself or its ``video_easy`` / ``video_hard`` subfolder).
* :class:`DavisTree`: a DAVIS-2017 JPEG tree ``DAVIS/JPEGImages/480p/<name>/00000.jpg``;
  the path given may be the folder above ``DAVIS``, ``DAVIS``, ``JPEGImages`` or ``480p``.
* :class:`ProceduralVideos`: built in, needs no download: slowly drifting, coloured
  multi-scale noise. It is *not* the benchmark's videos, and says so in its description
  and a log line.

:class:`VideoBackground` is DMCGB's video_easy / video_hard: the skybox (and, for
video_hard, the floor) is made green once at construction, and every rendered frame has
its green pixels replaced by the current video frame resized to the observation, the video
advancing one frame per agent step, as the benchmark does.
"""

from __future__ import annotations

import logging
import re
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

import numpy as np

from alda.envs.dmc import Distraction, PixelDMC, XmlAssets, edit_texture
from alda.errors import AldaError

log = logging.getLogger(__name__)

# The DAVIS 2017 training split (dataset facts: 60 names, alphabetical). distracting_cs
# draws its backgrounds from the first N of these.
DAVIS17_TRAIN = (
    "bear bmx-bumps boat boxing-fisheye breakdance-flare bus car-turn cat-girl classic-car "
    "color-run crossing dance-jump dancing disc-jockey dog-agility dog-gooses dogs-scale "
    "drift-turn drone elephant flamingo hike hockey horsejump-low kid-football kite-walk "
    "koala lady-running lindy-hop longboard lucia mallard-fly mallard-water miami-surf "
    "motocross-bumps motorbike night-race paragliding planes-water rallye rhino rollerblade "
    "schoolgirls scooter-board scooter-gray sheep skate-park snowboard soccerball stroller "
    "stunt surf swing tennis tractor-sand train tuk-tuk upside-down varanus-cage walking"
).split()

_CACHE_BYTES = 256 * 2**20  # decoded videos kept per process, shared by all sources
_cache: OrderedDict[tuple, np.ndarray] = OrderedDict()


def _natural_key(text: str) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


def _cached(key: tuple, make: Callable[[], np.ndarray]) -> np.ndarray:
    if key in _cache:
        _cache.move_to_end(key)
        return _cache[key]
    frames = make()
    frames.setflags(write=False)
    _cache[key] = frames
    while sum(v.nbytes for v in _cache.values()) > _CACHE_BYTES and len(_cache) > 1:
        _cache.popitem(last=False)
    return frames


class VideoSource:
    """Numbered videos; ``frames(i, w, h)`` is (T, h, w, 3) uint8, resized (aspect ignored)."""

    is_benchmark: bool = True
    description: str = ""
    names: list[str]

    def __len__(self) -> int:
        return len(self.names)

    def frames(self, index: int, width: int, height: int) -> np.ndarray:
        key = (self.description, index, width, height)
        return _cached(key, lambda: self._load(index, width, height))

    def _load(self, index: int, width: int, height: int) -> np.ndarray:
        raise NotImplementedError


def _decode(path: Path, width: int, height: int) -> np.ndarray:
    """All frames of a video or image file, resized by swscale (area filter)."""
    import av

    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise AldaError(f"cannot decode video {str(path)!r}: it has no video stream")
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            frames = [
                f.to_ndarray(format="rgb24", width=width, height=height, interpolation="AREA")
                for f in container.decode(stream)
            ]
    except AldaError:
        raise
    except (av.error.FFmpegError, OSError, ValueError) as exc:
        raise AldaError(f"cannot decode video {str(path)!r}: {exc}") from exc
    if not frames:
        raise AldaError(f"cannot decode video {str(path)!r}: no frames")
    return np.stack(frames)


def _probe(path: Path) -> None:
    """Open the container header: catches files that are not videos at construction."""
    import av

    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise AldaError(f"cannot decode video {str(path)!r}: it has no video stream")
    except AldaError:
        raise
    except (av.error.FFmpegError, OSError, ValueError) as exc:
        raise AldaError(f"cannot decode video {str(path)!r}: {exc}") from exc


class Mp4Folder(VideoSource):
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.paths = sorted(folder.glob("*.mp4"), key=lambda p: _natural_key(p.name))
        if not self.paths:
            raise AldaError(f"no .mp4 files in {str(folder)!r}")
        for path in self.paths:
            _probe(path)
        self.names = [p.stem for p in self.paths]
        self.description = f"{len(self.paths)} mp4 videos from {folder}"

    def _load(self, index: int, width: int, height: int) -> np.ndarray:
        return _decode(self.paths[index], width, height)


class DavisTree(VideoSource):
    def __init__(self, frames_root: Path) -> None:
        self.root = frames_root
        present = {
            d.name: d
            for d in frames_root.iterdir()
            if d.is_dir() and any(d.glob("*.jpg"))
        }
        if not present:
            raise AldaError(f"no DAVIS videos (<name>/00000.jpg) in {str(frames_root)!r}")
        # The training split's order first (distracting_cs takes the first N), then the rest.
        ordered = [n for n in DAVIS17_TRAIN if n in present]
        ordered += sorted(n for n in present if n not in DAVIS17_TRAIN)
        self.names = ordered
        self.dirs = [present[n] for n in ordered]
        self.description = f"{len(ordered)} DAVIS videos from {frames_root}"

    def _load(self, index: int, width: int, height: int) -> np.ndarray:
        files = sorted(self.dirs[index].glob("*.jpg"), key=lambda p: _natural_key(p.name))
        return np.concatenate([_decode(f, width, height) for f in files])


class ProceduralVideos(VideoSource):
    """Deterministic synthetic videos: drifting multi-scale noise under a random palette."""

    is_benchmark = False
    N_FRAMES = 100

    def __init__(self, kind: str, count: int) -> None:
        self.kind = kind
        self.names = [f"procedural-{kind}-{i}" for i in range(count)]
        self.description = (
            f"alda's built-in procedural videos ({count}, {kind}): NOT the benchmark's "
            "videos; pass videos=PATH (DMCGB mp4 folder or DAVIS tree) for those"
        )
        self._salt = sum(map(ord, kind))

    def _load(self, index: int, width: int, height: int) -> np.ndarray:
        return procedural_video(
            [self._salt, index], self.N_FRAMES, height, width
        )


def _noise_spectrum(rng: np.random.Generator, h: int, w: int, slope: float) -> np.ndarray:
    """Random complex spectrum with 1/f^slope amplitude, in cycles per image (size-free)."""
    fy = np.fft.fftfreq(h)[:, None] * h
    fx = np.fft.fftfreq(w)[None, :] * w
    radius = np.sqrt(fx**2 + fy**2)
    amp = 1.0 / np.maximum(radius, 1.0) ** slope
    amp[radius > min(h, w) / 4] = 0.0  # low-pass: smooth at any resolution
    amp[0, 0] = 0.0
    phase = rng.uniform(0, 2 * np.pi, (h, w))
    return amp * np.exp(1j * phase) * rng.normal(1.0, 0.3, (h, w))


def procedural_video(seed, n_frames: int, height: int, width: int) -> np.ndarray:
    """(n_frames, height, width, 3) uint8 of smoothly moving, natural-looking colour fields.

    Two noise layers drift at different velocities (a Fourier phase shift per frame, so
    motion is sub-pixel smooth) and a third slowly morphs; the luminance field is mapped
    through a random 4-colour palette and shaded by the second layer.
    """
    rng = np.random.default_rng(seed)
    h, w = int(height), int(width)
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    layers = []
    for slope in (1.6, 1.2):
        spec = _noise_spectrum(rng, h, w, slope)
        angle = rng.uniform(0, 2 * np.pi)
        speed = rng.uniform(0.15, 0.6)  # image sizes per 100 frames
        vy, vx = speed * np.sin(angle) / 100.0, speed * np.cos(angle) / 100.0
        layers.append((spec, vy * h, vx * w))
    morph_a = _noise_spectrum(rng, h, w, 1.4)
    morph_b = _noise_spectrum(rng, h, w, 1.4)
    hues = rng.uniform(0, 1) + np.array([0.0, 0.12, 0.3, 0.55]) * rng.choice([-1, 1])
    sats = rng.uniform(0.25, 0.8, 4)
    vals = np.sort(rng.uniform(0.15, 0.95, 4))
    palette = _hsv_to_rgb(np.mod(hues, 1.0), sats, vals)  # (4, 3)
    stops = np.linspace(0.0, 1.0, 4)
    out = np.empty((n_frames, h, w, 3), np.uint8)
    fields = np.empty((n_frames, 2, h, w))
    for t in range(n_frames):
        for k, (spec, sy, sx) in enumerate(layers):
            shift = np.exp(-2j * np.pi * (fy * sy * t + fx * sx * t))
            fields[t, k] = np.fft.ifft2(spec * shift).real
        phase = 0.5 * np.pi * (1 + np.sin(2 * np.pi * t / n_frames))
        fields[t, 0] += 0.5 * np.fft.ifft2(np.cos(phase) * morph_a + np.sin(phase) * morph_b).real
    for k in range(2):
        f = fields[:, k]
        lo, hi = np.percentile(f, [2, 98])
        fields[:, k] = np.clip((f - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
    lum, shade = fields[:, 0], fields[:, 1]
    rgb = np.stack([np.interp(lum, stops, palette[:, c]) for c in range(3)], axis=-1)
    rgb *= (0.75 + 0.25 * shade)[..., None]
    out[:] = np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return out


def _hsv_to_rgb(h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    i = np.floor(h * 6.0).astype(int) % 6
    f = h * 6.0 - np.floor(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    table = np.stack(
        [np.stack(c, -1) for c in ((v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v),
                                   (v, p, q))]
    )
    return table[i, np.arange(len(h))]


PROCEDURAL_COUNTS = {"video_easy": 10, "video_hard": 100, "distracting_cs": 60}


def _davis_frames_root(path: Path) -> Path | None:
    for candidate in (
        path / "DAVIS" / "JPEGImages" / "480p",
        path / "JPEGImages" / "480p",
        path / "480p",
        path,
    ):
        if candidate.is_dir() and any(
            d.is_dir() and any(d.glob("*.jpg")) for d in candidate.iterdir()
        ):
            return candidate
    return None


def open_videos(path: str | Path | None, suite: str) -> VideoSource:
    """The video source for a suite: a DMCGB mp4 folder, a DAVIS tree, or the built-in one."""
    if path is None:
        source = ProceduralVideos(suite, PROCEDURAL_COUNTS.get(suite, 10))
        log.warning("%s: no video dataset given; using %s", suite, source.description)
        return source
    path = Path(path).expanduser()
    if not path.exists():
        raise AldaError(f"video dataset path {str(path)!r} does not exist")
    if path.is_file():
        if path.suffix.lower() != ".mp4":
            raise AldaError(f"video dataset {str(path)!r}: expected a folder or an .mp4 file")
        source = Mp4Folder.__new__(Mp4Folder)
        _probe(path)
        source.folder, source.paths, source.names = path.parent, [path], [path.stem]
        source.description = f"1 mp4 video {path}"
        return source
    # DMCGB keeps each suite's videos in a subfolder named after it.
    for sub in (suite, "video_hard", "video_easy"):
        if (path / sub).is_dir() and any((path / sub).glob("*.mp4")):
            return Mp4Folder(path / sub)
    if any(path.glob("*.mp4")):
        return Mp4Folder(path)
    root = _davis_frames_root(path)
    if root is not None:
        return DavisTree(root)
    raise AldaError(
        f"no videos found in {str(path)!r}: expected .mp4 files (DMCGB layout, e.g. "
        "DIR/video_hard/video0.mp4) or a DAVIS-2017 tree (DIR/DAVIS/JPEGImages/480p/"
        "<name>/00000.jpg)"
    )


# ----------------------------------------------------------------------------- DMCGB video

GREEN = ".2 .8 .2"


def green_mask(image: np.ndarray) -> np.ndarray:
    """DMCGB's chroma key: hue 100-185 deg, saturation >= 80/255, value >= 70/255."""
    rgb = image.astype(np.float32)
    maxc = rgb.max(axis=-1)
    minc = rgb.min(axis=-1)
    delta = maxc - minc
    safe = np.where(delta > 0, delta, 1.0)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    hue = np.where(
        maxc == r, (g - b) / safe, np.where(maxc == g, 2.0 + (b - r) / safe, 4.0 + (r - g) / safe)
    )
    hue = np.mod(hue * 60.0, 360.0)
    sat = np.where(maxc > 0, delta / np.maximum(maxc, 1e-6), 0.0) * 255.0
    return (delta > 0) & (hue >= 100) & (hue <= 185) & (sat >= 80) & (maxc >= 70)


class VideoBackground(Distraction):
    """video_easy (sky) / video_hard (sky and floor): chroma-keyed video frames."""

    def __init__(self, suite: str, source: VideoSource) -> None:
        self.suite = suite
        self.source = source
        self.floor = suite == "video_hard"
        self.video_index = -1
        self.frame_index = 0
        self._frames: np.ndarray | None = None
        self._size = (0, 0)

    def edit_model(self, model: XmlAssets) -> XmlAssets:
        # A uniform green sky needs no resolution: shrink it to keep uploads trivial.
        model, _ = edit_texture(
            model, "skybox", rgb1=GREEN, rgb2=GREEN, markrgb=GREEN, width="16", height="16"
        )
        if self.floor:
            model, _ = edit_texture(model, "grid", rgb1=GREEN, rgb2=GREEN, markrgb=GREEN)
        return model

    def setup(self, env: PixelDMC, model_source: Callable[[], XmlAssets]) -> None:
        self._size = (env.image_size, env.image_size)

    def reset(self, rng: np.random.Generator) -> None:
        self.video_index = int(rng.integers(len(self.source)))
        self._frames = self.source.frames(self.video_index, *self._size)
        self.frame_index = 0

    def agent_step(self, rng: np.random.Generator) -> None:
        self.frame_index += 1

    def current_background(self) -> np.ndarray:
        return self._frames[self.frame_index % len(self._frames)]

    def process_frame(self, frame: np.ndarray) -> np.ndarray:
        if self._frames is None:
            return frame
        mask = green_mask(frame)
        return np.where(mask[..., None], self.current_background(), frame)

    def describe(self) -> str:
        return f"{self.suite}: {self.source.description}"
