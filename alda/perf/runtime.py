"""Process-wide settings: the allocator tuning that makes training faster without
changing any result, and `configure_process`, a run's threads, determinism flags and seed.

glibc's malloc serves every block above its mmap threshold (at most 32 MB) with a fresh
`mmap` and gives it back to the kernel on free, and trims the heap's free top above a
few MB. An update at the paper's batch allocates and frees activations of 30-50 MB many
times, so each update page-faults its largest tensors in again, one 4 KB page at a
time: 135,000-200,000 page faults per float32 update on the project's 2-core VM, 13-22%
of the update's time. Raising both thresholds keeps freed memory in the process, where
the next update reuses it. Nothing else changes: same kernels, same values.

Every `alda` command calls `tune_allocator()` at start; ALDA_MALLOC=default keeps the
platform's settings (ALDA_MALLOC=tuned, or unset: tune). Code that uses the agent
outside the CLI can call it itself.
"""

from __future__ import annotations

import ctypes
import os
import platform
from pathlib import Path
from typing import TYPE_CHECKING

from alda.errors import AldaError

if TYPE_CHECKING:
    import torch

    from alda.config import TrainConfig

# mallopt(3) parameters (malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3

MMAP_THRESHOLD = 1 << 30  # blocks above 1 GiB (the replay buffer's arrays) still get mmap
TRIM_THRESHOLD = 1 << 30  # keep up to 1 GiB of freed heap top for the next update

_state: dict[str, bool] = {"tuned": False}


def is_glibc() -> bool:
    return platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"


def tune_allocator() -> bool:
    """Raise glibc malloc's mmap and trim thresholds for this process (see the module
    docstring). Returns whether the allocator is tuned: False where ALDA_MALLOC=default,
    off glibc (macOS, musl, Windows: their allocators are left alone) or where mallopt
    refuses. Safe to call more than once. An ALDA_MALLOC value other than tuned or
    default raises AldaError."""
    if _state["tuned"]:
        return True
    mode = os.environ.get("ALDA_MALLOC", "tuned")
    if mode not in ("tuned", "default"):
        raise AldaError(f"ALDA_MALLOC={mode!r} is not a setting; accepted: tuned, default")
    if mode == "default" or not is_glibc():
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    ok = (libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
          and libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1)
    _state["tuned"] = ok
    return ok


def allocator_state() -> str:
    """"tuned", or "default" (glibc's or the platform's own allocator settings)."""
    return "tuned" if _state["tuned"] else "default"


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def thread_policy(threads: int) -> str:
    """Why the run uses the number of torch threads it does, for the log and meta.json."""
    wait = os.environ.get("OMP_WAIT_POLICY", "unset")
    if threads:
        how = f"train.threads={threads}"
    else:
        try:
            cpus = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            cpus = os.cpu_count() or 1
        how = (f"train.threads=0: torch's default, one per core of the {cpus} CPUs this "
               "process may run on; give each of several runs on one machine its own core "
               "and train.threads=1")
    return f"{how}; OMP_WAIT_POLICY={wait}"


def configure_process(train: TrainConfig, device: torch.device) -> str:
    """Set what a run fixes for its whole process from the train config: torch's thread
    count (`train.threads`, 0: torch's default), the deterministic kernels and flags
    (`train.deterministic`) and torch's global seed (`train.seed`). Returns why the run
    uses its number of threads (`thread_policy`), for the log and meta.json."""
    import torch

    if train.threads:
        torch.set_num_threads(train.threads)
    why = thread_policy(train.threads)
    if train.deterministic:
        if device.type == "cuda":
            # cuBLAS is deterministic only with a fixed workspace (CUDA docs,
            # "Reproducibility"); set before the first cuBLAS call of the process.
            os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
            torch.backends.cudnn.benchmark = False
        torch.use_deterministic_algorithms(True)
        # oneDNN (CPU convolutions) may use atomics unless told otherwise (its
        # "deterministic" attribute), which the flag above does not set on the CPU.
        torch.backends.mkldnn.deterministic = True
    torch.manual_seed(train.seed)
    return why
