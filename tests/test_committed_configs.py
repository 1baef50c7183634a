"""Every run directory committed under docs/results still loads as what it was: its
config.yaml resolves against today's config classes (old keys and layouts included) and
builds the agent it trained, so `alda eval`, `alda analyze` and `--resume` of a
checkpoint of that run would start from the same settings."""

from __future__ import annotations

from pathlib import Path

import pytest

from alda.agents import make
from alda.evaluate import make_suite_env
from alda.run.directory import config_from_run

ROOT = Path(__file__).resolve().parents[1]
RUNS = sorted(p.parent for p in (ROOT / "docs" / "results").rglob("config.yaml"))


def test_there_are_committed_runs_to_check():
    assert len(RUNS) >= 30


@pytest.mark.parametrize("run", RUNS, ids=[str(r.relative_to(ROOT / "docs" / "results"))
                                           for r in RUNS])
def test_a_committed_run_config_loads_and_builds_its_agent(run):
    cfg = config_from_run(run)
    if cfg.env.observation == "state":  # a state control: the task's state vector
        obs_shape = make_suite_env(cfg.env, "train", 0).observation_space.shape
    else:
        obs_shape = (3 * cfg.env.frame_stack, cfg.env.image_size, cfg.env.image_size)
    agent = make(cfg.agent_name, obs_shape, 1, config=cfg.agent)
    assert agent.name == cfg.agent_name  # every recorded agent key is still accepted
    # ... and reaches the agent with its recorded value, but the keys that did nothing
    # (qlae's beta, sac_ae's embedding_size: ignored with a note) and those a release
    # dropped at the value that changed nothing (removed_keys).
    cls = type(agent.config)
    dropped = {**getattr(cls, "dead_keys", {}), **getattr(cls, "removed_keys", {})}
    for key, value in cfg.agent.items():
        if key in dropped:
            assert not hasattr(agent.config, key), key
        else:
            assert getattr(agent.config, key) == value, key
