"""The `alda` command.

  alda train [--config NAME|FILE] [--out DIR] [--force] [key=value ...]
  alda train --resume DIR
  alda eval CHECKPOINT [--suite SUITE] [--episodes N]
  alda compare RUN_DIR RUN_DIR [--labels a,b] [--level 800] [--out compare.png]
  alda bench [--json]
  alda envs show TASK --suites train,color_hard --out grid.png
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from alda.errors import AldaError


def _train(args: argparse.Namespace) -> int:
    from alda.config import Config, EnvConfig, TrainConfig, make_config
    from alda.train import Trainer, config_from_run

    if args.help_config:
        for section, cls in (("env", EnvConfig), ("train", TrainConfig)):
            for f in dataclasses.fields(cls):
                default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
                print(f"{section}.{f.name} = {default!r}")
        from alda.agents import agent_class

        for f in dataclasses.fields(agent_class(Config.agent_name).config_class):
            print(f"agent.{f.name} = {f.default!r}")
        return 0
    if args.resume:
        if args.config:
            raise AldaError("--resume takes the run's own config; drop --config")
        run_dir = Path(args.resume)
        if not run_dir.is_dir():
            raise AldaError(f"cannot resume: run directory {run_dir} does not exist")
        cfg = config_from_run(run_dir, args.overrides)
        trainer = Trainer(cfg, run_dir, resume=True)
    else:
        cfg = make_config(args.config or "cpu", args.overrides)
        out = Path(args.out) if args.out else Path("runs") / (
            f"{cfg.env.task}-{cfg.agent_name}-seed{cfg.train.seed}-"
            f"{time.strftime('%Y%m%d-%H%M%S')}")
        print(f"alda: training {cfg.agent_name} on {cfg.env.task} for {cfg.train.steps} steps "
              f"-> {out}", flush=True)
        trainer = Trainer(cfg, out, force=args.force)
    summary = trainer.run()
    return 3 if summary.get("stopped") else 0


def _eval(args: argparse.Namespace) -> int:
    import torch

    from alda.evaluate import make_suite_env, run_episodes

    agent, cfg, state = _load_agent(args)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    agent.to(device)
    env = make_suite_env(cfg.env, args.suite, args.seed)
    returns = run_episodes(agent, env, args.episodes, args.seed, video_path=args.video)
    import numpy as np

    print(f"{cfg.env.task} / {args.suite}: return {np.mean(returns):.1f} +- {np.std(returns):.1f}"
          f" over {len(returns)} episodes (checkpoint step {state['step']})")
    print("returns: " + ", ".join(f"{r:.1f}" for r in returns))
    return 0


def _load_agent(args: argparse.Namespace):
    """The agent, config and raw state of `args.checkpoint`, with the dataset paths given
    on the command line (`--colors`, `--videos`) replacing the run's."""
    from alda.agents import agent_class
    from alda.checkpoint import load_checkpoint
    from alda.config import Config, build_dataclass

    state = load_checkpoint(args.checkpoint)
    cfg = build_dataclass(Config, state["config"])
    cls = agent_class(state["agent_name"])
    agent = cls(tuple(state["obs_shape"]), state["action_dim"],
                build_dataclass(cls.config_class, cfg.agent, prefix="agent"))
    try:
        agent.load_train_state(state["agent"])
    except (KeyError, RuntimeError) as exc:
        raise AldaError(f"{args.checkpoint} does not fit a {state['agent_name']} agent: "
                        f"{str(exc).splitlines()[0][:200]}") from None
    if args.colors:
        cfg.env.colors = args.colors
    if args.videos:
        cfg.env.videos = args.videos
    return agent, cfg, state


def _analyze(args: argparse.Namespace) -> int:
    import json

    from alda.analysis import analyze
    from alda.evaluate import make_suite_env

    agent, cfg, _ = _load_agent(args)
    env = make_suite_env(cfg.env, args.suite, args.seed)
    summary = analyze(agent.eval(), env, args.out, frames=args.frames, seed=args.seed)
    for key, value in summary.items():
        print(f"{key}: {json.dumps(value)}")
    print(f"wrote reconstructions.png, traversals.png, codebook_usage.png/.csv, "
          f"state_correlation.png/.csv, state_probe.csv, q_values.png/.csv to {args.out}")
    return 0


def _compare(args: argparse.Namespace) -> int:
    from alda.plots import eval_points, plot_comparison, seconds_to_step, step_clock, time_to_level

    labels = args.labels.split(",") if args.labels else [Path(r).name for r in args.runs]
    if len(labels) != len(args.runs):
        raise AldaError(f"--labels has {len(labels)} names for {len(args.runs)} runs")
    runs = {}
    for label, run in zip(labels, args.runs):
        if not (Path(run) / "eval.csv").is_file():
            raise AldaError(f"{run} is not a run directory (no eval.csv)")
        runs[label] = run
    # The pace column compares wall-clock at a step every run reached: the last one the
    # shortest run logged.
    clocks = {label: step_clock(run) for label, run in runs.items()}
    common = min((clock[-1][0] for clock in clocks.values() if clock), default=0)
    print(f"| run | evaluations on {args.suite} | best return | first >= {args.level:g} "
          f"| min to step {common} |")
    print("|---|---|---|---|---|")
    for label, run in runs.items():
        pts = eval_points(run, args.suite)
        hit = time_to_level(pts, args.level)
        best = max((p[2] for p in pts), default=float("nan"))
        reached = f"step {hit[0]}, {hit[1] / 60:.1f} min" if hit else "not reached"
        secs = seconds_to_step(clocks[label], common)
        pace = f"{secs / 60:.1f}" if secs is not None else "n/a"
        print(f"| {label} | {len(pts)} | {best:.1f} | {reached} | {pace} |")
    out = plot_comparison(runs, args.out, args.suite)
    print(f"wrote {out}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from alda.bench import main as bench_main

    return bench_main(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="alda", description="ALDA: train, evaluate, "
                                     "benchmark, and look at the environments.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train an agent (no arguments: a small CPU experiment)")
    p.add_argument("overrides", nargs="*", help="key=value config overrides, e.g. "
                   "train.steps=1000 or batch_size=64")
    p.add_argument("--config", help="built-in preset (walker_walk, cartpole_balance, "
                   "finger_spin, ball_in_cup_catch, cpu, ...) or a YAML file; default: cpu")
    p.add_argument("--out", help="run directory (default: runs/<task>-<agent>-seed<N>-<time>)")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last checkpoint")
    p.add_argument("--force", action="store_true",
                   help="move an existing --out directory aside instead of refusing")
    p.add_argument("--help-config", action="store_true", help="list every config key")
    p.set_defaults(func=_train)

    p = sub.add_parser("eval", help="evaluate a checkpoint on a suite")
    p.add_argument("checkpoint")
    p.add_argument("--suite", default="train")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument("--colors", help="colour presets file for color_easy/color_hard")
    p.add_argument("--videos", help="mp4 folder or DAVIS tree for the video suites")
    p.add_argument("--video", help="save the first episode as this mp4")
    p.set_defaults(func=_eval)

    p = sub.add_parser("analyze", help="reconstructions, codebook usage, traversals, "
                       "latent-state correlation, state probe and critic values of a "
                       "checkpoint")
    p.add_argument("checkpoint")
    p.add_argument("--suite", default="train")
    p.add_argument("--frames", type=int, default=500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--colors")
    p.add_argument("--videos")
    p.add_argument("--out", default="analysis")
    p.set_defaults(func=_analyze)

    p = sub.add_parser("compare", help="evaluation curves of several runs against steps and "
                       "wall-clock, and when each first reaches a return")
    p.add_argument("runs", nargs="+", metavar="RUN_DIR")
    p.add_argument("--labels", help="comma-separated names, one per run (default: dir names)")
    p.add_argument("--suite", default="train")
    p.add_argument("--level", type=float, default=800.0, help="return to time (default 800)")
    p.add_argument("--out", default="compare.png")
    p.set_defaults(func=_compare)

    p = sub.add_parser("bench", help="update and environment speed benchmark")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--action-dim", type=int, default=6)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--compile", default="off", choices=["off", "default", "reduce-overhead"],
                   help="also time torch.compile'd variants (reduce-overhead: CUDA graphs)")
    p.add_argument("--tune-layers", action="store_true",
                   help="first time each conv layer in NCHW and channels-last (fp32, bf16), "
                   "print the agent.channels_last_layers value that suits this machine, "
                   "and time the update with it too")
    p.set_defaults(func=_bench)

    from alda.envs.cli import add_envs_parser

    add_envs_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from alda.runtime import tune_allocator

    try:
        tune_allocator()  # keeps freed activations in the process (see alda/runtime.py)
        return int(args.func(args) or 0)
    except AldaError as exc:
        print(f"alda: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("alda: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
