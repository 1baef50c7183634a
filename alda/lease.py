"""Leases: the right of one live process to one thing on a (possibly shared) filesystem.

A lease is a small JSON file (host, pid, start time, a token, a heartbeat that a thread
refreshes). It is stale when its process is gone (same host) or its heartbeat is older
than LEASE_TIMEOUT_S (any host, for filesystems shared between machines). The sweep
leases each grid point (`ROOT/.leases/NAME.json`) and every run holds its run
directory's lock (`RUN/run.lock`, alda/rundir.py), so two processes never write one run.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import threading
import time
import uuid
from pathlib import Path
from typing import Any

LEASE_TIMEOUT_S = 120.0  # a lease whose heartbeat is older than this is stale
HEARTBEAT_S = 15.0


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class Lease:
    """A held lease file; `acquire` returns None while another live process holds it."""

    def __init__(self, path: Path):
        self.path, self.token = path, uuid.uuid4().hex
        self.since = time.time()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _record(self) -> bytes:
        return json.dumps({"host": socket.gethostname(), "pid": os.getpid(),
                           "token": self.token, "since": self.since,
                           "heartbeat": time.time()}).encode()

    @staticmethod
    def holder(path: Path) -> dict[str, Any] | None:
        """The live holder of a lease file, or None when absent or stale."""
        try:
            held = json.loads(path.read_text())
            pid = int(held["pid"])
        except (OSError, ValueError, KeyError, TypeError):
            return None
        if held.get("host") == socket.gethostname() and not pid_alive(pid):
            return None
        if time.time() - float(held.get("heartbeat", 0)) > LEASE_TIMEOUT_S:
            return None
        return held

    @classmethod
    def acquire(cls, path: Path, same_process: bool = False) -> Lease | None:
        """Take the lease at `path`, or None while another live process holds it.
        `same_process`: a lease this very process holds is taken over (an earlier object
        of this process that never released it, e.g. a Trainer built and dropped)."""
        lease = cls(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            held = cls.holder(path)
            mine = held is not None and same_process and held.get("pid") == os.getpid() \
                and held.get("host") == socket.gethostname()
            if held is not None and not mine:
                return None
            lease._write()  # replace the stale one
        else:
            with os.fdopen(fd, "wb") as f:
                f.write(lease._record())
        time.sleep(0.05)  # two takers of one stale lease: the last writer keeps it
        try:
            if json.loads(path.read_text()).get("token") != lease.token:
                return None
        except (OSError, ValueError):
            return None
        lease._thread = threading.Thread(target=lease._beat, daemon=True)
        lease._thread.start()
        return lease

    def _write(self) -> None:
        tmp = self.path.with_name(self.path.name + f".{self.token}.tmp")
        tmp.write_bytes(self._record())
        os.replace(tmp, self.path)

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            with contextlib.suppress(OSError, ValueError):
                if json.loads(self.path.read_text()).get("token") != self.token:
                    return  # taken over: stop refreshing someone else's lease
                self._write()

    def release(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError, ValueError):
            if json.loads(self.path.read_text()).get("token") == self.token:
                self.path.unlink()


def describe_holder(held: dict[str, Any]) -> str:
    """'host H, pid P, since YYYY-mm-dd HH:MM:SS' of a lease's holder."""
    since = held.get("since", held.get("heartbeat"))
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(float(since))) if since else "?"
    return f"host {held.get('host', '?')}, pid {held.get('pid', '?')}, since {when}"
