"""README's test command runs the quick tests in two pytest-xdist workers, one per core of
the 2-core machine. Each worker takes one torch thread: two processes with a thread per
core each wait on each other's core (docs/benchmarks.md, "Threads under load")."""

import os

if os.environ.get("PYTEST_XDIST_WORKER"):
    import torch

    torch.set_num_threads(1)
