"""color_easy / color_hard: one colour preset per episode on the agent, skybox and floor.

A preset sets four RGB triples (docs/method.md, "Benchmarks"): ``self_rgb`` (the agent's ``self``
material), ``skybox_rgb`` (the skybox gradient's first colour), ``grid_rgb1`` and
``grid_rgb2`` (the floor checker's two colours). Presets come from a user-given file (the
benchmark's ``color_*.json`` or ``color_*.pt``) or, with none given, from the project's own
100 presets per level, drawn once with a fixed seed from the distribution docs/method.md
describes.

Presets are applied in place: the skybox and floor textures are rewritten in
``model.tex_data`` from per-texel maps computed once at construction, then re-uploaded.
"""

from __future__ import annotations

import json
import logging
import numbers
import pickle
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from alda.envs.dmc import Distraction, PixelDMC, XmlAssets, edit_texture, rgb_attr, texture_attrs
from alda.envs.rendering import upload_texture
from alda.errors import AldaError

log = logging.getLogger(__name__)

PRESET_KEYS = ("self_rgb", "skybox_rgb", "grid_rgb1", "grid_rgb2")
DEFAULTS = {
    "self_rgb": (0.7, 0.5, 0.3),
    "skybox_rgb": (0.4, 0.6, 0.8),
    "grid_rgb1": (0.1, 0.2, 0.3),
}
NOISE_STD = {"color_easy": 0.1, "color_hard": 0.2}
OWN_PRESETS_SEED = 20250713  # fixed: the project's presets are one set, not per-env
N_PRESETS = 100


@dataclass(frozen=True)
class ColorPreset:
    self_rgb: tuple[float, float, float]
    skybox_rgb: tuple[float, float, float]
    grid_rgb1: tuple[float, float, float]
    grid_rgb2: tuple[float, float, float]

    @classmethod
    def from_mapping(cls, item, where: str) -> ColorPreset:
        """One preset from a mapping of the four keys, each an RGB triple in [0, 1];
        `where` names the file and the preset's index in the errors."""
        keys = ", ".join(PRESET_KEYS)
        if not isinstance(item, dict):
            raise AldaError(f"{where}: a preset must be a mapping with keys {keys}, got "
                            f"{_shown(item)}")
        values = {}
        for key in PRESET_KEYS:
            if key not in item:
                raise AldaError(f"{where}: key {key!r} is missing (each preset needs {keys})")
            values[key] = _rgb(item[key], f"{where}, key {key!r}")
        return cls(**values)


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


RGB_TOLERANCE = 1e-6  # a file's rounding just past 0 or 1 is clipped, anything more refused


def _rgb(value: object, where: str) -> tuple[float, float, float]:
    """Three numbers in [0, 1] (a list, tuple or array of them), or one AldaError."""
    bad = AldaError(f"{where}: expected 3 numbers in [0, 1] (red, green, blue), got "
                    f"{_shown(value)}")
    if isinstance(value, (str, bytes, dict, bool)) or value is None:
        raise bad
    items = value.tolist() if hasattr(value, "tolist") else value  # numpy, torch
    if not isinstance(items, (list, tuple)) or any(
            isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) for v in items):
        raise bad
    rgb = np.asarray(items, dtype=np.float64)
    if rgb.shape != (3,) or not np.all(np.isfinite(rgb)):
        raise bad
    if np.any(rgb < -RGB_TOLERANCE) or np.any(rgb > 1 + RGB_TOLERANCE):
        raise bad
    return tuple(float(v) for v in np.clip(rgb, 0.0, 1.0))


# ----------------------------------------------------------------------------- loading


def _numpy_globals() -> list:
    """What a pickle of numpy arrays names: array reconstruction, dtypes, scalars (under
    numpy 1's module names too, as the benchmark's files were written with them)."""
    import codecs

    try:
        from numpy._core import multiarray
    except ImportError:  # numpy 1.x
        from numpy.core import multiarray
    dtypes = [type(np.dtype(t)) for t in (np.float64, np.float32, np.float16, np.int64,
                                          np.int32, np.uint8, np.bool_)]
    return [multiarray._reconstruct, multiarray.scalar, np.ndarray, np.dtype, *dtypes,
            (multiarray._reconstruct, "numpy.core.multiarray._reconstruct"),
            (multiarray.scalar, "numpy.core.multiarray.scalar"),
            codecs.encode]  # how protocol-2 pickles spell bytes


def _load_torch_pickle(path: Path) -> object:
    """Read a ``torch.save`` file of numpy data with PyTorch's weights-only unpickler and
    numpy's reconstruction functions allow-listed: any other global (code) is refused."""
    import torch

    try:
        with torch.serialization.safe_globals(_numpy_globals()):
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        # torch's message is a page long; its relevant line names the refused global.
        lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
        reason = next((line for line in lines if "GLOBAL" in line or "Can only build" in line),
                      lines[0] if lines else "refused")
        raise pickle.UnpicklingError(f"refused: {reason[reason.find('Unsupported'):]}"
                                     if "Unsupported" in reason else f"refused: {reason}"
                                     ) from None
    except RuntimeError as exc:  # torch's "invalid magic number", truncated zip, ...
        raise ValueError(f"not a torch.save file ({str(exc).splitlines()[0]})") from None


def load_presets(path: str | Path) -> list[ColorPreset]:
    """Presets from a ``.json`` list or a benchmark ``.pt`` file (safe loading)."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise AldaError(f"colour presets file {str(path)!r} does not exist")
    try:
        if path.suffix.lower() == ".json":
            items = json.loads(path.read_text())
        elif path.suffix.lower() in (".pt", ".pth", ".pkl"):
            items = _load_torch_pickle(path)
        else:
            raise AldaError(f"colour presets file {str(path)!r}: expected a .json or .pt file")
    except (OSError, ValueError, pickle.UnpicklingError, EOFError) as exc:
        raise AldaError(f"cannot read colour presets from {str(path)!r}: {exc}") from exc
    if not isinstance(items, (list, tuple)) or not items:
        kind = "an empty list (no presets)" if isinstance(items, (list, tuple)) else \
            f"a {type(items).__name__}"
        raise AldaError(f"colour presets file {str(path)!r} holds {kind}, not a list of "
                        f"presets (each a mapping of {', '.join(PRESET_KEYS)} to RGB triples "
                        "in [0, 1])")
    return [ColorPreset.from_mapping(item, f"colour presets file {str(path)!r}, preset {i}")
            for i, item in enumerate(items)]


def generated_presets(
    level: str, n: int = N_PRESETS, seed: int = OWN_PRESETS_SEED
) -> list[ColorPreset]:
    """The project's own presets: default + N(0, std) per channel, clipped to [0, 1];
    grid_rgb2 = grid_rgb1 + 0.1 (docs/method.md; std 0.1 easy, 0.2 hard)."""
    std = NOISE_STD[level]
    rng = np.random.default_rng([seed, 0 if level == "color_easy" else 1])
    presets = []
    for _ in range(n):
        draw = {
            key: np.clip(np.asarray(mean) + rng.normal(0.0, std, 3), 0.0, 1.0)
            for key, mean in DEFAULTS.items()
        }
        draw["grid_rgb2"] = np.clip(draw["grid_rgb1"] + 0.1, 0.0, 1.0)
        presets.append(ColorPreset(**{k: tuple(float(x) for x in v) for k, v in draw.items()}))
    return presets


def presets_for(suite: str, path: str | Path | None) -> tuple[list[ColorPreset], str]:
    """The presets a colour suite uses and a one-line description of where they came from."""
    if path is not None:
        path = Path(path).expanduser()
        if path.is_dir():  # a data folder holding color_easy.json / color_hard.pt ...
            found = [path / f"{suite}{ext}" for ext in (".json", ".pt")]
            found = [p for p in found if p.is_file()]
            if not found:
                raise AldaError(f"no {suite}.json or {suite}.pt in colour presets folder "
                                f"{str(path)!r}")
            path = found[0]
        presets = load_presets(path)
        return presets, f"{len(presets)} presets from {path}"
    presets = generated_presets(suite)
    source = (
        f"alda's own {len(presets)} {suite} presets (default + N(0, {NOISE_STD[suite]}) per "
        f"channel, seed {OWN_PRESETS_SEED}); not the benchmark's file: pass colors=PATH to "
        "use the official presets"
    )
    log.info("%s: no colour presets file given; using %s", suite, source)
    return presets, source


# ----------------------------------------------------------------------------- applying


class _TexturePainter:
    """Repaints a two-colour builtin texture (gradient/checker + marks) in place.

    At construction the same texture is compiled once with sentinel colours (rgb1 white,
    rgb2 black, marks red), which gives every texel's blend weight between rgb1 and rgb2
    and which texels are marks; any (rgb1, rgb2, mark) can then be painted exactly.
    """

    def __init__(self, physics, tex_id: int, sentinel: np.ndarray, attrs: dict[str, str]):
        model = physics.model
        self.physics = physics
        self.tex_id = tex_id
        self.adr = int(model.tex_adr[tex_id])
        self.nch = int(model.tex_nchannel[tex_id])
        self.count = int(model.tex_width[tex_id]) * int(model.tex_height[tex_id])
        texels = sentinel.reshape(self.count, -1)[:, :3].astype(np.int16)
        self.mark = np.flatnonzero((texels[:, 0] - texels[:, 1]) > 127)
        self.weight = texels[:, 1].astype(np.uint8)  # green channel: 255*w for rgb1
        self.rgb1 = rgb_attr(attrs.get("rgb1"), (0.8, 0.8, 0.8))
        self.rgb2 = rgb_attr(attrs.get("rgb2"), (0.5, 0.5, 0.5))
        self.markrgb = rgb_attr(attrs.get("markrgb"), (0.0, 0.0, 0.0))

    def texels(self, rgb1: np.ndarray, rgb2: np.ndarray, markrgb: np.ndarray) -> np.ndarray:
        w = np.arange(256, dtype=np.float64)[:, None] / 255.0
        lut = np.clip(np.rint(255.0 * (w * rgb1 + (1.0 - w) * rgb2)), 0, 255).astype(np.uint8)
        out = lut[self.weight]
        out[self.mark] = np.clip(np.rint(255.0 * markrgb), 0, 255).astype(np.uint8)
        return out

    def paint(self, rgb1=None, rgb2=None, markrgb=None) -> None:
        rgb1 = self.rgb1 if rgb1 is None else np.asarray(rgb1, np.float64)
        rgb2 = self.rgb2 if rgb2 is None else np.asarray(rgb2, np.float64)
        markrgb = self.markrgb if markrgb is None else np.asarray(markrgb, np.float64)
        data = self.physics.model.tex_data
        view = data[self.adr : self.adr + self.count * self.nch].reshape(self.count, self.nch)
        view[:, :3] = self.texels(rgb1, rgb2, markrgb)
        upload_texture(self.physics, self.tex_id)


def _sentinel_textures(model_source: Callable[[], XmlAssets], names: list[str]) -> dict:
    """Compile the model once with sentinel texture colours; return each texture's texels."""
    import mujoco

    model = model_source()
    for name in names:
        model, _ = edit_texture(model, name, rgb1="1 1 1", rgb2="0 0 0", markrgb="1 0 0")
    xml, assets = model
    assets = {k: (v.encode() if isinstance(v, str) else v) for k, v in assets.items()}
    compiled = mujoco.MjModel.from_xml_string(xml, assets)
    out = {}
    for name in names:
        tid = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_TEXTURE, name)
        if tid < 0:
            continue
        adr = int(compiled.tex_adr[tid])
        n = int(compiled.tex_width[tid] * compiled.tex_height[tid] * compiled.tex_nchannel[tid])
        out[name] = compiled.tex_data[adr : adr + n].reshape(-1, int(compiled.tex_nchannel[tid]))
    return out


class ColorPresets(Distraction):
    """Per reset: one preset on the ``self`` material, the skybox and the floor grid."""

    def __init__(self, suite: str, presets: list[ColorPreset], source: str) -> None:
        self.suite = suite
        self.presets = presets
        self.source = source
        self.current: ColorPreset | None = None
        self._sky: _TexturePainter | None = None
        self._grid: _TexturePainter | None = None
        self._self_mat = -1
        self._physics = None

    def setup(self, env: PixelDMC, model_source: Callable[[], XmlAssets]) -> None:
        physics = env.physics
        self._physics = physics
        model = physics.model
        names = [n for n in ("skybox", "grid") if model.name2id(n, "texture") >= 0]
        sentinels = _sentinel_textures(model_source, names)
        original = model_source()
        if "skybox" in sentinels:
            self._sky = _TexturePainter(
                physics, model.name2id("skybox", "texture"), sentinels["skybox"],
                texture_attrs(original, "skybox"),
            )
        if "grid" in sentinels:
            self._grid = _TexturePainter(
                physics, model.name2id("grid", "texture"), sentinels["grid"],
                texture_attrs(original, "grid"),
            )
        self._self_mat = model.name2id("self", "material")

    def reset(self, rng: np.random.Generator) -> None:
        self.apply(self.presets[int(rng.integers(len(self.presets)))])

    def apply(self, preset: ColorPreset) -> None:
        """Paint one preset (rgb2 of the skybox and both mark colours stay as in the XML)."""
        self.current = preset
        if self._self_mat >= 0:
            self._physics.model.mat_rgba[self._self_mat, :3] = preset.self_rgb
        if self._sky is not None:
            self._sky.paint(rgb1=preset.skybox_rgb)
        if self._grid is not None:
            self._grid.paint(rgb1=preset.grid_rgb1, rgb2=preset.grid_rgb2)

    def describe(self) -> str:
        return f"{self.suite}: {self.source}"
