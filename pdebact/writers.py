"""Where measurements go: CSV files written row by row, in-memory logs, atomic file writes.

Writers never change the state of a run; they only receive rows and arrays.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it to ``path`` atomically.

    A run killed while writing leaves either the previous file or none, never a truncated one.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write a text file atomically (temporary file, then rename)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _fmt(v: float) -> str:
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    return "nan" if math.isnan(v) else repr(v)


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
        self._fh.write(",".join(_fmt(row[c]) for c in self.columns) + "\n")
        self._fh.flush()

    def close(self) -> None:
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
