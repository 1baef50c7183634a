"""The end of a finished run, a step the command adds after the loop (`alda train`, a
sweep's grid point): its summary.json and summary.md (alda/evaluate.py's `summarize`),
curves.png (alda/report/curves.py) and, with `train.analysis_frames`, what `alda
analyze` writes for its last step (analysis/). A stopped run gets none of them: it is
not over, and its resume ends it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from alda.agents.base import Agent, FrameLatents, lacks
from alda.analysis.analyze import analyze, has_latents
from alda.config import Config
from alda.evaluate import Evaluator, eval_seed, summarize, summary_table
from alda.report.curves import plot_curves
from alda.run.logs import format_duration


def analyze_last_step(agent: Agent, env: Any, evaluator: Evaluator, cfg: Config,
                      run_dir: Path, step: int, quiet: bool) -> list[str]:
    """What `alda analyze` writes, for the agent as the run ends, into analysis/:
    on the training suite, with the evaluation suites as the shifted views."""
    if not has_latents(agent):
        if not quiet:
            print(f"analysis skipped: {lacks(agent, FrameLatents)}")
        return []
    train_suite = cfg.env.train_suite
    shifted = {s: evaluator.env(s) for s in cfg.train.eval_suites if s != train_suite}
    out = analyze(agent.eval(), env, run_dir / "analysis", frames=cfg.train.analysis_frames,
                  seed=eval_seed(cfg.train.seed), quiet=quiet, shifted=shifted, step=step)
    return out["files"]


def finish_run(cfg: Config, run_dir: Path, outcome: dict[str, Any], agent: Agent, env: Any,
               evaluator: Evaluator, quiet: bool = False) -> dict[str, Any]:
    """The summary of the run that `Trainer.run` finished with `outcome` (not stopped),
    written as summary.json and summary.md with its curves.png, after the analysis of its
    last step with `agent` in the training `env` and the `evaluator`'s suites (when
    train.analysis_frames); returns the summary."""
    if outcome["stopped"]:
        raise ValueError("a stopped run has no summary: its resume finishes it")
    run_dir, step = Path(run_dir), outcome["step"]
    summary = summarize(run_dir)
    if outcome["time_limit_reached"]:
        summary["stopped_by_time_limit"] = {
            "step": step, "time_limit_min": cfg.train.time_limit_min}
    summary["wall_clock"] = format_duration(outcome["elapsed_s"])
    lines = [summary_table(summary)]
    if cfg.train.analysis_frames:
        files = analyze_last_step(agent, env, evaluator, cfg, run_dir, step, quiet)
        summary["analysis"] = files
        lines.append(f"\nanalysis/ (alda analyze of step {step}): " + ", ".join(files))
    if cfg.note:
        lines.append(f"\n{cfg.note}")
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    text = "\n".join(lines)
    (run_dir / "summary.md").write_text(text + "\n")
    plot_curves(run_dir, title=f"{cfg.agent_name} on {cfg.env.task}")
    if not quiet:
        print(text)
        print(f"run directory: {run_dir} (curves.png, train.csv, eval.csv, checkpoints/)")
    return summary
