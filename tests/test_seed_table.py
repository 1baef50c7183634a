"""scripts/seed_table.py: the results page's per-seed table, checked against hand-worked
values from two small eval.csv files."""

from __future__ import annotations

import csv
from pathlib import Path

import yaml

from alda.report.runs import Run, load_run


def write_run(run: Path, seed: int, rows: list[tuple[int, str, str, float]]) -> Run:
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(
        {"env": {"task": "cartpole-balance", "action_repeat": 8}, "train": {"seed": seed}}))
    with open(run / "eval.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "suite", "policy", "return_mean"])
        w.writerows(rows)
    return load_run(run)


def test_table_rows_and_means_hand_worked(tmp_path, load_script):
    a = write_run(tmp_path / "seeds" / "seed_1", 1, [
        (0, "train", "random", 250.0), (0, "train", "agent", 300.0),
        (0, "color_hard", "agent", 310.0), (2000, "train", "agent", 400.0),
        (4000, "train", "agent", 900.0), (4500, "train", "agent", 800.0),
        (4500, "color_hard", "agent", 700.0)])
    b = write_run(tmp_path / "seeds" / "seed_2", 2, [
        (0, "train", "random", 270.0), (0, "train", "agent", 500.0),
        (0, "color_hard", "agent", 480.0), (2000, "train", "agent", 600.0),
        (4250, "train", "agent", 900.0), (4250, "color_hard", "agent", 850.0)])
    text = load_script("seed_table").table([a, b], 2000, tmp_path).splitlines()
    # Seed 2 stopped (4,250) before the evaluation at 4,000 that seed 1 made: "-" there,
    # and no mean for that column.
    assert text[0].startswith("| seed | random policy | untrained (step 0) | 2,000 | 4,000 |")
    assert text[2] == ("| 1 | 250.0 | 300.0 | 400.0 | 900.0 | 800.0 (4,500) | "
                       "310.0 / 700.0 (700.0) | [seed_1/](seeds/seed_1) |")
    assert text[3].startswith("| 2 | 270.0 | 500.0 | 600.0 | - | 900.0 (4,250) | 480.0 / 850.0")
    # Means: random (250+270)/2, untrained 400, 2,000: 500, last (800+900)/2 with std 50.
    assert text[4] == ("| mean | 260.0 | 400.0 | 500.0 | - | **850.0** (std 50.0) | "
                       "last 775.0 | |")
