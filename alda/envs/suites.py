"""The evaluation suites as compositions of :class:`~alda.envs.dmc.Distraction` hooks."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym

from alda.envs.colors import ColorPresets, presets_for
from alda.envs.distracting import dcs_distractions
from alda.envs.dmc import Distraction, PixelDMC, parse_task
from alda.envs.state import StateDMC, check_observation_kind
from alda.envs.videos import VideoBackground, open_videos
from alda.errors import AldaError

SUITES: tuple[str, ...] = (
    "train",
    "color_easy",
    "color_hard",
    "video_easy",
    "video_hard",
    "distracting_cs",
)
DCS_INTENSITIES: tuple[float, ...] = (0.025, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5)


def check_suite(suite: str) -> str:
    if suite not in SUITES:
        raise AldaError(f"unknown suite {suite!r}: accepted suites are {', '.join(SUITES)}")
    return suite


def check_intensity(intensity: float) -> float:
    for allowed in DCS_INTENSITIES:
        if abs(float(intensity) - allowed) < 1e-9:
            return allowed
    raise AldaError(
        f"unsupported distracting_cs intensity {intensity!r}: accepted values are "
        f"{', '.join(str(v) for v in DCS_INTENSITIES)}"
    )


def build_distractions(
    suite: str,
    domain: str,
    image_size: int,
    colors: str | Path | None,
    videos: str | Path | None,
    intensity: float,
) -> list[Distraction]:
    if suite == "train":
        return []
    if suite in ("color_easy", "color_hard"):
        presets, source = presets_for(suite, colors)
        return [ColorPresets(suite, presets, source)]
    source = open_videos(videos, suite)
    if suite in ("video_easy", "video_hard"):
        return [VideoBackground(suite, source)]
    return dcs_distractions(domain, intensity, source, image_size)


def make_env(
    task: str,
    suite: str = "train",
    seed: int = 0,
    image_size: int = 64,
    frame_stack: int = 3,
    action_repeat: int | None = None,
    colors: str | Path | None = None,
    videos: str | Path | None = None,
    intensity: float = 0.025,
    observation: str = "pixels",
) -> gym.Env:
    """One pixel environment of ``task`` under ``suite`` (see docs/environments.md), or
    with ``observation="state"`` its state-vector twin (alda/envs/state.py; train suite
    only, the frame settings unused).

    ``colors``: a presets file (.json or .pt) for color_easy/color_hard, or a folder
    holding ``color_easy.json`` / ``color_hard.pt`` etc.; ``videos``: an mp4
    folder (DMCGB layout) or a DAVIS-2017 tree for the video suites and distracting_cs;
    ``intensity``: the distracting_cs difficulty.
    """
    check_suite(suite)
    if check_observation_kind(observation) == "state":
        return StateDMC(task, seed=seed, action_repeat=action_repeat, suite_name=suite)
    domain, _ = parse_task(task)
    if suite == "distracting_cs":
        intensity = check_intensity(intensity)
    distractions = build_distractions(suite, domain, int(image_size), colors, videos, intensity)
    return PixelDMC(
        task,
        seed=seed,
        image_size=image_size,
        frame_stack=frame_stack,
        action_repeat=action_repeat,
        distractions=distractions,
        suite_name=suite,
    )
