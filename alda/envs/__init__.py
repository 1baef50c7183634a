"""Pixel DMControl environments and the paper's evaluation suites.

``make_env(task, suite)`` builds one environment; ``SUITES`` and ``TASKS`` list the
accepted suites and the paper's four tasks (any dm_control suite task works).
"""

from alda.envs import rendering  # noqa: F401,I001  (must run before dm_control is imported)
from alda.envs.dmc import TASKS, PixelDMC, default_action_repeat
from alda.envs.suites import DCS_INTENSITIES, SUITES, make_env

__all__ = [
    "DCS_INTENSITIES",
    "SUITES",
    "TASKS",
    "PixelDMC",
    "default_action_repeat",
    "make_env",
]
