"""Cell state (struct of arrays) and the periodic box.

The state is a struct of arrays with spare capacity, so that appending daughters is amortised
O(1) (capacity grows geometrically by :data:`GROWTH_FACTOR`) and a simulation step does not
reallocate.

Ownership ("donation") rule of the package: a function that takes a :class:`CellState` and returns
one (``relax``, ``grow``, ``divide``, ``CellState.remove`` ...) may reuse, i.e. overwrite, the
buffers of the state it was given, like a donated buffer in JAX. Do not use the input state after
the call; call :meth:`CellState.copy` first if you need to keep it.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

__all__ = ["Box", "CellState", "GROWTH_FACTOR"]

GROWTH_FACTOR = 1.5
"""Geometric growth factor of the buffers when the capacity is exceeded."""

_MIN_CAPACITY = 16


@dataclass(frozen=True)
class Box:
    """Periodic rectangle ``[0, Lx) × [0, Ly)`` (µm).

    Parameters
    ----------
    Lx, Ly : float
        Box side lengths (µm), > 0.
    """

    Lx: float
    Ly: float

    def __post_init__(self) -> None:
        for name in ("Lx", "Ly"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise TypeError(f"Box.{name} must be a real number, got {v!r}")
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"Box.{name} must be finite and > 0, got {v!r}")
            object.__setattr__(self, name, float(v))

    @property
    def area(self) -> float:
        """Box area ``Lx Ly`` (µm²)."""
        return self.Lx * self.Ly

    def wrap(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Map positions into ``[0, Lx) × [0, Ly)``.

        Returns new arrays (or floats): ``x - Lx floor(x/Lx)``; a value that rounds to ``Lx`` is
        mapped to 0.
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        xw = x - self.Lx * np.floor(x / self.Lx)
        yw = y - self.Ly * np.floor(y / self.Ly)
        xw = np.where(xw >= self.Lx, 0.0, xw)
        yw = np.where(yw >= self.Ly, 0.0, yw)
        return xw, yw

    def min_image(self, dx, dy) -> tuple[np.ndarray, np.ndarray]:
        """Minimum-image separation: ``dx - Lx round(dx/Lx)``, same for y.

        The result lies in ``[-Lx/2, Lx/2]``; ties at exactly half the box go either way.
        """
        dx = np.asarray(dx, dtype=np.float64)
        dy = np.asarray(dy, dtype=np.float64)
        return dx - self.Lx * np.rint(dx / self.Lx), dy - self.Ly * np.rint(dy / self.Ly)


class CellState:
    """Struct-of-arrays state of the rod-shaped cells.

    Live cells are the first ``n`` entries of every buffer; the views :attr:`x`, :attr:`y`,
    :attr:`theta`, :attr:`length`, :attr:`ready`, :attr:`id` expose them (writes to the views
    write the state).

    Attributes
    ----------
    x, y : ndarray of float64
        Centre (µm).
    theta : ndarray of float64
        Orientation (rad), axis direction ``u = (cos θ, sin θ)``. Not wrapped (a rod is symmetric
        under θ → θ + π; only cos, sin are used).
    length : ndarray of float64
        Cylinder length ``l`` (µm); the axis runs from ``r - (l/2) u`` to ``r + (l/2) u``.
    ready : ndarray of bool
        True once the cell reached ``l_max`` (it then stops growing and may divide).
    id : ndarray of int64
        Unique cell ids; a divided mother's id is retired and never reused.
    next_id : int
        The id the next new cell gets.
    """

    __slots__ = ("_x", "_y", "_theta", "_length", "_ready", "_id", "n", "next_id")

    def __init__(self, capacity: int = _MIN_CAPACITY) -> None:
        cap = max(int(capacity), 1)
        self._x = np.zeros(cap)
        self._y = np.zeros(cap)
        self._theta = np.zeros(cap)
        self._length = np.zeros(cap)
        self._ready = np.zeros(cap, dtype=np.bool_)
        self._id = np.zeros(cap, dtype=np.int64)
        self.n = 0
        self.next_id = 0

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(
        cls,
        x,
        y,
        theta,
        length,
        ready=None,
        ids=None,
        next_id: int | None = None,
        capacity: int | None = None,
    ) -> CellState:
        """Make a state from per-cell arrays (copied).

        Parameters
        ----------
        x, y, theta, length : array_like, shape (n,)
            Centres (µm), orientations (rad), cylinder lengths (µm, >= 0).
        ready : array_like of bool, optional
            Default all False.
        ids : array_like of int, optional
            Unique ids; default ``0 .. n-1``.
        next_id : int, optional
            Default ``max(ids) + 1`` (0 if empty).
        capacity : int, optional
            Initial buffer size; default ``max(16, 2 n)``.
        """
        x = np.ascontiguousarray(x, dtype=np.float64).ravel()
        n = x.size
        arrs = [np.ascontiguousarray(a, dtype=np.float64).ravel() for a in (y, theta, length)]
        if any(a.size != n for a in arrs):
            raise ValueError("x, y, theta, length must have the same size")
        ready = np.zeros(n, np.bool_) if ready is None else np.asarray(ready, np.bool_).ravel()
        ids = np.arange(n, dtype=np.int64) if ids is None else np.asarray(ids, np.int64).ravel()
        if ready.size != n or ids.size != n:
            raise ValueError("ready and ids must have the same size as x")
        if np.unique(ids).size != n:
            raise ValueError("cell ids must be unique")
        if not (np.all(np.isfinite(x)) and all(np.all(np.isfinite(a)) for a in arrs)):
            raise ValueError("cell coordinates must be finite")
        if np.any(arrs[2] < 0):
            raise ValueError("cell lengths must be >= 0")
        nid = (int(ids.max()) + 1 if n else 0) if next_id is None else int(next_id)
        if n and nid <= int(ids.max()):
            raise ValueError("next_id must exceed every id in use")
        st = cls(max(_MIN_CAPACITY, 2 * n) if capacity is None else max(int(capacity), n, 1))
        st.n = n
        st.next_id = nid
        st._x[:n] = x
        st._y[:n], st._theta[:n], st._length[:n] = arrs
        st._ready[:n] = ready
        st._id[:n] = ids
        return st

    def copy(self) -> CellState:
        """Independent copy (same capacity)."""
        st = CellState.__new__(CellState)
        for name in ("_x", "_y", "_theta", "_length", "_ready", "_id"):
            setattr(st, name, getattr(self, name).copy())
        st.n = self.n
        st.next_id = self.next_id
        return st

    # ------------------------------------------------------------------ views
    @property
    def capacity(self) -> int:
        """Buffer size (number of cells that fit without reallocation)."""
        return self._x.size

    @property
    def x(self) -> np.ndarray:
        return self._x[: self.n]

    @property
    def y(self) -> np.ndarray:
        return self._y[: self.n]

    @property
    def theta(self) -> np.ndarray:
        return self._theta[: self.n]

    @property
    def length(self) -> np.ndarray:
        return self._length[: self.n]

    @property
    def ready(self) -> np.ndarray:
        return self._ready[: self.n]

    @property
    def id(self) -> np.ndarray:
        return self._id[: self.n]

    def __len__(self) -> int:
        return self.n

    def __repr__(self) -> str:
        return f"CellState(n={self.n}, capacity={self.capacity}, next_id={self.next_id})"

    def to_dict(self) -> dict:
        """Copies of the live arrays and ``next_id`` (e.g. for checkpoints)."""
        return {
            "x": self.x.copy(),
            "y": self.y.copy(),
            "theta": self.theta.copy(),
            "length": self.length.copy(),
            "ready": self.ready.copy(),
            "id": self.id.copy(),
            "next_id": self.next_id,
        }

    def equals(self, other: CellState) -> bool:
        """Exact equality of the live parts and ``next_id``."""
        return (
            self.n == other.n
            and self.next_id == other.next_id
            and all(
                np.array_equal(getattr(self, k), getattr(other, k))
                for k in ("x", "y", "theta", "length", "ready", "id")
            )
        )

    # ------------------------------------------------------------------ mutation
    def reserve(self, capacity: int) -> None:
        """Ensure room for ``capacity`` cells; grows geometrically (amortised O(1) appends)."""
        if capacity <= self.capacity:
            return
        new = max(int(capacity), int(math.ceil(GROWTH_FACTOR * self.capacity)), _MIN_CAPACITY)
        n = self.n
        for name in ("_x", "_y", "_theta", "_length", "_ready", "_id"):
            old = getattr(self, name)
            buf = np.zeros(new, dtype=old.dtype)
            buf[:n] = old[:n]
            setattr(self, name, buf)

    def append(self, x, y, theta, length, ready=False) -> np.ndarray:
        """Append cells with fresh ids (in place); returns the new ids.

        Scalars or arrays of equal size; ``ready`` may be a scalar.
        """
        x = np.atleast_1d(np.asarray(x, np.float64))
        k = x.size
        n = self.n
        self.reserve(n + k)
        self._x[n : n + k] = x
        self._y[n : n + k] = y
        self._theta[n : n + k] = theta
        self._length[n : n + k] = length
        self._ready[n : n + k] = ready
        ids = np.arange(self.next_id, self.next_id + k, dtype=np.int64)
        self._id[n : n + k] = ids
        self.next_id += k
        self.n = n + k
        return ids

    def remove(self, which) -> CellState:
        """Remove cells (by boolean mask over the live cells or by indices), compacting in place.

        The order of the remaining cells is kept; their ids are unchanged. Returns ``self`` (the
        state is modified in place, following the donation rule).
        """
        which = np.asarray(which)
        if which.dtype == np.bool_:
            if which.size != self.n:
                raise ValueError("mask must have one entry per live cell")
            keep = ~which
        else:
            keep = np.ones(self.n, np.bool_)
            keep[which.astype(np.int64)] = False
        m = int(keep.sum())
        for name in ("_x", "_y", "_theta", "_length", "_ready", "_id"):
            buf = getattr(self, name)
            buf[:m] = buf[: self.n][keep]
        self.n = m
        return self
