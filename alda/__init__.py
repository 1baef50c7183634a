"""ALDA: Associative Latent DisentAnglement for zero-shot generalisation of vision-based RL."""

import os

# Before torch loads its OpenMP runtime: idle OpenMP threads sleep instead of spinning.
# With the default (spinning) a run beside any busy process, even a niced one, made 4-6x
# fewer updates per second (docs/benchmarks.md, "Threads under load"). A value the user
# set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from alda.latent import AssociativeLatent  # noqa: E402

__version__ = "0.1.0"
__all__ = ["AssociativeLatent", "__version__"]
