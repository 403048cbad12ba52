"""Where measurements go: CSV files written row by row, in-memory logs, atomic file writes.

Writers never change the state of a run; they only receive rows and arrays.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def fsync_dir(path: str | os.PathLike) -> None:
    """Flush a directory's entries (a rename into it) to disk; a no-op where not supported."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory file descriptors
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - file systems that refuse fsync on directories
        pass
    finally:
        os.close(fd)


def fsync_file(path: str | os.PathLike) -> None:
    """Flush a file's contents to disk."""
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success make it ``path``, durably.

    The caller writes the temporary file; then its contents are flushed to disk (fsync), it is
    renamed over ``path`` (atomic) and the directory entry is flushed too. A run killed, or a
    machine that loses power, while writing leaves either the previous file or the new one,
    never a truncated one; the temporary file is removed on failure. The one atomic-write
    helper of the package (`atomic_write_text`, the checkpoint, `pdebact.io.vtk`).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        fsync_file(tmp)
        os.replace(tmp, path)
        fsync_dir(path.parent)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write a text file atomically (temporary file, then rename)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def format_value(v: Any) -> str:
    """A value as this package writes it in CSV files and messages: numbers exactly (``repr`` of
    the float, ``nan``), integers and booleans (``true``/``false``) plainly, tables and lists
    TOML-like on one line (``{a = 1, b = [0.5, 2.0]}``), anything else as ``str``."""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return "nan" if math.isnan(v) else repr(v)
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{k} = {format_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(format_value(x) for x in v) + "]"
    return str(v)


def progress_bar(total: float, enabled: bool | None, desc: str, unit: str, initial: float = 0.0):
    """A tqdm progress bar on stderr; ``enabled=None``: only when stderr is a terminal.

    ``unit = "t"`` shows simulated time (``t=…/…``), any other unit a count of them.
    """
    from tqdm.auto import tqdm

    disable = (not sys.stderr.isatty()) if enabled is None else (not enabled)
    fmt = None
    if unit == "t":
        fmt = "{desc}: {percentage:3.0f}%|{bar}| t={n:.4g}/{total:.4g} [{elapsed}<{remaining}]"
    return tqdm(total=total, initial=initial, disable=disable, desc=desc, unit=unit, bar_format=fmt)


class CsvWriter:
    """Appends one row per sample to a CSV file and flushes it, so the file is always whole rows."""

    def __init__(self, path: str | os.PathLike, columns: Sequence[str], append: bool = False):
        self.path = Path(path)
        self.columns = tuple(columns)
        self._fh = open(self.path, "a" if append else "w", encoding="utf-8", newline="")
        if not append:
            self._fh.write(",".join(self.columns) + "\n")
            self._fh.flush()

    def write(self, row: dict[str, float]) -> None:
        self._fh.write(",".join(format_value(row[c]) for c in self.columns) + "\n")
        self._fh.flush()

    def sync(self) -> None:
        """Flush the rows written so far to disk (before a checkpoint that counts them)."""
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


class MemoryLog:
    """Keeps every row in memory; `arrays` gives one numpy array per column."""

    def __init__(self, columns: Sequence[str]) -> None:
        self.columns = tuple(columns)
        self.rows: list[dict[str, float]] = []

    def write(self, row: dict[str, float]) -> None:
        self.rows.append(dict(row))

    def arrays(self) -> dict[str, np.ndarray]:
        return {c: np.array([r[c] for r in self.rows], dtype=float) for c in self.columns}


def read_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read an ``observables.csv`` back into one float array per column."""
    data = np.genfromtxt(path, delimiter=",", names=True, dtype=float, ndmin=1)
    return {name: np.atleast_1d(data[name]).astype(float) for name in data.dtype.names}


class Every:
    """A writer's trigger: due at the first state it sees and then whenever ``t`` has passed a
    new whole multiple of ``interval`` (``interval = 0``: at every state it is offered).

    The run loop offers its writers the state at each output time only, so a trigger fires at
    the first output time at or past each multiple. ``last`` is the time it last fired; a
    resumed run sets it to the checkpoint's time (`Every.seen`).
    """

    def __init__(self, interval: float = 0.0) -> None:
        self.interval = float(interval)
        self.last: float | None = None

    def _index(self, t: float) -> int:
        return int(math.floor(t / self.interval + 1e-9))

    def due(self, t: float) -> bool:
        if self.last is None or self.interval <= 0.0:
            return True
        return self._index(t) > self._index(self.last)

    def seen(self, t: float) -> None:
        """Record that the state at ``t`` was written (or, on resume, had been)."""
        self.last = float(t)


class StateWriter:
    """A writer the run loop drives: ``write(view)`` when ``trigger.due(view.t)``.

    ``write`` reads the state (a model, or its gathered view) and never changes it; ``close``
    ends its files. Subclasses set ``trigger`` and implement `_write`.
    """

    trigger: Every

    def offer(self, view) -> None:
        """Write ``view`` if the trigger is due at its time."""
        if self.trigger.due(view.t):
            self._write(view)
            self.trigger.seen(view.t)

    def _write(self, view) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        """End the writer's files (nothing by default)."""


class PictureWriter(StateWriter):
    """``snapshots/NAME_KKKKK.png`` every ``interval`` of time: the view's own picture
    (``view.save_picture(path, title)``), K the index of the multiple of ``interval``."""

    def __init__(self, out_dir: Path, name: str, interval: float) -> None:
        self.folder, self.name = Path(out_dir) / "snapshots", name
        self.trigger = Every(interval)

    def _write(self, view) -> None:
        self.folder.mkdir(exist_ok=True)
        k = self.trigger._index(view.t)
        view.save_picture(self.folder / f"{self.name}_{k:05d}.png", title=self.name)
