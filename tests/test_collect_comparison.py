"""scripts/collect_comparison.py: which runs `alda analyze` can read."""

from __future__ import annotations

import yaml


def test_an_agent_without_a_per_frame_latent_is_named_and_the_others_pass(
        tmp_path, load_script):
    module = load_script("collect_comparison")
    for agent, why in (("repo", "repo has no per-frame latent"), ("alda", None),
                       ("sac_ae", None)):
        run = tmp_path / agent
        run.mkdir()
        (run / "config.yaml").write_text(yaml.safe_dump({"agent_name": agent}))
        assert module.no_latent(run) == why, agent


def test_the_zero_force_level_is_read_from_the_constant_action_csv(tmp_path, load_script):
    module = load_script("collect_comparison")
    assert module.zero_force_reference(tmp_path) == []  # no such file: no line
    (tmp_path / "constant_action_baseline.csv").write_text(
        "run,seed,policy,action,return_mean,return_std,episodes\n"
        "a,1,random,,275.8,40.5,10\n"
        "a,1,constant,0,750.7,21.5,10\n"
        "a,1,constant,0.05,380.3,29.3,10\n"
        "b,2,constant,0,755.1,18.0,10\n")
    # The mean of the two zero-force rows, (750.7 + 755.1) / 2; not the 0.05 or random one.
    assert module.zero_force_reference(tmp_path) == [
        "--reference", "no force (mean of 2 seeds)=752.9"]


def test_other_constant_actions_are_references_only_where_asked(tmp_path, load_script):
    module = load_script("collect_comparison")
    (tmp_path / "constant_action_baseline.csv").write_text(
        "run,seed,policy,action,return_mean,return_std,episodes\n"
        "a,1,random,,24.9,74.7,10\n"
        "a,1,constant,0,83.3,249.9,10\n"
        "a,1,constant,1,99.3,297.9,10\n"
        "b,2,constant,0,0,0,10\n"
        "b,2,constant,1,198.0,300.0,10\n")
    assert module.constant_references(tmp_path, (0.0, 1.0)) == [
        "--reference", "no force (mean of 2 seeds)=41.6",  # (83.3 + 0) / 2, rounded
        "--reference", "constant action 1 (mean of 2 seeds)=148.7"]  # (99.3 + 198) / 2
    assert module.constant_references(tmp_path, (0.5,)) == []  # no row of it: no line


def test_a_state_based_control_is_no_agent_of_the_report(tmp_path, load_script):
    module = load_script("collect_comparison")
    for agent, frames in (("sac_state", False), ("repo_state", False), ("sac_ae", True),
                          ("alda", True)):
        run = tmp_path / agent
        run.mkdir()
        (run / "config.yaml").write_text(yaml.safe_dump({"agent_name": agent}))
        assert module.reads_frames(run) is frames, agent
