"""One training run: the loop, its checkpoints and resume, the run directory, leases,
random state, divergence checks, failpoints and the replay's files."""
