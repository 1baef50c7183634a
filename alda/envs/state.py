"""dm_control suite tasks seen through their state: the task's observation dict flattened
to float32 (cartpole-balance: 5 numbers, ball_in_cup-catch: 8), for the state-based
controls (`env.observation=state`, docs/environments.md).

The episode mechanics are PixelDMC's own methods (seeding, action repeat and scaling, the
episode's end, the simulator state, replaying an episode), so a state run's episodes are
the pixel run's bit for bit and the loop's exact resume works unchanged; only rendering
is left out (no camera, no GL). The evaluation suites change what a camera sees, so only
the `train` suite exists for states.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from alda.envs.dmc import (
    EPISODE_SIM_STEPS,
    PixelDMC,
    _load_dm_env,
    default_action_repeat,
    parse_task,
)
from alda.errors import AldaError

OBSERVATIONS: tuple[str, ...] = ("pixels", "state")
STATE_SUITES: tuple[str, ...] = ("train",)


def state_vector(observation: Any) -> np.ndarray:
    """dm_control's observation dict flattened in its own order, as float32."""
    return np.concatenate([np.asarray(v, np.float64).ravel()
                           for v in observation.values()]).astype(np.float32)


class StateDMC(gym.Env):
    """A dm_control task whose observation is its state vector (float32, (D,)), with
    PixelDMC's action repeat, seeded resets, `max_agent_steps`, `simulator_state()` and
    `restore_episode(...)`. `info` as PixelDMC's."""

    metadata: dict[str, Any] = {"render_modes": []}

    # PixelDMC's episode mechanics, shared rather than copied (they read only the
    # attributes __init__ sets below; the distraction list is empty).
    _seed_all = PixelDMC._seed_all
    _begin_episode = PixelDMC._begin_episode
    _advance = PixelDMC._advance
    simulator_state = PixelDMC.simulator_state
    state_variables = PixelDMC.state_variables
    _info = PixelDMC._info

    def __init__(self, task: str, seed: int = 0, action_repeat: int | None = None,
                 suite_name: str = "train") -> None:
        if suite_name not in STATE_SUITES:
            raise AldaError(f"suite {suite_name!r} changes what a camera sees; a state "
                            f"observation has only the {', '.join(STATE_SUITES)} suite")
        domain, name = parse_task(task)
        self.task_name, self.suite, self.domain = task, suite_name, domain
        self.action_repeat = int(action_repeat or default_action_repeat(task))
        if self.action_repeat < 1:
            raise AldaError(f"action_repeat must be >= 1 (got {action_repeat})")
        self.max_agent_steps = EPISODE_SIM_STEPS // self.action_repeat
        self.distractions: list[Any] = []
        self._task_random = np.random.RandomState(0)
        self._dm_env, _ = _load_dm_env(domain, name, self._task_random, [])
        self.physics = self._dm_env.physics
        spec = self._dm_env.action_spec()
        self._act_low = np.asarray(spec.minimum, np.float64) * np.ones(spec.shape)
        self._act_high = np.asarray(spec.maximum, np.float64) * np.ones(spec.shape)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=spec.shape, dtype=np.float32)
        size = sum(int(np.prod(s.shape)) for s in self._dm_env.observation_spec().values())
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(size,),
                                                dtype=np.float32)
        self._agent_steps = 0
        self._sim_steps = 0
        self._seed_all(seed)
        self._needs_reset = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        time_step = self._begin_episode(seed)
        return state_vector(time_step.observation), self._info(time_step)

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (the episode has ended)")
        reward, terminated, truncated, time_step = self._advance(action)
        return (state_vector(time_step.observation), reward, terminated, truncated,
                self._info(time_step))

    def restore_episode(self, seed: int, actions: np.ndarray, obs: np.ndarray) -> bool:
        """Bring the environment to where an episode stood after `actions` (reset with the
        episode's seed, the actions replayed); `obs` is the observation then, which the
        state needs no help to rebuild. Returns False when an action ends the episode
        early."""
        self._begin_episode(seed)
        for action in np.asarray(actions):
            if self._needs_reset:
                return False
            self._advance(action)
        return not self._needs_reset

    def render(self) -> None:
        return None


def check_observation_kind(observation: str) -> str:
    """`observation` when it is one make_env builds (pixels or state)."""
    if observation not in OBSERVATIONS:
        raise AldaError(f"unknown env.observation {observation!r}: accepted values are "
                        f"{', '.join(OBSERVATIONS)}")
    return observation
