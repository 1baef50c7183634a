"""Reference policies for reading the comparison's returns: constant actions on cartpole-balance.

Every learning curve here is read against the random policy (uniform actions, about 275 on
cartpole-balance). A policy that applies no force at all scores far higher on this task:
balance's reward is the product of an upright term and centred, small-control and
small-velocity terms that never fall below 0.5, 0.8 and 0.5; with no force the control
term stays at its maximum while the pole falls slowly from near upright, so doing nothing
keeps much of the reward. That level is the one to read an untrained agent against (its
mean action is near zero) and any return below it.

For each run directory given, this plays constant actions on that run's evaluation
episodes (the same environment settings, environment seed and episode reset seeds as the
run's evaluations; alda/evaluate.py), and the random policy as the run played it, whose
returns must repeat the run's eval.csv to its printed digits (checked). A policy that does
not look at the pixels scores the same on every suite, so `train` stands for all of them.

    MUJOCO_GL=egl .venv/bin/python scripts/constant_action_baseline.py \
        docs/results/comparison_cartpole/cartpole-balance__sac__seed{1,2,3} \
        --out docs/results/comparison_cartpole/constant_action_baseline.csv
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from alda.errors import AldaError
from alda.evaluate import ConstantPolicy, Evaluator, eval_seed, run_episodes
from alda.report.runs import load_run, random_return
from alda.run.directory import config_from_run


def logged_random_return(run_dir: Path) -> float:
    """The random policy's return in the run's eval.csv (logged once, at step 0), read as
    `alda report` reads it."""
    logged = random_return(load_run(run_dir), "train")
    if logged is None:
        raise AldaError(f"{run_dir / 'eval.csv'} has no random-policy row at step 0 to "
                        "check against")
    return logged


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories (their "
                        "config.yaml and eval.csv)")
    parser.add_argument("--actions", default="0,0.05,0.1",
                        help="comma-separated constant actions (every action dimension)")
    parser.add_argument("--out", type=Path, required=True, help="CSV to write")
    args = parser.parse_args(argv)
    try:
        actions = [float(a) for a in args.actions.split(",")]
    except ValueError:
        parser.error(f"--actions {args.actions!r}: give comma-separated numbers in [-1, 1]")
    if any(abs(a) > 1 for a in actions):
        parser.error(f"--actions {args.actions!r}: every action must be in [-1, 1]")
    try:
        return collect(args.runs, actions, args.out)
    except AldaError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def collect(runs: list[Path], actions: list[float], out: Path) -> int:
    """Play the policies on each run's evaluation episodes, write `out`; 1 if the random
    policy does not repeat a run's eval.csv."""
    rows, mismatched = [], []
    for run_dir in runs:
        cfg = config_from_run(run_dir)
        logged = logged_random_return(run_dir)
        seed, episodes = cfg.train.seed, cfg.train.eval_episodes
        evaluator = Evaluator(cfg.env, ["train"], seed)  # the run's evaluation episodes
        env = evaluator.env("train")
        policies = [("random", "", None)]
        policies += [("constant", f"{a:g}", ConstantPolicy(np.full(env.action_space.shape, a)))
                     for a in actions]
        for name, action, policy in policies:
            if policy is None:
                returns = evaluator.random_baseline(episodes)[0].returns
            else:
                returns = run_episodes(policy, env, episodes, eval_seed(seed))
            mean = float(np.mean(returns))
            rows.append({"run": run_dir.name, "seed": seed, "policy": name, "action": action,
                         "return_mean": f"{mean:.6g}", "return_std": f"{np.std(returns):.6g}",
                         "episodes": episodes})
            print(f"{run_dir.name}: {name} {action or '(uniform)'}: {mean:.1f}", flush=True)
            if name == "random" and f"{mean:.6g}" != f"{logged:.6g}":  # eval.csv's digits
                mismatched.append(f"{run_dir.name}: random {mean:.6g}, eval.csv {logged:.6g}")
        env.close()

    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {out}")
    if mismatched:
        print("the random policy does not repeat the runs' evaluation episodes:\n  "
              + "\n  ".join(mismatched), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
