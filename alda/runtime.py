"""Process-wide settings that make training faster without changing any result.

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

from alda.errors import AldaError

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
