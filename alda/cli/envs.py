"""``alda envs show`` and ``alda envs bench``."""

from __future__ import annotations

import argparse
import json
import logging

from alda.envs.suites import SUITES, check_suite
from alda.errors import AldaError


def _suite_list(text: str) -> list[str]:
    suites = [s.strip() for s in text.split(",") if s.strip()]
    if not suites:
        raise AldaError("--suites is empty: give a comma-separated list of suites")
    return [check_suite(s) for s in suites]


def _show(args: argparse.Namespace) -> int:
    from alda.envs.show import save_grid, suite_frames

    images = suite_frames(
        args.task, _suite_list(args.suites), seed=args.seed, frames=args.frames,
        size=args.size, every=args.every, colors=args.colors, videos=args.videos,
        intensity=args.intensity,
    )
    out = save_grid(images, args.out, title=args.task)
    print(f"wrote {out} ({len(images)} suites x {args.frames} frames)")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from alda.perf.env_bench import bench, format_table

    report = bench(
        task=args.task, suites=_suite_list(args.suites), steps=args.steps, rounds=args.rounds,
        image_size=args.size, seed=args.seed, colors=args.colors, videos=args.videos,
        intensity=args.intensity,
    )
    print(json.dumps(report, indent=2) if args.json else format_table(report))
    return 0


def add_envs_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``envs`` (with ``show`` and ``bench``) to the top-level ``alda`` parser."""
    envs = subparsers.add_parser("envs", help="pixel environments and evaluation suites")
    sub = envs.add_subparsers(dest="envs_command", required=True)

    def data_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("--colors", default=None,
                       help="colour presets file (.json or .pt) for color_easy/color_hard")
        p.add_argument("--videos", default=None,
                       help="mp4 folder (DMCGB layout) or DAVIS-2017 tree for the video "
                            "suites and distracting_cs (default: built-in procedural videos)")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--intensity", type=float, default=0.025,
                       help="distracting_cs intensity (0.025 0.05 0.1 0.15 0.2 0.3 0.4 0.5)")
        p.add_argument("--quiet", action="store_true", help="hide data-source log lines")

    show = sub.add_parser("show", help="save a picture of frames from each suite")
    show.add_argument("task", help="domain-task, e.g. walker-walk")
    show.add_argument("--suites", default="train,color_hard,distracting_cs",
                      help=f"comma-separated, from {','.join(SUITES)}")
    show.add_argument("--out", default="suites.png", help="output PNG")
    show.add_argument("--frames", type=int, default=4, help="frames per suite")
    show.add_argument("--every", type=int, default=15, help="agent steps between frames")
    show.add_argument("--size", type=int, default=128, help="frame size in pixels")
    data_args(show)
    show.set_defaults(func=_logged(_show))

    bench = sub.add_parser("bench", help="agent steps per second per suite, beside train")
    bench.add_argument("--task", default="walker-walk")
    bench.add_argument("--suites", default=",".join(SUITES))
    bench.add_argument("--steps", type=int, default=500, help="agent steps per suite")
    bench.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds")
    bench.add_argument("--size", type=int, default=64)
    bench.add_argument("--json", action="store_true", help="print JSON instead of a table")
    data_args(bench)
    bench.set_defaults(func=_logged(_bench))
    return envs


def _logged(func):
    """Show the data-source log lines (which presets, which videos) unless --quiet."""

    def run(args: argparse.Namespace) -> int:
        logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(message)s")
        logging.getLogger("alda.envs").setLevel(logging.ERROR if args.quiet else logging.INFO)
        return func(args)

    return run
