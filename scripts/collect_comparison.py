"""Gather the comparison sweep's finished runs into the results folder: each run's files
(train.csv, eval.csv, config.yaml, meta.json, summary.json, curves.png, and the sweep's
console log of it), `alda report` over all of them, and `alda analyze` of each run's
final checkpoint.

    MUJOCO_GL=egl .venv/bin/python scripts/collect_comparison.py \\
        runs/comparison_cartpole docs/results/comparison_cartpole --frames 1000

A run without summary.json (not finished) is listed and left out. Runs whose files are
already collected are copied again (the sweep's files are the source); an analysis
already written is kept unless --reanalyze.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

FILES = ("train.csv", "eval.csv", "pretrain.csv", "config.yaml", "meta.json",
         "summary.json", "curves.png")


def alda(*args: str) -> None:
    """Run an alda command in this interpreter's environment; stop on its failure."""
    cmd = [sys.executable, "-c", "from alda.cli import main; import sys; sys.exit(main())",
           *args]
    print("+ alda " + " ".join(args), flush=True)
    subprocess.run(cmd, check=True)


def final_checkpoint(run: Path) -> Path:
    return sorted((run / "checkpoints").glob("step_*.pt"))[-1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root", type=Path, help="the sweep's --out folder")
    p.add_argument("out", type=Path, help="results folder")
    p.add_argument("--frames", type=int, default=1000, help="frames alda analyze reads")
    p.add_argument("--no-analyze", action="store_true", help="copy and report only")
    p.add_argument("--reanalyze", action="store_true", help="analyze again where done")
    args = p.parse_args()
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
        if not args.no_analyze and (args.reanalyze or not analysis.is_dir()):
            alda("analyze", str(final_checkpoint(run)), "--out", str(analysis),
                 "--frames", str(args.frames))
    if done:
        alda("report", *map(str, (args.out / r.name for r in done)),
             "--out", str(args.out / "report"))
    print(f"{len(done)} of {len(runs)} runs collected into {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
