"""Time every registered agent's update with `alda bench`, one after the other in one
process on one machine, and print the table of docs/agents.md ("Update time").

    MUJOCO_GL=egl .venv/bin/python scripts/bench_agents.py --out docs/results/agents_bench

Each agent's full `alda bench --json` result is written to OUT/NAME.json. SVEA is timed
with `agent.augmentation=conv` (the overlay needs an image folder; both augment one view
per update at about the same cost).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from alda.agents import AGENTS
from alda.bench import run

SETTINGS = {"svea": {"augmentation": "conv"}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="folder for each agent's JSON result")
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--agents", default=",".join(AGENTS), help="comma-separated names")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.agents.split(","):
        r = run(batch_size=args.batch_size, repeats=args.repeats, env_steps=50,
                agent_name=name, agent_config=SETTINGS.get(name, {}))
        (out / f"{name}.json").write_text(json.dumps(r, indent=2))
        ms = r["update_ms"]
        rows.append(f"| `{name}` | {ms['fp32']:.0f} | "
                    + (f"{ms['bf16']:.0f}" if "bf16" in ms else "n/a") + " | "
                    f"{r['gflop_per_update']['fp32']:.1f} |")
        print(rows[-1], flush=True)
    m = r["machine"]
    print(f"\nalda bench, batch {args.batch_size}, median of {args.repeats}, on "
          f"{m['gpu'] or m['cpu']} ({m['cores']} cores, torch {m['torch']}):")
    print("| agent | fp32 ms/update | bf16 ms/update | GFLOP/update |\n|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
