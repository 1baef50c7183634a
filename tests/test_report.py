"""`alda report`: IQM and bootstrap intervals against hand-worked values, grouping by task
and agent, and one clear error for each bad input."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import yaml

from alda.cli import main
from alda.errors import AldaError
from alda.report import bootstrap_ci, curve, finals_past, iqm, load_run, report


def make_run(root: Path, name: str, finals: dict[str, float], task="cartpole-balance",
             agent="alda", seed=1, steps=(0, 1000, 2000), beta=100) -> Path:
    """A run directory with config.yaml and eval.csv whose last evaluation per suite is
    `finals[suite]` (earlier ones lower, linearly)."""
    run = root / name
    run.mkdir(parents=True)
    config = {"agent_name": agent, "env": {"task": task, "action_repeat": 8},
              "train": {"seed": seed}, "agent": {"beta": beta}}
    (run / "config.yaml").write_text(yaml.safe_dump(config))
    with open(run / "eval.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "suite", "policy", "return_mean", "return_std", "episodes"])
        w.writerow([0, "train", "random", 250.0, 10.0, 10])
        for i, step in enumerate(steps):
            for suite, value in finals.items():
                w.writerow([step, suite, "agent", value * (i + 1) / len(steps), 5.0, 10])
    return run


def test_iqm_hand_worked():
    # 8 values: cut 2 from each end, mean of 3, 4, 5, 6.
    assert iqm(np.array([8, 1, 7, 2, 6, 3, 5, 4.0])) == pytest.approx(4.5)
    # 3 values: int(3 / 4) = 0 cut, the plain mean (rliable's definition for few runs).
    assert iqm(np.array([1.0, 2.0, 9.0])) == pytest.approx(4.0)
    # 5 values: 1 cut from each end.
    assert iqm(np.array([100.0, 1.0, 2.0, 3.0, -50.0])) == pytest.approx(2.0)


def test_bootstrap_quantiles_hand_worked():
    # The mean of two resampled values from {0, 1} is 0, 0.5 or 1 with probability 1/4,
    # 1/2, 1/4: the 2.5% and 97.5% quantiles are 0 and 1.
    assert bootstrap_ci(np.array([0.0, 1.0]), reps=4000, seed=0) == (0.0, 1.0)
    # A constant sample has a zero-width interval.
    assert bootstrap_ci(np.full(5, 3.0)) == (3.0, 3.0)
    # The same seed gives the same interval; it is the percentile interval of the means
    # of the resamples the seeded generator draws.
    x = np.array([1.0, 4.0, 2.0, 8.0, 5.0])
    rng = np.random.default_rng(7)
    means = x[rng.integers(0, 5, size=(500, 5))].mean(1)
    assert bootstrap_ci(x, reps=500, seed=7) == pytest.approx(np.quantile(means, [0.025, 0.975]))


def test_report_groups_seeds_and_intervals_hold_the_runs(tmp_path):
    finals = [800.0, 650.0, 900.0]
    runs = [make_run(tmp_path, f"alda_{s}", {"train": v, "color_hard": v - 200}, seed=s)
            for s, v in zip((1, 2, 3), finals)]
    runs += [make_run(tmp_path, f"sac_{s}", {"train": v}, agent="sac", seed=s)
             for s, v in zip((1, 2), (300.0, 400.0))]
    runs.append(make_run(tmp_path, "walker", {"train": 500.0}, task="walker-walk"))
    (runs[0] / "analysis").mkdir()
    (runs[0] / "analysis" / "disentanglement.csv").write_text(
        "suite,latents,mig,dci_disentanglement,dci_completeness,dci_informativeness,sap,"
        "dropped\ntrain,latent_model,0.2,0.5,0.4,0.9,0.1,\n")
    out = tmp_path / "report"
    result = report(runs, out, reps=1000)
    assert sorted(Path(p).name for p in result["figures"]) == ["cartpole-balance.png",
                                                               "walker-walk.png"]
    rows = {(r["task"], r["agent"], r["suite"]): r for r in result["final"]}
    alda = rows[("cartpole-balance", "alda", "train")]
    assert alda["runs"] == 3 and alda["finals"] == finals
    # Three runs: the IQM is their mean; the interval lies within the runs' spread and
    # holds the IQM.
    assert alda["iqm"] == pytest.approx(np.mean(finals))
    assert min(finals) <= alda["iqm_low"] < alda["iqm"] < alda["iqm_high"] <= max(finals)
    assert rows[("cartpole-balance", "sac", "train")]["runs"] == 2
    assert ("cartpole-balance", "sac", "color_hard") not in rows
    text = (out / "report.md").read_text()
    assert "## cartpole-balance" in text and "## walker-walk" in text
    assert "| alda | train | 3 | 783.3 [" in text
    assert "| alda | train | latent_model | 1 | 0.200 | 0.500 |" in text
    assert (out / "final_returns.csv").is_file() and (out / "disentanglement.csv").is_file()


def test_runs_stopped_at_different_steps_keep_their_last_evaluations(tmp_path):
    """Time-limited runs: the curve stops at the last step all runs share; the later last
    evaluations come back one by one, in environment steps (action repeat 8)."""
    a = load_run(make_run(tmp_path, "a", {"train": 900.0}, steps=(0, 1000, 1500)))
    b = load_run(make_run(tmp_path, "b", {"train": 600.0}, seed=2, steps=(0, 1000)))
    c = load_run(make_run(tmp_path, "c", {"train": 700.0}, seed=3, steps=(0, 1000, 1200)))
    steps, mean, _, _ = curve([a, b, c], "train", reps=100)
    assert steps.tolist() == [0, 8000]
    assert finals_past([a, b, c], "train", int(steps[-1])) == [(12000, 900.0), (9600, 700.0)]


def test_report_reads_a_sweep_root_and_splits_groups_by_config_keys(tmp_path, capsys):
    for beta in (1, 100):
        for seed in (1, 2):
            make_run(tmp_path / "sweep", f"b{beta}_s{seed}", {"train": 100.0 * seed + beta},
                     seed=seed, beta=beta)
    assert main(["report", str(tmp_path / "sweep"), "--out", str(tmp_path / "r"),
                 "--by", "agent.beta", "--reps", "200"]) == 0
    out = capsys.readouterr().out
    assert "| alda beta=1 | train | 2 |" in out and "| alda beta=100 | train | 2 |" in out


def test_bad_input_is_one_clear_error_each(tmp_path, capsys):
    empty = tmp_path / "not_a_run"
    empty.mkdir()
    with pytest.raises(AldaError, match="not_a_run is not a run directory: it has no eval.csv"):
        report([empty], tmp_path / "r")
    assert main(["report", str(empty)]) == 2
    assert "no eval.csv" in capsys.readouterr().err
    a = make_run(tmp_path, "a", {"train": 1.0})
    with pytest.raises(AldaError, match="--by agent.nope: not a key"):
        report([a], tmp_path / "r", by=["agent.nope"])
    # One figure of runs of two tasks: refused, naming both.
    b = make_run(tmp_path, "b", {"train": 1.0}, task="walker-walk")
    assert main(["compare", str(a), str(b), "--out", str(tmp_path / "c.png")]) == 2
    err = capsys.readouterr().err
    assert "cartpole-balance, walker-walk" in err and "one figure per task" in err
