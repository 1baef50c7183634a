"""The state-based controls through the shared loop (env.observation=state): the state
environment is dm_control's own observation with the pixel environment's episodes, the
state replay samples as the pixel replay does and persists through the chunk store, the
config refuses what a state run cannot do, and a tiny `alda train` of each state agent
stopped mid-episode and resumed writes the uninterrupted run's train.csv."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import torch
from test_train import same_agent, stop_after_update

from alda.agents import AGENTS, make
from alda.cli import main
from alda.config import SpeedConfig
from alda.envs import make_env
from alda.envs.rendering import import_suite
from alda.errors import AldaError
from alda.replay import ReplayBuffer, StateBatch, StateReplay
from alda.run.loop import Trainer, make_config
from alda.run.replay_chunks import ReplayStore

STATE_AGENTS = ("sac_state", "repo_state")
TINY_REPO = {"belief_size": 16, "state_size": 4, "hidden_size": 16, "batch_size": 3,
             "sequence_length": 6, "horizon": 4}


# ------------------------------------------------------------------ the environment
@pytest.mark.parametrize("task,size", [("cartpole-balance", 5), ("ball_in_cup-catch", 8)])
def test_the_state_is_dm_controls_observation_in_the_pixel_runs_episodes(task, size):
    env = make_env(task, observation="state", seed=0, action_repeat=4)
    pixels = make_env(task, seed=0, action_repeat=4, image_size=16)
    assert env.observation_space.shape == (size,) and env.max_agent_steps == 250
    # dm_control's own observation of the same physics, from a task of its own.
    domain, name = task.split("-", 1)
    own = import_suite().load(domain, name, task_kwargs={"random": 0})
    own.reset()
    obs, _ = env.reset(seed=7)
    _, info = pixels.reset(seed=7)
    rng = np.random.default_rng(0)
    for step in range(5):
        own.physics.set_state(env.physics.get_state())
        own.physics.forward()
        expected = np.concatenate([np.ravel(v) for v in
                                   own.task.get_observation(own.physics).values()])
        assert obs.dtype == np.float32 and obs.shape == (size,)
        assert np.array_equal(obs, expected.astype(np.float32)), step
        # The pixel environment's episode: the same state and reward at every step.
        assert np.array_equal(obs, info["state"].astype(np.float32)), step
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        obs, reward, _, _, _ = env.step(action)
        _, pixel_reward, _, _, info = pixels.step(action)
        assert reward == pixel_reward
    first, _ = env.reset(seed=7)
    again, _ = env.reset(seed=7)
    assert np.array_equal(first, again)


def test_a_restored_state_episode_continues_where_it_stood():
    env = make_env("cartpole-balance", observation="state", seed=0, action_repeat=8)
    env.reset(seed=3)
    actions = np.random.default_rng(1).uniform(-1, 1, (10, 1))
    for a in actions:
        obs, *_ = env.step(a)
    simulator, after = env.simulator_state(), env.step(np.zeros(1))[0]
    other = make_env("cartpole-balance", observation="state", seed=5, action_repeat=8)
    assert other.restore_episode(3, actions, obs)
    assert np.array_equal(other.simulator_state(), simulator)
    assert np.array_equal(other.step(np.zeros(1))[0], after)


def test_a_state_run_takes_the_train_suite_and_the_agents_observation_only():
    state = ["agent_name=sac_state", "env.observation=state"]
    with pytest.raises(AldaError, match=r"'color_hard' changes what a camera sees.*"
                                        r"accepted value is train"):
        make_config("cpu", state)
    with pytest.raises(AldaError, match="sac_state reads env.observation=state"):
        make_config("cpu", ["agent_name=sac_state", "env.observation=pixels"])
    with pytest.raises(AldaError, match="sac reads env.observation=pixels"):
        make_config("cpu", ["agent_name=sac", "env.observation=state",
                            "train.eval_suites=[train]"])
    with pytest.raises(AldaError, match="env.observation must be pixels or state"):
        make_config("cpu", ["env.observation=depth"])
    with pytest.raises(AldaError, match="a state observation has only the train suite"):
        make_env("cartpole-balance", suite="color_hard", observation="state")
    # The presets of the two controls and the ball_in_cup one.
    for preset, agent, task in (("state_sac_control", "sac_state", "cartpole-balance"),
                                ("state_repo_control", "repo_state", "cartpole-balance"),
                                ("state_repo_control_ar2", "repo_state", "cartpole-balance"),
                                ("state_repo_control_ar8", "repo_state", "cartpole-balance"),
                                ("state_sac_ball_in_cup_catch_cpu", "sac_state",
                                 "ball_in_cup-catch")):
        cfg = make_config(preset)
        assert (cfg.agent_name, cfg.env.task, cfg.env.observation, cfg.train.eval_suites) \
            == (agent, task, "state", ["train"])
    # RePo's time-scale pair (issue 59): the same simulator steps of budget, prefill,
    # updates and evaluation; only the action repeat differs.
    pair = [make_config(p) for p in ("state_repo_control_ar2", "state_repo_control_ar8")]
    in_simulator_steps = [
        (c.train.steps * c.env.action_repeat, c.train.seed_steps * c.env.action_repeat,
         c.agent.train_every * c.env.action_repeat, c.agent.train_steps,
         c.train.eval_every * c.env.action_repeat) for c in pair]
    assert in_simulator_steps == [(128_000, 8_000, 1_000, 100, 16_000)] * 2
    assert [c.env.action_repeat for c in pair] == [2, 8]
    assert [c.speed.precision for c in pair] == ["auto"] * 2  # bf16 where native


# ------------------------------------------------------------------------ the replay
def filled(episodes: int = 6, length: int = 7) -> tuple[ReplayBuffer, StateReplay]:
    """The same stream into both replays, each step's index written into its frame and
    its state."""
    frames = ReplayBuffer(200, (3, 4, 4), 1, frame_stack=3, seed=0)
    states = StateReplay(200, 5, 1, seed=0)
    rng = np.random.default_rng(1)
    i = 0
    for _ in range(episodes):
        frames.add_first(np.full((9, 4, 4), i, np.uint8))
        states.add_first(np.full(5, i, np.float32))
        for _ in range(length):
            i += 1
            a, r = rng.uniform(-1, 1, 1).astype(np.float32), float(rng.uniform())
            frames.add(a, r, np.full((9, 4, 4), i, np.uint8), False)
            states.add(a, r, np.full(5, i, np.float32), False)
        i += 1
    return frames, states


def test_state_sequences_and_transitions_are_the_pixel_replays():
    # The same seed draws the same stretches and transitions, so every field must agree,
    # resets and last frames included.
    frames, states = filled()
    a, b = frames.sample_sequences(20, 5), states.sample_sequences(20, 5)
    assert torch.equal(a.frames[:, :, 0, 0, 0].float(), b.frames[:, :, 0])
    for field in ("action", "reward", "not_done", "is_first", "has_next"):
        assert torch.equal(getattr(a, field), getattr(b, field)), field
    assert b.is_first.any() and not b.has_next.all()
    x, y = frames.sample(16), states.sample(16)
    assert isinstance(y, StateBatch) and y.obs.shape == (16, 5)
    assert torch.equal(x.obs[:, -3, 0, 0].float(), y.obs[:, 0])
    assert torch.equal(x.next_frame[:, 0, 0, 0].float(), y.next_obs[:, 0])
    assert torch.equal(y.next_obs, y.obs + 1)  # never across an episode's end
    for field in ("action", "reward", "not_done"):
        assert torch.equal(getattr(x, field), getattr(y, field)), field
    assert states.newest_is_episode_start() is False and len(states) == len(frames)
    assert states.bytes_per_transition() == 5 * 4 + 4 + 4 + 4 + 4 + 1


def test_the_state_replay_persists_through_the_chunk_store(tmp_path):
    _, states = filled(3)
    store = ReplayStore(tmp_path / "replay")
    manifest = store.sync(states)
    for _ in range(4):
        states.add(np.array([0.5], np.float32), 1.0, np.full(5, -1, np.float32), True)
    manifest = store.sync(states)  # a second chunk, its first position corrected
    loaded = StateReplay(200, 5, 1, seed=9)
    ReplayStore(tmp_path / "replay").load(manifest, loaded)
    for field in ("frames", "actions", "rewards", "not_done", "episode_step", "has_next"):
        assert np.array_equal(getattr(loaded, field), getattr(states, field)), field
    a, b = states.sample(8), loaded.sample(8)
    assert all(torch.equal(getattr(a, f), getattr(b, f)) for f in ("obs", "next_obs", "action"))


# ------------------------------------------------------------------------ the agents
def test_the_state_agents_read_states_when_acting_and_learning():
    torch.manual_seed(0)
    _, states = filled()
    sac = make("sac_state", (5,), 1, {"hidden_dim": 16, "embedding_size": 16})
    assert sac.encoder.in_features == 5 and not sac.conv_stacks
    assert abs(float(sac.act(np.ones(5, np.float32), sample=False)[0])) <= 1.0
    before = sac.encoder.weight.clone()
    assert np.isfinite(list(sac.update(states, 0).values())).all()
    assert not torch.equal(before, sac.encoder.weight)  # the critic trains the layer
    repo = make("repo_state", (5,), 1, TINY_REPO)
    assert repo.encoder.fc1.in_features == 5 and \
        repo.rssm.posterior_net[0].in_features == 16 + 1024
    before = repo.encoder.fc1.weight.clone(), repo.actor.net[0].weight.clone()
    metrics = repo.train_step(states.sample_sequences(3, 6))
    # The reward loss reaches the state encoder; the imagined returns reach the actor.
    assert not torch.equal(before[0], repo.encoder.fc1.weight)
    assert not torch.equal(before[1], repo.actor.net[0].weight)
    assert np.isfinite(metrics["reward_loss"]) and metrics["reward_loss"] > 0


def test_bf16_reaches_the_whole_repo_update_and_leaves_its_state_fp32():
    """speed.precision=bf16 runs RePo's forward passes in bf16 (an update's losses move
    off fp32's by bf16's rounding, not more), while beliefs, distributions and parameters
    stay fp32; fp32 is the agent without a speed section, bit for bit; compile is refused."""
    _, states = filled()
    seq = states.sample_sequences(3, 6)

    def agent(precision: str | None):
        torch.manual_seed(0)
        a = make("repo_state", (5,), 1, TINY_REPO)
        return a if precision is None else a.use_speed(SpeedConfig(precision=precision))

    def update(a) -> dict[str, float]:
        torch.manual_seed(1)
        return a.train_step(seq)

    plain, fp32, bf16 = agent(None), agent("fp32"), agent("bf16")
    assert bf16.takes_precision() and not bf16.conv_stacks
    before = bf16.rssm.gru.weight_hh.clone()
    ref, same, low = update(plain), update(fp32), update(bf16)
    assert ref == same
    for k in ("reward_loss", "kl", "actor_loss", "value_loss"):
        assert low[k] != ref[k] and abs(low[k] - ref[k]) < 0.05 * abs(ref[k]), k
    assert bf16.rssm.gru.weight_hh.dtype == torch.float32
    assert not torch.equal(before, bf16.rssm.gru.weight_hh)
    with bf16.fast.autocast(bf16.device):
        filt = bf16.model_losses(seq)[2]["filter"]
    assert filt["belief"].dtype == filt["post"].mean.dtype == filt["prior"].stddev.dtype \
        == torch.float32
    assert bf16.act(np.ones(5, np.float32), sample=False).dtype == np.float32
    with pytest.raises(AldaError, match=r"repo_state runs no conv stack .*speed.compile="
                                        r"default would do nothing"):
        make("repo_state", (5,), 1, TINY_REPO).use_speed(SpeedConfig(compile="default"))


def tiny(name: str) -> list[str]:
    """A state run of seconds: 40 agent steps an episode, checkpoints every 20,
    evaluations every 20 (one episode), deterministic."""
    return [f"agent_name={name}", "env.action_repeat=25", "train.steps=30",
            "train.seed_steps=20", "train.seed_updates=1", "train.batch_size=4",
            "train.eval_every=20", "train.eval_episodes=1", "train.log_every=5",
            "train.threads=1", "train.checkpoint_every=20", "train.analysis_frames=0",
            "train.deterministic=true", *AGENTS[name].tiny_settings]


def rows(path: Path, drop: tuple[str, ...] = ("steps_per_s", "elapsed_s")) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


@pytest.mark.parametrize("name", STATE_AGENTS)
def test_a_state_run_stopped_mid_episode_resumes_to_the_uninterrupted_numbers(tmp_path,
                                                                             name):
    full, part = tmp_path / "full", tmp_path / "part"
    assert main(["train", "--config", "cpu", "--out", str(full), *tiny(name)]) == 0
    # The stop at step 25 is 5 steps into the second episode, after the checkpoint at 20:
    # the resume replays that episode and acts on the state its checkpoint holds.
    trainer = Trainer(make_config("cpu", tiny(name)), part, quiet=True)
    stop_after_update(trainer, 25)
    assert trainer.run()["stopped"]
    assert main(["train", "--resume", str(part)]) == 0
    assert rows(part / "train.csv") == rows(full / "train.csv")
    assert rows(part / "eval.csv", ("elapsed_s",)) == rows(full / "eval.csv", ("elapsed_s",))
    assert [r["suite"] for r in rows(full / "eval.csv")] == ["train"] * 4  # random, 0, 20, 30
    same_agent(full, part)
