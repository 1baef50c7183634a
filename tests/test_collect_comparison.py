"""scripts/collect_comparison.py: which runs `alda analyze` can read."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import yaml

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "collect_comparison.py"


def test_an_agent_without_a_per_frame_latent_is_named_and_the_others_pass(tmp_path):
    spec = importlib.util.spec_from_file_location("collect_comparison", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for agent, why in (("repo", "repo has no per-frame latent"), ("alda", None),
                       ("sac_ae", None)):
        run = tmp_path / agent
        run.mkdir()
        (run / "config.yaml").write_text(yaml.safe_dump({"agent_name": agent}))
        assert module.no_latent(run) == why, agent
