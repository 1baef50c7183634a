"""How torch's threads hold up when a run shares the machine (docs/benchmarks.md,
"Threads under load"): ALDA updates per second at the CPU learning preset's batch (64)
in each scenario, every process timed over the same window, side by side.

  MUJOCO_GL=egl .venv/bin/python scripts/bench_threads.py --seconds 40 \
      --out docs/results/threads_bench.json

Scenarios, each with libgomp's default wait policy (idle OpenMP threads spin for a while
before they sleep: OMP_WAIT_POLICY empty, which alda keeps) and with the one alda sets,
OMP_WAIT_POLICY=PASSIVE: one run alone with torch's default threads; two runs at once;
a run beside a busy process (a niced pure-Python loop); and each with 1 thread per run.
Run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

WORKER = r"""
import os, sys, time, json
threads = int(sys.argv[1]); seconds = float(sys.argv[2])
import torch
if threads:
    torch.set_num_threads(threads)
from alda.perf.bench import _filled_replay
from alda.agents import make
from alda.perf.runtime import tune_allocator
tune_allocator()
torch.manual_seed(0)
buf = _filled_replay(action_dim=1)
agent = make("alda", (9, 64, 64), 1, speed={"precision": sys.argv[3]})
for step in range(2):  # warm-up
    agent.update_batch(buf.sample(64), step)
t0, n = time.perf_counter(), 0
while time.perf_counter() - t0 < seconds:
    agent.update_batch(buf.sample(64), n)
    n += 1
dt = time.perf_counter() - t0
print(json.dumps({"updates_per_s": n / dt, "updates": n, "threads": torch.get_num_threads()}))
"""

BUSY = "import time\nt = time.time()\nwhile time.time() - t < {s}:\n    pass\n"


def launch(threads: int, seconds: float, precision: str, env: dict[str, str],
           core: int | None = None) -> subprocess.Popen:
    cmd = [sys.executable, "-c", WORKER, str(threads), str(seconds), precision]
    if core is not None:
        cmd = ["taskset", "-c", str(core), *cmd]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True)


def scenario(runs: list[dict], seconds: float, precision: str, busy: bool = False
             ) -> list[dict]:
    base = dict(os.environ)
    hog = None
    if busy:  # a niced CPU-bound process, as a user working beside a run
        hog = subprocess.Popen(["nice", "-n", "10", sys.executable, "-c",
                                BUSY.format(s=seconds + 120)])
        time.sleep(1)
    procs = [launch(r.get("threads", 0), seconds, precision, {**base, **r.get("env", {})},
                    r.get("core")) for r in runs]
    out = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    if hog is not None:
        hog.kill()
        hog.wait()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=40.0, help="timed window per scenario")
    p.add_argument("--precision", default="fp32", choices=["fp32", "bf16"])
    p.add_argument("--out", help="JSON file for the results")
    args = p.parse_args()
    spin, passive = {"OMP_WAIT_POLICY": ""}, {"OMP_WAIT_POLICY": "PASSIVE"}
    plan = {
        "one run alone, default threads, spinning": ([{"env": spin}], False),
        "one run alone, default threads, PASSIVE": ([{"env": passive}], False),
        "one run alone, 1 thread": ([{"threads": 1, "env": passive}], False),
        "two runs at once, default threads, spinning": ([{"env": spin}] * 2, False),
        "two runs at once, default threads, PASSIVE": ([{"env": passive}] * 2, False),
        "two runs at once, 1 thread each": ([{"threads": 1, "env": passive}] * 2, False),
        "one run beside a busy process, default threads, spinning": ([{"env": spin}], True),
        "one run beside a busy process, default threads, PASSIVE": ([{"env": passive}], True),
        "one run beside a busy process, 1 thread": ([{"threads": 1, "env": passive}], True),
    }
    results = {"cpu_count": os.cpu_count(), "seconds": args.seconds,
               "precision": args.precision, "batch": 64, "scenarios": {}}
    for name, (runs, busy) in plan.items():
        r = scenario(runs, args.seconds, args.precision, busy)
        results["scenarios"][name] = r
        rates = ", ".join(f"{x['updates_per_s']:.2f} ({x['threads']} threads)" for x in r)
        print(f"{name}: {rates} updates/s", flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
