"""Leases: the right of one live process to one thing on a (possibly shared) filesystem.

A lease is a small JSON file (host, pid, start time, a token, a heartbeat that a thread
refreshes). It is stale when its process is gone (same host) or its heartbeat is older
than LEASE_TIMEOUT_S (any host, for filesystems shared between machines). The sweep
leases each grid point (`ROOT/.leases/NAME.json`) and every run holds its run
directory's lock (`RUN/run.lock`, alda/run/directory.py), so two processes never write one run.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import socket
import threading
import time
import uuid
from pathlib import Path
from typing import Any

from alda.errors import AldaError


def _seconds_from_env(name: str, default: float) -> float:
    """A number of seconds > 0 from the environment variable `name`, else `default` (a
    value that is no such number is ignored: a lease must never go stale at once)."""
    try:
        value = float(os.environ.get(name, ""))
    except ValueError:
        return default
    return value if math.isfinite(value) and value > 0 else default


# A lease whose heartbeat is older than LEASE_TIMEOUT_S is stale; its holder refreshes it
# every HEARTBEAT_S. ALDA_LEASE_TIMEOUT_S shortens the timeout (tests that lose a node
# of a cluster; a cluster whose nodes come back quickly), the heartbeat following it.
LEASE_TIMEOUT_S = _seconds_from_env("ALDA_LEASE_TIMEOUT_S", 120.0)
HEARTBEAT_S = min(15.0, LEASE_TIMEOUT_S / 8)
FUTURE_S = 86400.0  # a heartbeat further ahead of this clock than this is not a time
PID_MAX = 2**31 - 1  # no system gives a process a larger id


class LeaseWriteError(AldaError):
    """The lease file cannot be written (a read-only filesystem, a full disk, ...);
    `why` says which, for the caller to name what it was for."""

    def __init__(self, path: Path, exc: OSError):
        if exc.errno == errno.EROFS:
            why = "the filesystem is read-only"
        elif exc.errno in (errno.ENOSPC, errno.EDQUOT):
            why = "the disk is full"
        else:
            why = exc.strerror or str(exc)
        self.path, self.errno, self.why = path, exc.errno, why
        super().__init__(f"cannot write {path} in {path.parent}: {why}")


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
        """The live holder of a lease file, or None when absent, stale or damaged."""
        return Lease.inspect(path)[0]

    @staticmethod
    def inspect(path: Path) -> tuple[dict[str, Any] | None, str | None]:
        """(the live holder, None), (None, None) when the lease is absent or stale, or
        (None, why) when the file is damaged: not a lease's JSON, or holding values no
        live lease has (a pid that is no process id, a heartbeat that is not a time or
        lies far in the future). A damaged lease would otherwise hold forever: it is
        stale."""
        try:
            text = path.read_text()
        except FileNotFoundError:
            return None, None
        except (OSError, UnicodeDecodeError) as exc:
            return None, f"it cannot be read ({getattr(exc, 'strerror', None) or exc})"
        try:
            held = json.loads(text)
        except ValueError:
            return None, ("it is empty" if not text.strip() else "it is not JSON")
        why = _damage(held)
        if why is not None:
            return None, why
        if held["host"] == socket.gethostname() and not pid_alive(held["pid"]):
            return None, None
        if time.time() - held["heartbeat"] > LEASE_TIMEOUT_S:
            return None, None
        return held, None

    @classmethod
    def acquire(cls, path: Path, same_process: bool = False) -> Lease | None:
        """Take the lease at `path`, or None while another live process holds it.
        `same_process`: a lease this very process holds is taken over (an earlier object
        of this process that never released it, e.g. a Trainer built and dropped)."""
        lease = cls(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            held, damage = cls.inspect(path)
            mine = held is not None and same_process and held.get("pid") == os.getpid() \
                and held.get("host") == socket.gethostname()
            if held is not None and not mine:
                return None
            if damage is not None:
                print(f"alda: warning: {path} is damaged ({damage}); taking it over as a "
                      "stale lock", flush=True)
            try:
                lease._write()  # replace the stale one
            except OSError as exc:
                raise LeaseWriteError(path, exc) from None
        except OSError as exc:
            raise LeaseWriteError(path, exc) from None
        else:
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(lease._record())
            except OSError as exc:  # a full disk: no empty lock left behind
                with contextlib.suppress(OSError):
                    path.unlink()
                raise LeaseWriteError(path, exc) from None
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
        try:
            tmp.write_bytes(self._record())
            os.replace(tmp, self.path)
        except OSError:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            with contextlib.suppress(OSError, ValueError):
                if json.loads(self.path.read_text()).get("token") != self.token:
                    return  # taken over: stop refreshing someone else's lease
                self._write()

    def release(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=10)  # a beat in progress would write the file back
        with contextlib.suppress(OSError, ValueError):
            if json.loads(self.path.read_text()).get("token") == self.token:
                self.path.unlink()


def _damage(held: Any) -> str | None:
    """Why a parsed lease file cannot be a live lease's, or None."""
    if not isinstance(held, dict):
        return f"it holds a JSON {type(held).__name__}, not a lease"
    pid, beat = held.get("pid"), held.get("heartbeat")
    if not isinstance(held.get("host"), str):
        return f"its host is {held.get('host')!r}, not a host name"
    if isinstance(pid, bool) or not isinstance(pid, int) or not 0 < pid <= PID_MAX:
        return f"its pid is {pid!r}, not a process id"
    if isinstance(beat, bool) or not isinstance(beat, (int, float)) or \
            not math.isfinite(beat):
        return f"its heartbeat is {beat!r}, not a time"
    if beat > time.time() + FUTURE_S:
        return f"its heartbeat {beat!r} lies in the future"
    return None


def describe_holder(held: dict[str, Any]) -> str:
    """'host H, pid P, since YYYY-mm-dd HH:MM:SS' of a lease's holder."""
    since = held.get("since", held.get("heartbeat"))
    try:
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(float(since)))
    except (TypeError, ValueError, OverflowError, OSError):
        when = "?"
    return f"host {held.get('host', '?')}, pid {held.get('pid', '?')}, since {when}"
