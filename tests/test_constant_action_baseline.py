"""scripts/constant_action_baseline.py: constant actions on a run's evaluation episodes, its
zero-force return checked against dm_control stepped by hand from the same initial state,
and the random policy checked against the run's eval.csv."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import yaml

from alda.evaluate import (
    ConstantPolicy,
    RandomPolicy,
    ScriptedPolicy,
    eval_seed,
    make_suite_env,
)
from alda.run.directory import config_from_run


def write_run(run: Path, random_return: float | None) -> Path:
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump({
        "env": {"task": "cartpole-balance", "action_repeat": 8, "frame_stack": 3,
                "image_size": 16},
        "train": {"seed": 2, "eval_episodes": 1}}))
    with open(run / "eval.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "suite", "policy", "return_mean"])
        if random_return is not None:
            w.writerow([0, "train", "random", f"{random_return:.6g}"])
        w.writerow([0, "train", "agent", "300"])
    return run


def zero_force_return_by_hand(run: Path) -> float:
    """Episode 0 of the run's evaluation with no force, stepped in dm_control itself: the
    harness environment only supplies the initial state its reset seed gives."""
    from dm_control import suite

    cfg = config_from_run(run)
    env = make_suite_env(cfg.env, "train", eval_seed(cfg.train.seed))
    env.reset(seed=eval_seed(cfg.train.seed))
    state = env.physics.get_state().copy()
    env.close()
    dm_env = suite.load("cartpole", "balance")
    dm_env.reset()
    with dm_env.physics.reset_context():
        dm_env.physics.set_state(state)
    total, time_step = 0.0, None
    while time_step is None or not time_step.last():
        time_step = dm_env.step(np.zeros(1))
        total += time_step.reward
    return total


def test_zero_force_matches_dm_control_and_a_wrong_random_row_is_reported(
        tmp_path, capsys, load_script):
    script = load_script("constant_action_baseline")
    run = write_run(tmp_path / "cartpole-balance__sac__seed2", random_return=1.0)
    out = tmp_path / "baseline.csv"
    assert script.main([str(run), "--actions", "0", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "does not repeat" in err and "cartpole-balance__sac__seed2" in err
    assert "eval.csv 1" in err

    rows = list(csv.DictReader(open(out, newline="")))
    assert [(r["policy"], r["action"]) for r in rows] == [("random", ""), ("constant", "0")]
    zero = float(rows[1]["return_mean"])
    assert zero == pytest.approx(zero_force_return_by_hand(run), abs=1e-3)
    # doing nothing collects most of balance's reward, far above the random policy
    assert zero > 2 * float(rows[0]["return_mean"])

    # with the run's own random return in eval.csv the check passes
    again = write_run(tmp_path / "again", random_return=float(rows[0]["return_mean"]))
    assert script.main([str(again), "--actions", "0", "--out", str(out)]) == 0


def test_bad_input_is_one_clear_error(tmp_path, capsys, load_script):
    script = load_script("constant_action_baseline")
    run = write_run(tmp_path / "no_random_row", random_return=None)
    assert script.main([str(run), "--out", str(tmp_path / "x.csv")]) == 2
    assert "no random-policy row at step 0" in capsys.readouterr().err
    assert script.main([str(tmp_path / "missing"), "--out", str(tmp_path / "x.csv")]) == 2
    assert "cannot read" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script.main([str(run), "--actions", "0,2", "--out", str(tmp_path / "x.csv")])
    assert "every action must be in [-1, 1]" in capsys.readouterr().err


def test_reference_policies_act_as_run_episodes_needs():
    """Constant: its action as float32, a copy each step (a caller that edits one step's
    action does not change the next); random: uniform in [-1, 1], repeated by its seed;
    both stay out of training mode, and the base has no action of its own."""
    still = ConstantPolicy(np.array([0.0]))
    first = still.act(np.zeros((9, 64, 64)), sample=True)
    assert first.dtype == np.float32 and first.tolist() == [0.0]
    first[0] = 1.0
    assert still.act(np.zeros((9, 64, 64)), sample=False).tolist() == [0.0]
    a, b = RandomPolicy((2,), seed=5), RandomPolicy((2,), seed=5)
    draws = np.stack([a.act(None, sample=False) for _ in range(200)])
    assert np.array_equal(draws, np.stack([b.act(None, sample=False) for _ in range(200)]))
    assert draws.dtype == np.float32 and draws.min() >= -1 and draws.max() <= 1
    assert draws.min() < -0.9 and draws.max() > 0.9  # spread over the range, not a constant
    for policy in (still, a):
        assert policy.train(True) is policy and policy.training is False
        policy.reset()
    with pytest.raises(NotImplementedError):
        ScriptedPolicy().act(None, sample=False)
