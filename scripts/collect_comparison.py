"""Gather the comparison sweep's finished runs into the results folder: each run's files
(train.csv, eval.csv, config.yaml, meta.json, summary.json, curves.png, and the sweep's
console log of it), `alda analyze` of each run's final checkpoint, its final checkpoint on
the benchmark's own data where given (--colors, --videos: official_eval.csv), and
`alda report` over every run the results folder holds, collected now or before (with
`--versus alda` once an ALDA run is among them, and the zero-force level of
constant_action_baseline.csv drawn in its figure where the folder holds that file, with
any other constant action --constants names, and the baselines' published numbers of
published.csv beside their runs where the folder holds one). A state-based control kept
in the folder is copied by hand and left out of the report: it checks the harness, it is
no agent of the comparison.

    MUJOCO_GL=egl .venv/bin/python scripts/collect_comparison.py \\
        runs/comparison_cartpole docs/results/comparison_cartpole --frames 1000 \\
        --colors /data/dmcgb --videos /data/dmcgb/video_hard

A run without summary.json (not finished) is listed and left out. Runs whose files are
already collected are copied again (the sweep's files are the source); an analysis or
official evaluation already written is kept unless --reanalyze. A sweep split between
sessions or machines (`alda sweep --only`) is collected part by part into one folder.

Why the official evaluation is separate: the sweep's in-run evaluations use the project's
own colour presets and procedural videos (no dataset needed, so anyone can rerun it);
the DMC-GB presets (color_easy.json, color_hard.json) and video_hard's mp4 files are the
benchmark's, and the paper's numbers are on those.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import yaml

FILES = ("train.csv", "eval.csv", "pretrain.csv", "config.yaml", "meta.json",
         "summary.json", "summary.md", "curves.png")


def alda(*args: str) -> None:
    """Run an alda command in this interpreter's environment; stop on its failure."""
    cmd = [sys.executable, "-c", "from alda.cli import main; import sys; sys.exit(main())",
           *args]
    print("+ alda " + " ".join(args), flush=True)
    subprocess.run(cmd, check=True)


def run_agent_class(run: Path) -> type:
    """The agent class of a run directory's config.yaml."""
    from alda.agents import agent_class

    return agent_class(yaml.safe_load((run / "config.yaml").read_text())["agent_name"])


def no_latent(run: Path) -> str | None:
    """Why `alda analyze` cannot read the run's agent (it has no per-frame latent, as
    RePo), or None."""
    from alda.agents.base import FrameLatents, lacks

    return lacks(run_agent_class(run), FrameLatents)


def final_checkpoint(run: Path) -> Path:
    return sorted((run / "checkpoints").glob("step_*.pt"))[-1]


OFFICIAL = (("color_hard", "colors"), ("color_easy", "colors"), ("video_hard", "videos"))
COLUMNS = ("step", "suite", "data", "return_mean", "return_std", "episodes", "returns")


def data_label(path: Path, suite: str) -> str:
    """Which data a row used, without this machine's paths: the presets file's name, or
    the video folder's name and how many mp4 files it holds."""
    if suite.startswith("color"):
        if path.is_dir():
            return next(p.name for ext in (".json", ".pt")
                        if (p := path / f"{suite}{ext}").is_file())
        return path.name
    return f"{path.name}/ ({len(list(path.glob('*.mp4')))} mp4)"


def official_eval(run: Path, dest: Path, colors: Path | None, videos: Path | None) -> None:
    """The final checkpoint on the suites the given data makes official, with the run's
    own evaluation protocol (its seed's episodes, its episode count, the mean action), into
    dest/official_eval.csv."""
    import numpy as np

    from alda.agents import load_agent
    from alda.evaluate import evaluate_suite

    data = {"colors": colors, "videos": videos}
    loaded = load_agent(final_checkpoint(run), "cpu")
    cfg = loaded.config
    rows = []
    for suite, kind in OFFICIAL:
        if data[kind] is None:
            continue
        setattr(cfg.env, kind, str(data[kind]))
        returns = evaluate_suite(loaded.agent, cfg.env, suite, cfg.train.seed,
                                 cfg.train.eval_episodes or 10)
        rows.append({"step": loaded.step, "suite": suite, "data": data_label(data[kind], suite),
                     "return_mean": round(float(np.mean(returns)), 3),
                     "return_std": round(float(np.std(returns)), 3),
                     "episodes": len(returns),
                     "returns": " ".join(f"{r:.1f}" for r in returns)})
        print(f"{run.name} / {suite} on {rows[-1]['data']}: {rows[-1]['return_mean']:.1f}",
              flush=True)
    with open(dest / "official_eval.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def constant_references(out: Path, actions: tuple[float, ...] = (0.0,)) -> list[str]:
    """`alda report --reference` for each of the constant actions given that
    scripts/constant_action_baseline.py wrote to OUT/constant_action_baseline.csv (the mean
    over its seeds; action 0 is "no force"), or nothing for one the folder has no row of."""
    path = out / "constant_action_baseline.csv"
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["policy"] == "constant"]
    references = []
    for action in actions:
        level = [float(r["return_mean"]) for r in rows if float(r["action"]) == action]
        if level:
            name = "no force" if action == 0 else f"constant action {action:g}"
            references += ["--reference", f"{name} (mean of {len(level)} seeds)="
                           f"{sum(level) / len(level):.1f}"]
    return references


def zero_force_reference(out: Path) -> list[str]:
    """The no-force level alone (the cartpole comparison's only constant reference)."""
    return constant_references(out, (0.0,))


def reads_frames(run: Path) -> bool:
    """Whether the run's agent reads pixels: a state-based control (SAC or RePo on the
    task's state vector) kept in a results folder is a check of the harness, not an agent
    of the comparison, so the report leaves it out."""
    return run_agent_class(run).observation != "state"


def collected_runs(out: Path) -> list[Path]:
    """The finished runs of the comparison a results folder holds, the ones its report
    reads: every run directory with summary.json whose agent reads pixels."""
    return sorted(r for r in out.glob("*") if (r / "summary.json").is_file() and reads_frames(r))


def report_arguments(out: Path, constants: tuple[float, ...], dest: Path) -> list[str]:
    """The `alda report` command line of a results folder's report, written to `dest`:
    its collected runs, ALDA against each baseline once an ALDA run is in (as the study
    reads it), the constant actions' levels and the folder's published numbers where it
    has them. The results pages' tests regenerate the committed reports with it."""
    from alda.report.runs import load_run

    collected = collected_runs(out)
    versus = (["--versus", "alda"] if any(load_run(r).agent == "alda" for r in collected)
              else [])
    published = (["--published", str(out / "published.csv")]
                 if (out / "published.csv").is_file() else [])
    return ["report", *map(str, collected), "--out", str(dest), *versus,
            *constant_references(out, constants), *published]


def official_table(out: Path) -> None:
    """out/official_eval.md: per agent and suite, every collected run's official return
    at its final step, their centre and interval as alda report computes them, and n; once
    ALDA is among them, ALDA's minus each other agent's, as `alda report --versus alda`."""
    from alda.report.runs import agent_label
    from alda.report.statistics import (
        HOLM_LEVEL,
        difference,
        difference_p,
        holm,
        interval,
        separation,
    )

    values: dict[tuple[str, str], list[tuple[int, float]]] = defaultdict(list)
    for path in sorted(out.glob("*/official_eval.csv")):
        config = yaml.safe_load((path.parent / "config.yaml").read_text())
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                values[(agent_label(config), row["suite"])].append(
                    (int(config["train"]["seed"]), float(row["return_mean"])))
    if not values:
        return
    lines = ["# Final checkpoints on the benchmark's own data", "",
             "Each run's final checkpoint, evaluated by scripts/collect_comparison.py with "
             "the DMC-GB colour presets (color_easy, color_hard) and video_hard's mp4 "
             "files, 10 episodes with the mean action and the run's own evaluation seeds. "
             "Centre and interval as in report.md (mean and 95% t-interval for 2-4 runs).",
             "", "| agent | suite | n | centre [95% interval] | per seed |",
             "|---|---|---|---|---|"]
    for (agent, suite), seeds in sorted(values.items()):
        seeds.sort()
        centre, lo, hi, label = interval([v for _, v in seeds])
        shown = f"{centre:.1f}" + (f" [{lo:.1f}, {hi:.1f}]" if len(seeds) > 1 else "")
        per_seed = ", ".join(f"s{s} {v:.1f}" for s, v in seeds)
        lines.append(f"| {agent} | {suite} | {len(seeds)} | {shown} | {per_seed} |")
    versus = [(agent, suite) for agent, suite in sorted(values)
              if agent != "alda" and ("alda", suite) in values]
    if versus:
        compared = []
        for agent, suite in versus:
            a = [v for _, v in values[("alda", suite)]]
            b = [v for _, v in values[(agent, suite)]]
            compared.append((agent, suite, *difference(a, b), difference_p(a, b)[0]))
        adjusted = holm([c[-1] for c in compared])
        family = sum(math.isfinite(p) for p in adjusted)
        lines += ["", "ALDA against each agent on this data: ALDA's return minus the agent's, "
                  "with the 95% interval of the difference as report.md's (Welch "
                  "t-interval of the means below 5 runs a group), the p-value of the same "
                  f"test and its Holm adjustment over these {family} comparisons (a family "
                  "of its own, apart from report.md's): \"after Holm\" separates at "
                  f"{HOLM_LEVEL:g} family-wise.", "",
                  "| suite | agent | difference [95% interval] | interval | separated | p | "
                  "Holm p | after Holm |", "|---|---|---|---|---|---|---|---|"]
        for (agent, suite, centre, lo, hi, label, p), p_holm in zip(compared, adjusted):
            shown = f"{centre:+.1f}" + (f" [{lo:+.1f}, {hi:+.1f}]" if math.isfinite(lo) else "")
            held = ("no test" if not math.isfinite(p_holm) else "not separated"
                    if p_holm >= HOLM_LEVEL else "above" if centre > 0 else "below")
            cells = [f"{x:.4g}" if math.isfinite(x) else "n/a" for x in (p, p_holm)]
            lines.append(f"| {suite} | {agent} | {shown} | {label} | "
                         f"{separation(lo, hi)} | {cells[0]} | {cells[1]} | {held} |")
    (out / "official_eval.md").write_text("\n".join(lines) + "\n")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root", type=Path, help="the sweep's --out folder")
    p.add_argument("out", type=Path, help="results folder")
    p.add_argument("--frames", type=int, default=1000, help="frames alda analyze reads")
    p.add_argument("--no-analyze", action="store_true", help="copy and report only")
    p.add_argument("--reanalyze", action="store_true", help="analyze and evaluate on the "
                   "official data again where done")
    p.add_argument("--colors", type=Path, help="DMC-GB colour presets folder (or file)")
    p.add_argument("--videos", type=Path, help="video_hard's mp4 folder")
    p.add_argument("--constants", type=float, nargs="+", default=[0.0],
                   help="constant actions of constant_action_baseline.csv drawn as "
                   "reference levels (default: 0, no force)")
    args = p.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    runs = sorted(r for r in args.root.iterdir() if (r / "config.yaml").is_file())
    done = [r for r in runs if (r / "summary.json").is_file()]
    for r in sorted(set(runs) - set(done)):
        print(f"not finished, left out: {r.name}")
    for run in done:
        dest = args.out / run.name
        dest.mkdir(parents=True, exist_ok=True)
        for name in FILES:
            if (run / name).is_file():
                shutil.copy2(run / name, dest / name)
        log = args.root / ".logs" / f"{run.name}.log"
        if log.is_file():
            shutil.copy2(log, dest / "console.log")
        analysis = dest / "analysis"
        why = no_latent(run)
        if why and not args.no_analyze:  # say so where the analysis would be
            analysis.mkdir(exist_ok=True)
            (analysis / "README.md").write_text(
                f"No `alda analyze` for this run: {why}, so there is nothing to score "
                "against the simulator's state (the report's disentanglement table leaves "
                "it out).\n")
            print(f"alda analyze skipped: {why}")
        elif not args.no_analyze and (args.reanalyze or not analysis.is_dir()):
            alda("analyze", str(final_checkpoint(run)), "--out", str(analysis),
                 "--frames", str(args.frames))
        official = dest / "official_eval.csv"
        if (args.colors or args.videos) and (args.reanalyze or not official.is_file()):
            official_eval(run, dest, args.colors, args.videos)
    collected = collected_runs(args.out)
    if collected:
        alda(*report_arguments(args.out, tuple(args.constants), args.out / "report"))
    official_table(args.out)
    print(f"{len(done)} of {len(runs)} runs collected into {args.out} ({len(collected)} "
          "there in all)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
