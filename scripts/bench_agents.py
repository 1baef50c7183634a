"""Time every registered agent's update in fp32, bf16 and bf16 + torch.compile with
`alda bench`, one agent after the other in one process on one machine, and print the
table of docs/agents.md ("Update time").

    MUJOCO_GL=egl .venv/bin/python scripts/bench_agents.py --out docs/results/agents_bench

Each agent's `alda bench --json` result is written to OUT/NAME.json, and the table to
OUT/table.md. SVEA is timed with `agent.augmentation=conv` (the overlay needs an image
folder; both augment one view per update at about the same cost). bf16 is timed where
the machine computes it natively (`--bf16 on` to time it anyway).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from alda.agents import AGENTS
from alda.perf.bench import run

SETTINGS = {"svea": {"augmentation": "conv"}}
COLUMNS = ("fp32", "bf16", "bf16_compile_default")
NOTES = {"darla": " (stage 2)", "repo": " (one update of a burst)"}


def row(name: str, r: dict) -> str:
    ms = r["update_ms"]
    cells = [f"{ms[c]:,.0f}" if c in ms else "n/a" for c in COLUMNS]
    return (f"| `{name}`{NOTES.get(name, '')} | " + " | ".join(cells)
            + f" | {r['gflop_per_update']['fp32']:.1f} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="folder for each agent's JSON result")
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--agents", default=",".join(AGENTS), help="comma-separated names")
    p.add_argument("--bf16", default="auto", choices=["auto", "on", "off"])
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, start = [], time.strftime("%Y-%m-%d %H:%M")
    for name in args.agents.split(","):
        t0 = time.perf_counter()
        r = run(batch_size=args.batch_size, repeats=args.repeats, agent_name=name,
                agent_config=SETTINGS.get(name, {}), compile_mode="default", bf16=args.bf16,
                only=COLUMNS)
        r["wall_s"] = time.perf_counter() - t0  # compilation included
        (out / f"{name}.json").write_text(json.dumps(r, indent=2))
        rows.append(row(name, r))
        print(rows[-1], f"({r['wall_s']:.0f} s)", flush=True)
    m = r["machine"]
    table = "\n".join([
        f"alda bench, batch {args.batch_size}, median of {args.repeats}, on "
        f"{m['gpu'] or m['cpu']} ({m['cores']} cores, {m['torch_threads']} torch threads, "
        f"torch {m['torch']}), {start} to {time.strftime('%H:%M')}:", "",
        "| agent | fp32 ms/update | bf16 ms/update | bf16 + compile ms/update | "
        "GFLOP/update |", "|---|---|---|---|---|", *rows])
    (out / "table.md").write_text(table + "\n")
    print("\n" + table)


if __name__ == "__main__":
    main()
