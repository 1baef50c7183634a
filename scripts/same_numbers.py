"""Same numbers before and after a change to the harness (a refactor, say).

For every built-in agent, through the `alda train` command line only (so the same script
drives an old and a new checkout):
- a full deterministic tiny run of 60 agent steps (episodes of 40, evaluations on two
  suites every 20 steps, the pre-training phase, checkpoints every 20), and
- the same run ended at 30 steps and extended to 60 (`alda train --resume`).
Both runs' `train.csv`, `eval.csv` and `pretrain.csv` cells, wall-clock columns aside,
and the final checkpoint's tensors (networks, optimisers) go into one JSON file; the
resumed run must equal the full one but for the evaluation of step 30, the shorter run's
last step (every run ends with one). The step-30 checkpoint of the second run is kept
(`OUT/<agent>/half_at_30`), so a newer checkout can resume it (`--resume-from OLD_OUT`):
checkpoints written before load after.

    # on the old checkout, then on the new one
    PYTHONPATH=OLD python scripts/same_numbers.py --out /tmp/before
    python scripts/same_numbers.py --out /tmp/after --resume-from /tmp/before
    python scripts/same_numbers.py --compare /tmp/before /tmp/after

Runs are deterministic on one machine (`train.deterministic=true`, one thread); compare
outputs made on the same machine.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

LOGS = ("train.csv", "eval.csv", "pretrain.csv")
# Columns that measure time, not the run: left out of the comparison.
WALL_CLOCK = {"steps_per_s", "elapsed_s", "updates_per_s", "minutes", "wall_clock"}


def built_in_agents() -> list[str]:
    from alda.agents import AGENTS

    return sorted(n for n, cls in AGENTS.items() if cls.__module__.startswith("alda.agents."))


def tiny_settings(name: str) -> list[str]:
    from alda.agents import AGENTS

    return list(AGENTS[name].tiny_settings)


def overrides(name: str, steps: int) -> list[str]:
    return [f"agent_name={name}", "env.action_repeat=25", "train.seed_steps=20",
            "train.seed_updates=3", "train.batch_size=4", "train.eval_episodes=1",
            "train.eval_every=20", "train.eval_suites=[train,color_hard]",
            "train.log_every=10", "train.threads=1", "train.checkpoint_every=20",
            "train.analysis_frames=0", "train.deterministic=true", f"train.steps={steps}",
            *tiny_settings(name)]


def alda(*args: str) -> None:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [sys.executable, "-c", "from alda.cli import main; import sys; sys.exit(main())",
           "train", *args]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"failed: {' '.join(args)}\n{done.stdout[-2000:]}\n"
                         f"{done.stderr[-4000:]}")


def cells(run: Path) -> dict[str, list[dict[str, str]]]:
    out = {}
    for name in LOGS:
        path = run / name
        if path.exists():
            with path.open() as f:
                out[name] = [{k: v for k, v in row.items() if k not in WALL_CLOCK}
                             for row in csv.DictReader(f)]
    return out


def tensor_digests(run: Path) -> dict[str, str]:
    import torch

    ckpt = sorted((run / "checkpoints").glob("step_*.pt"))[-1]
    state = torch.load(ckpt, weights_only=True, map_location="cpu")
    out: dict[str, str] = {"file": ckpt.name}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, torch.Tensor):
            out[prefix] = hashlib.sha256(value.contiguous().cpu().numpy().tobytes()).hexdigest()
        elif isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}", v)
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                walk(f"{prefix}.{i}", v)
        elif isinstance(value, (int, float, str, bool)) or value is None:
            out[prefix] = repr(value)

    walk("agent", state["agent"])
    for key in ("step", "episode", "updates"):
        out[key] = repr(state.get(key))
    return out


def record(out: Path, resume_from: Path | None, agents: list[str]) -> None:
    result: dict[str, Any] = {}
    for name in agents:
        base = out / name
        if base.exists():
            shutil.rmtree(base)
        alda("--config", "cpu", "--out", str(base / "full"), *overrides(name, 60))
        alda("--config", "cpu", "--out", str(base / "half"), *overrides(name, 30))
        shutil.copytree(base / "half", base / "half_at_30")
        alda("--resume", str(base / "half"), "train.steps=60")
        entry = {"full": cells(base / "full"), "resumed": cells(base / "half"),
                 "full_checkpoint": tensor_digests(base / "full"),
                 "resumed_checkpoint": tensor_digests(base / "half")}
        if resume_from is not None:
            old = base / "old_half"
            shutil.copytree(resume_from / name / "half_at_30", old)
            alda("--resume", str(old), "train.steps=60")
            entry["old_checkpoint_resumed"] = cells(old)
            entry["old_checkpoint_resumed_checkpoint"] = tensor_digests(old)
        result[name] = entry
        print(f"{name}: {sum(len(r) for r in entry['full'].values())} rows", flush=True)
    (out / "numbers.json").write_text(json.dumps(result, indent=1, sort_keys=True))


def count_cells(logs: dict[str, list[dict[str, str]]]) -> int:
    return sum(len(row) for rows in logs.values() for row in rows)


def compare(a_dir: Path, b_dir: Path) -> int:
    a = json.loads((a_dir / "numbers.json").read_text())
    b = json.loads((b_dir / "numbers.json").read_text())
    problems, compared = [], 0
    only = sorted(set(a) ^ set(b))
    if only:  # a run over some agents (--agents) is compared on those
        print(f"not in both, so not compared: {', '.join(only)}")
    for name in sorted(set(a) & set(b)):
        pairs = [("full", "full"), ("resumed", "resumed"), ("full", "resumed"),
                 ("full_checkpoint", "full_checkpoint"),
                 ("resumed_checkpoint", "resumed_checkpoint")]
        if "old_checkpoint_resumed" in b[name]:
            pairs += [("full", "old_checkpoint_resumed"),
                      ("full_checkpoint", "old_checkpoint_resumed_checkpoint")]
        for ka, kb in pairs:
            x, y = a[name][ka], b[name][kb]
            if ka.endswith("checkpoint"):
                x = {k: v for k, v in x.items() if k != "file"}
                y = {k: v for k, v in y.items() if k != "file"}
                compared += len(x)
                diff = sorted(k for k in set(x) | set(y) if x.get(k) != y.get(k))
                if diff:
                    problems.append(f"{name} {ka} vs {kb}: {len(diff)} entries differ, "
                                    f"first {diff[:3]}")
                continue
            if ka != kb:  # a run that ended at 30 evaluated its last step: not in the full run
                y = {**y, "eval.csv": [r for r in y.get("eval.csv", []) if r["step"] != "30"]}
            compared += count_cells(x)
            for log in sorted(set(x) | set(y)):
                if x.get(log) != y.get(log):
                    rows_x, rows_y = x.get(log, []), y.get(log, [])
                    first = next((i for i, (r, s) in enumerate(zip(rows_x, rows_y)) if r != s),
                                 min(len(rows_x), len(rows_y)))
                    problems.append(f"{name} {ka} vs {kb}: {log} differs from row {first} "
                                    f"({len(rows_x)} vs {len(rows_y)} rows)")
    for p in problems:
        print(p)
    print(f"{compared} cells and tensors compared over {len(set(a) & set(b))} agents; "
          f"{len(problems)} differences")
    return 1 if problems else 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path)
    p.add_argument("--resume-from", type=Path, help="an older output: resume its step-30 "
                   "checkpoints with this checkout")
    p.add_argument("--agents", nargs="*", help="default: every built-in agent")
    p.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    args = p.parse_args()
    if args.compare:
        return compare(*args.compare)
    if args.out is None:
        p.error("--out or --compare is required")
    args.out.mkdir(parents=True, exist_ok=True)
    record(args.out, args.resume_from, args.agents or built_in_agents())
    return 0


if __name__ == "__main__":
    sys.exit(main())
