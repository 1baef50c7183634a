#!/usr/bin/env bash
# One command for a CUDA machine (under 5 minutes): installs alda into a fresh venv and
# prints the `alda bench` table (update ms in fp32/bf16 and the straightforward baseline,
# GFLOP/s, torch.compile with CUDA graphs, env and evaluation speed) plus the JSON, for
# docs/benchmarks.md.
#   bash scripts/gpu_check.sh            # prints the table, writes bench-gpu.json
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv /tmp/alda-gpu-venv
/tmp/alda-gpu-venv/bin/pip install -q -e . 2>&1 | tail -1 || true
export MUJOCO_GL=egl
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
/tmp/alda-gpu-venv/bin/python -c "import torch; assert torch.cuda.is_available(), 'no CUDA'"
/tmp/alda-gpu-venv/bin/alda bench --repeats 20 --compile reduce-overhead --json > "${OUT:-.}/bench-gpu.json"
/tmp/alda-gpu-venv/bin/python - "${OUT:-.}/bench-gpu.json" <<'PY'
import json, sys
from alda.perf.bench import format_table
print(format_table(json.load(open(sys.argv[1]))))
PY
