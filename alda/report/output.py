"""Writing into `alda report`'s folder: every file goes through a temporary file renamed
into place (`write_atomic`), so a full disk leaves no 0-byte or half-written file and a file
of an earlier report stays whole; a failed write is one AldaError naming the folder and what
to do (`output_error`).
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from alda.errors import AldaError


def write_atomic(path: Path, write: Callable[[Path], Any]) -> None:
    """`write(tmp)` a temporary file beside `path`, then rename it to `path` (atomic on one
    file system): a write that fails (a full disk) leaves no 0-byte or half-written file,
    and a `path` that was there stays as it was. An OSError becomes one AldaError naming
    the output folder."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise output_error(path.parent, exc, path) from None
        raise


def output_error(out: Path, exc: OSError, path: Path | None = None) -> AldaError:
    """A failed write into the report's folder `out` as one line saying what to do."""
    at = f" (writing {path.name})" if path is not None else ""
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        why = "the disk is full; free some space or give an --out on another disk"
    elif exc.errno == errno.EROFS:
        why = "it is on a read-only file system; give an --out in a writable place"
    else:
        why = f"{exc.strerror or exc}; give an --out in a writable place"
    return AldaError(f"cannot write the report into {out}{at}: {why} (no half-written file "
                     "is left there; files it already held may be of an earlier report)")


def write_text(path: Path, text: str) -> None:
    """`text` to `path` through `write_atomic`."""
    write_atomic(path, lambda tmp: tmp.write_text(text, newline=""))
