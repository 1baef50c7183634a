"""Metrics to CSV and TensorBoard, a progress line with steps, steps/s and ETA, and the
check that an output path can be written (`check_output`)."""

from __future__ import annotations

import csv
import errno
import io
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from alda.errors import AldaError, resume_command


@dataclass
class DamagedRow:
    """A line of a CSV log that is not a whole row: `known` holds the fields of it that
    were written whole (those a comma followed), `after` the step of the whole row
    before it (0 for none), `why` what is wrong with it."""

    line: int
    why: str
    known: dict[str, str]
    after: int

    def step(self) -> int | None:
        """The step the row was logged at, where that field is whole."""
        return _step_of(self.known.get("step"))

    def where(self) -> str:
        """Which row it is, for a message: its step, or the whole row it follows."""
        step = self.step()
        return f"the row of step {step}" if step is not None else f"a row after step {self.after}"


def _step_of(value: Any) -> int | None:
    try:
        step = float(value)
    except (TypeError, ValueError):
        return None
    return int(step) if math.isfinite(step) and step >= 0 else None


class CSVLog:
    """Append-only CSV whose header grows when new columns appear (the file is then
    rewritten once with the wider header, so no row is lost).

    An existing file is read row by row against its header: a row with another number
    of fields than the header, a step that is not a number, or a last row without its
    newline (a write cut off: a killed process, a truncated copy) is not kept in `rows`
    but listed in `damaged`; the file is rewritten without them before anything is
    appended, so the next row starts on its own line."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.fields: list[str] = []
        self.rows: list[dict[str, Any]] = []
        self.damaged: list[DamagedRow] = []
        if self.path.exists():  # resume: keep what is there
            self._read()

    def _read(self) -> None:
        with open(self.path, newline="", errors="replace") as f:
            text = f.read()
        try:
            lines = list(csv.reader(io.StringIO(text)))
        except csv.Error as exc:
            raise AldaError(f"{self.path} cannot be read as CSV ({exc}); it is the run's "
                            "log: restore it, or move it aside to start it afresh") from None
        whole = text.endswith(("\n", "\r"))
        header = next((i for i, line in enumerate(lines) if line), None)
        if header is None:
            return
        if header == len(lines) - 1 and not whole:
            self.damaged.append(DamagedRow(header + 1, "the header line is cut off (no "
                                           "newline at the end of the file)", {}, 0))
            return
        self.fields = lines[header]
        last = 0
        for i in range(header + 1, len(lines)):
            values = lines[i]
            if not values:
                continue
            if i == len(lines) - 1 and not whole:
                why = (f"the last row is cut off ({len(values)} of {len(self.fields)} "
                       "fields, no newline at the end of the file)")
                known = dict(zip(self.fields, values[:-1]))
            elif len(values) != len(self.fields):
                why = (f"it has {len(values)} fields where the header has "
                       f"{len(self.fields)} (rows glued together, or cut)")
                known = dict(zip(self.fields[:1], values[:1] if len(values) > 1 else []))
            elif "step" in self.fields and _step_of(values[self.fields.index("step")]) is None:
                why = f"its step {values[self.fields.index('step')]!r} is not a step number"
                known = {}
            else:
                row = dict(zip(self.fields, values))
                self.rows.append(row)
                last = _step_of(row.get("step")) or last
                continue
            self.damaged.append(DamagedRow(i + 1, why, known, last))

    def truncate_after(self, step: int) -> None:
        """Drop rows logged after `step` (on resume from a checkpoint at `step`)."""
        self.keep(lambda r: int(float(r["step"])) <= step)

    def keep(self, wanted: Callable[[dict[str, Any]], bool]) -> None:
        """Keep only the rows for which `wanted(row)` holds (the file is rewritten, and
        without the damaged lines)."""
        kept = [r for r in self.rows if wanted(r)]
        if len(kept) != len(self.rows) or self.damaged:
            self.rows = kept
            self._rewrite()

    def _rewrite(self) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            if not self.fields:  # nothing left, not even a header: no file
                self.path.unlink(missing_ok=True)
            else:
                with open(tmp, "w", newline="") as f:
                    w = csv.DictWriter(f, fieldnames=self.fields, restval="")
                    w.writeheader()
                    w.writerows(self.rows)
                tmp.replace(self.path)
        except OSError as exc:
            tmp.unlink(missing_ok=True)  # the file as it was stays in place
            raise self._disk_full(exc) from None
        self.damaged = []

    def write(self, row: dict[str, Any]) -> None:
        row = {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}
        new = [k for k in row if k not in self.fields]
        fields = list(self.fields)
        self.rows.append(row)
        try:
            if new or self.damaged or not self.path.exists():
                self.fields += new
                self._rewrite()
            else:
                self._append(row)
        except BaseException:
            self.rows.pop()  # the row is not in the file: not in memory either
            self.fields = fields
            raise

    def _append(self, row: dict[str, Any]) -> None:
        size = self.path.stat().st_size
        try:
            with open(self.path, "a", newline="") as f:
                csv.DictWriter(f, fieldnames=self.fields, restval="").writerow(row)
        except OSError as exc:
            try:  # no half-written row at the end of the file
                os.truncate(self.path, size)
            except OSError:
                pass
            raise self._disk_full(exc) from None

    def _disk_full(self, exc: OSError) -> Exception:
        """A full disk as one AldaError naming the file and how to go on; any other write
        failure as it came."""
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
            return exc
        run = self.path.parent
        return AldaError(f"disk full while writing {self.path}: the run stopped and can be "
                         f"resumed from its last checkpoint once space is freed: "
                         f"{resume_command(run)}")


def check_output(path: str | Path, option: str, kind: str = "directory") -> Path:
    """Refuse, before any work, an output path that cannot be written: for
    kind="directory" a path that is (or lies under) a file; for kind="file" an existing
    directory or a path under a file; for both a place this process cannot write in.
    Nothing is created: the nearest existing folder is tried with a temporary file."""
    path = Path(path)
    if kind == "directory" and path.is_file():
        raise AldaError(f"{option} {path} is a file; give a directory (it is created if "
                        "missing)")
    if kind == "file" and path.is_dir():
        raise AldaError(f"{option} {path} is a directory; give a file path (e.g. "
                        f"{path / 'episode.mp4'})")
    parents = path.parents if kind == "file" or not path.exists() else [path, *path.parents]
    folder = next((p for p in parents if p.exists()), Path("."))
    if not folder.is_dir():
        raise AldaError(f"{option} {path}: {folder} is a file, not a directory")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise AldaError(f"{option} {path}: cannot write in {folder} "
                        f"({exc.strerror or exc}); give a writable place") from None
    return path


class TensorBoard:
    def __init__(self, directory: str | Path, enabled: bool = True):
        self.writer = None
        if enabled:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # tensorboard is a dependency; tolerate its absence anyway
                return
            self.writer = SummaryWriter(str(directory))

    def scalars(self, prefix: str, values: dict[str, float], step: int) -> None:
        if self.writer is None:
            return
        for k, v in values.items():
            if isinstance(v, (int, float)):
                self.writer.add_scalar(f"{prefix}/{k}", v, step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def format_duration(seconds: float) -> str:
    seconds = int(max(0, seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class Progress:
    """One line per report: `step 1200/5000 (24%) | 3.1 steps/s | ETA 20:25 | ...`."""

    def __init__(self, total: int, start: int = 0, stream=None):
        self.total, self.start_step = total, start
        self.t0 = time.time()
        self.stream = stream or sys.stdout

    def rate(self, step: int) -> float:
        return (step - self.start_step) / max(time.time() - self.t0, 1e-9)

    def report(self, step: int, extra: str = "") -> None:
        rate = self.rate(step)
        eta = (self.total - step) / rate if rate > 0 else float("nan")
        pct = 100.0 * step / max(self.total, 1)
        eta_s = format_duration(eta) if eta == eta else "--:--"
        line = (f"step {step}/{self.total} ({pct:.0f}%) | {rate:.2f} steps/s | "
                f"elapsed {format_duration(time.time() - self.t0)} | ETA {eta_s}")
        print(line + (f" | {extra}" if extra else ""), file=self.stream, flush=True)
