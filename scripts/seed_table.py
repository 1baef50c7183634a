"""The per-seed tables of docs/results/earlier_experiments.md, from the runs' own eval.csv
files, so the page is never typed by hand:

    .venv/bin/python scripts/seed_table.py docs/results/cartpole_balance_seeds/seed_{1,2,3}

A row per run: the random policy, the untrained agent (step 0), `train` at every scheduled
evaluation, the last `train` evaluation with its step, and each shifted suite at step 0,
its last evaluation and its best trained one; then the mean (and std) over the runs of
every column all runs have ("-" where one lacks it).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from alda.errors import AldaError
from alda.report.runs import Run, load_run, random_return


def cell(value: float) -> str:
    return "-" if np.isnan(value) else f"{value:.1f}"


def table(runs: list[Run], every: int, links_from: Path) -> str:
    shifted = [s for s in runs[0].evals if s != "train"]
    # Every scheduled step some run evaluated; a run that stopped before one shows "-".
    grid = sorted({s for r in runs for s in r.evals["train"] if s > 0 and s % every == 0})
    head = (["seed", "random policy", "untrained (step 0)"] + [f"{s:,}" for s in grid]
            + ["last `train` (step)"]
            + [f"`{s}` step 0 / last (best trained)" for s in shifted] + ["files"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    columns: list[list[float]] = [[] for _ in range(2 + len(grid) + 1 + len(shifted))]
    for run in runs:
        evals, train = run.evals, run.evals["train"]
        last = max(train)
        random = random_return(run, "train")
        values = ([float("nan") if random is None else random, train[0]]
                  + [train.get(s, float("nan")) for s in grid] + [train[last]])
        cells = [cell(v) for v in values[:-1]] + [f"{train[last]:.1f} ({last:,})"]
        for suite in shifted:
            points = evals[suite]
            trained = [v for s, v in points.items() if s > 0]
            cells.append(f"{points[0]:.1f} / {points[max(points)]:.1f} ({max(trained):.1f})")
            values.append(points[max(points)])
        for column, v in zip(columns, values):
            column.append(v)
        link = Path(os.path.relpath(run.path.resolve(), links_from.resolve())).as_posix()
        lines.append(f"| {run.seed} | " + " | ".join(cells)
                     + f" | [{run.path.name}/]({link}) |")
    means = [np.mean(c) for c in columns]  # nan where a run lacks the column
    cells = [cell(m) for m in means[:2 + len(grid)]]
    cells.append(f"**{means[2 + len(grid)]:.1f}** (std {np.std(columns[2 + len(grid)]):.1f})")
    cells += [f"last {m:.1f}" for m in means[3 + len(grid):]]
    lines.append("| mean | " + " | ".join(cells) + " | |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories")
    parser.add_argument("--every", type=int, default=2000,
                        help="the `train` evaluation interval (agent steps)")
    parser.add_argument("--links-from", type=Path, default=Path("docs/results"),
                        help="the page's folder, for the links to the runs")
    args = parser.parse_args()
    try:
        runs = [load_run(r) for r in args.runs]  # the report's reader of eval.csv
    except AldaError as exc:
        sys.exit(f"seed_table: {exc}")
    print(table(runs, args.every, args.links_from))


if __name__ == "__main__":
    main()
