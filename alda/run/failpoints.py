"""Failpoints: named places where the fault-injection tests kill the process.

`ALDA_FAILPOINT=NAME:N` makes the N-th time the process passes `failpoint(NAME)` send
itself SIGKILL, so a test can kill a run exactly inside a checkpoint write (after the
temporary file is written, before it is renamed into place) instead of hoping a random
kill lands there. Unset, a failpoint costs one dictionary lookup.
"""

from __future__ import annotations

import os
import signal

_hits: dict[str, int] = {}


def failpoint(name: str) -> None:
    spec = os.environ.get("ALDA_FAILPOINT")
    if not spec:
        return
    target, _, count = spec.partition(":")
    if target != name:
        return
    _hits[name] = _hits.get(name, 0) + 1
    if _hits[name] == int(count or 1):
        os.kill(os.getpid(), signal.SIGKILL)
