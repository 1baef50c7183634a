"""An agent written outside the project, found by `--import` and by an entry point,
through every command: train, checkpoint, resume, eval, analyze, and a two-run sweep.
The agent is the worked example of docs/agents.md ("Write your own agent"), taken from
there verbatim, so the example stays runnable."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs" / "agents.md"
TINY = ["env.task=cartpole-balance", "env.action_repeat=25", "env.image_size=32",
        "train.seed_steps=20", "train.seed_updates=4", "train.batch_size=8",
        "train.eval_episodes=1", "train.eval_suites=[train,color_hard]",
        "train.log_every=20", "train.threads=1", "train.analysis_frames=0",
        "train.checkpoint_every=40", "agent.hidden_dim=16", "agent.embedding_size=16"]

pytestmark = pytest.mark.slow  # long: .ci/run's second command


def example_agent() -> str:
    """The first python block of docs/agents.md's "Write your own agent"."""
    text = DOCS.read_text().split("## Write your own agent", 1)[1]
    return re.search(r"```python\n(.*?)```", text, re.S).group(1)


@pytest.fixture(scope="module")
def package(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("outside")
    (root / "mypkg").mkdir()
    (root / "mypkg" / "__init__.py").write_text("")
    (root / "mypkg" / "toy.py").write_text(example_agent())
    return root


def alda(args: list[str], package: Path, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"),
               PYTHONPATH=os.pathsep.join([str(package), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "alda.cli", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=900)


def test_an_outside_agent_goes_through_every_command(package, tmp_path):
    run = tmp_path / "run"
    # Without the module the name is unknown, and the error says how to make it known.
    out = alda(["train", "--out", str(run), "agent_name=toy", *TINY], package, tmp_path)
    assert out.returncode == 2 and "unknown agent 'toy'" in out.stderr
    assert "--import" in out.stderr and not run.exists()
    # Train with --import: the command docs/agents.md gives, with tiny settings.
    out = alda(["train", "--import", "mypkg.toy", "agent_name=toy", "--out", str(run), *TINY,
                "train.steps=80"], package, tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    meta = json.loads((run / "meta.json").read_text())
    assert meta["agent"] == {"agent_module": "mypkg.toy", "agent_class": "ToyAgent"}
    # Resume (extend) and eval take the same --import: the run records its module, but
    # alda imports no module a run directory or checkpoint names, even an importable one.
    out = alda(["train", "--resume", str(run), "train.steps=120"], package, tmp_path)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "class ToyAgent in module mypkg.toy" in out.stderr
    assert "--import mypkg.toy" in out.stderr
    out = alda(["train", "--import", "mypkg.toy", "--resume", str(run), "train.steps=120"],
               package, tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    ckpt = run / "checkpoints" / "step_000000120.pt"
    out = alda(["eval", str(ckpt)], package, tmp_path)
    assert out.returncode == 2 and "--import mypkg.toy" in out.stderr
    out = alda(["eval", "--import", "mypkg.toy", str(ckpt), "--suite", "color_hard"], package,
               tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "agent 'toy' (mypkg.toy.ToyAgent), checkpoint step 120" in out.stdout
    with open(run / "eval.csv") as f:
        row = [r for r in csv.DictReader(f) if r["step"] == "120" and r["suite"] == "color_hard"
               and r["policy"] == "agent"][0]
    assert f"{float(row['return_mean']):.1f}" in out.stdout  # reproduces the run's row
    out = alda(["analyze", "--import", "mypkg.toy", str(ckpt), "--out",
                str(tmp_path / "analysis"), "--frames", "60"], package, tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert (tmp_path / "analysis" / "disentanglement.csv").is_file()
    assert "reconstructions" in out.stdout  # listed as skipped: the toy has no decoder


def test_an_outside_agent_in_a_two_run_sweep(package, tmp_path):
    sweep = tmp_path / "toy.yaml"
    sweep.write_text(textwrap.dedent("""\
        name: toy
        imports: [mypkg.toy]
        preset: cpu
        tasks: [cartpole-balance]
        agents: [toy]
        seeds: [1, 2]
        settings:
          env.action_repeat: 25
          env.image_size: 32
          train.seed_steps: 20
          train.seed_updates: 4
          train.batch_size: 8
          train.checkpoint_every: 40
          train.eval_every: 40
          train.eval_episodes: 1
          train.eval_suites: [train]
          train.log_every: 20
          train.analysis_frames: 0
          agent.hidden_dim: 16
          agent.embedding_size: 16
        budget:
          steps: 60
        resources:
          cpus: 1
        max_retries: 0
        """))
    out = alda(["sweep", str(sweep), "--out", str(tmp_path / "root"), "--refresh", "2"],
               package, tmp_path)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    for seed in (1, 2):
        run = tmp_path / "root" / f"cartpole-balance__toy__seed{seed}"
        assert json.loads((run / "summary.json").read_text())
        assert json.loads((run / "meta.json").read_text())["agent"]["agent_module"] == \
            "mypkg.toy"


def test_an_installed_package_declares_its_agent_through_an_entry_point(tmp_path,
                                                                      monkeypatch):
    """A package's `[project.entry-points."alda.agents"]` (its dist-info entry_points.txt)
    makes the agent known by name: no --import, and it validates like a built-in one."""
    from alda import agents
    from alda.run.loop import make_config

    (tmp_path / "entrypkg").mkdir()
    (tmp_path / "entrypkg" / "__init__.py").write_text("")
    (tmp_path / "entrypkg" / "toy.py").write_text(
        example_agent().replace('name = "toy"', 'name = "toy_ep"'))
    info = tmp_path / "entrypkg-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: entrypkg\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[alda.agents]\ntoy_ep = entrypkg.toy:ToyAgent\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(agents.AGENTS, "toy_ep", raising=False)
    assert "toy_ep" in agents.entry_point_names()
    cfg = make_config("cpu", ["agent_name=toy_ep", "agent.shift_pad=2"])
    assert cfg.agent.shift_pad == 2
    assert agents.agent_class("toy_ep").__module__ == "entrypkg.toy"
    monkeypatch.delitem(agents.AGENTS, "toy_ep")
