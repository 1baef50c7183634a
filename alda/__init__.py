"""ALDA: Associative Latent DisentAnglement for zero-shot generalisation of vision-based RL."""

from alda.latent import AssociativeLatent

__version__ = "0.1.0"
__all__ = ["AssociativeLatent", "__version__"]
