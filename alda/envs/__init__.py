"""Pixel DMControl environments and the paper's evaluation suites (and, for the
state-based controls, the same tasks seen through their state: alda/envs/state.py).

``make_env(task, suite)`` builds one environment; ``SUITES`` and ``TASKS`` list the
accepted suites and the paper's four tasks (any dm_control suite task works).
"""

from alda.envs.dmc import TASKS, PixelDMC, default_action_repeat
from alda.envs.state import OBSERVATIONS, STATE_SUITES, StateDMC
from alda.envs.suites import DCS_INTENSITIES, SUITES, check_suite, make_env

__all__ = [
    "DCS_INTENSITIES",
    "OBSERVATIONS",
    "STATE_SUITES",
    "StateDMC",
    "SUITES",
    "TASKS",
    "check_suite",
    "PixelDMC",
    "default_action_repeat",
    "make_env",
]
