r"""Coupling of cells to a regular periodic grid (cloud-in-cell / bilinear weights).

The grid has ``nx × ny`` cells of size ``dx = Lx/nx``, ``dy = Ly/ny`` over the box, cell-centred
(centre of cell (i, j) at ``((i + 1/2) dx, (j + 1/2) dy)``). Field arrays are flat in x-fastest
order, ``index = j nx + i`` (FiPy ``Grid2D`` order; ``field.reshape(ny, nx)[j, i]``).

A point (x, y) has ``ξ = x/dx - 1/2``, ``i0 = floor(ξ)``, ``wx = ξ - i0`` and likewise in y; it
couples to the four cells ``(i0, j0), (i0+1, j0), (i0, j0+1), (i0+1, j0+1)`` (indices periodic)
with weights ``(1-wx)(1-wy), wx(1-wy), (1-wx)wy, wx wy``, which are >= 0 and sum to 1.

``deposit`` spreads weights with these coefficients and divides by the cell area, so
``Σ density · dx dy = Σ weights`` (to round-off). ``interpolate`` gathers with the same
coefficients, so it is the adjoint of deposit:
``Σ_i w_i interpolate(f)(r_i) = Σ_cells f · deposit(w) · dx dy``.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "bilinear_weights",
    "deposit",
    "deposit_reference",
    "interpolate",
    "interpolate_reference",
]


def _check(nx, ny, Lx, Ly):
    nx, ny = int(nx), int(ny)
    if nx < 1 or ny < 1:
        raise ValueError(f"grid must have nx, ny >= 1, got {nx} x {ny}")
    if not (Lx > 0 and Ly > 0):
        raise ValueError(f"box sides must be > 0, got {Lx} x {Ly}")
    return nx, ny, float(Lx), float(Ly)


@numba.njit(cache=True, inline="always")
def _axis(v, h, nb):
    xi = v / h - 0.5
    f = np.floor(xi)
    w = xi - f
    i0 = int(f) % nb
    if i0 < 0:
        i0 += nb
    i1 = i0 + 1
    if i1 == nb:
        i1 = 0
    return i0, i1, w


@numba.njit(cache=True)
def _deposit_kernel(x, y, wts, nx, ny, Lx, Ly, out):
    hx = Lx / nx
    hy = Ly / ny
    for k in range(x.size):
        i0, i1, wx = _axis(x[k], hx, nx)
        j0, j1, wy = _axis(y[k], hy, ny)
        w = wts[k]
        a = w * (1.0 - wy)
        b = w * wy
        out[j0 * nx + i0] += a * (1.0 - wx)
        out[j0 * nx + i1] += a * wx
        out[j1 * nx + i0] += b * (1.0 - wx)
        out[j1 * nx + i1] += b * wx
    inv = 1.0 / (hx * hy)
    for c in range(out.size):
        out[c] *= inv


@numba.njit(cache=True)
def _interp_kernel(field, x, y, nx, ny, Lx, Ly, out):
    hx = Lx / nx
    hy = Ly / ny
    for k in range(x.size):
        i0, i1, wx = _axis(x[k], hx, nx)
        j0, j1, wy = _axis(y[k], hy, ny)
        lo = (1.0 - wx) * field[j0 * nx + i0] + wx * field[j0 * nx + i1]
        hi = (1.0 - wx) * field[j1 * nx + i0] + wx * field[j1 * nx + i1]
        out[k] = (1.0 - wy) * lo + wy * hi


def deposit(x, y, weights, nx: int, ny: int, Lx: float, Ly: float) -> np.ndarray:
    """Deposit per-cell weights onto the grid as a density (numba kernel).

    Parameters
    ----------
    x, y : array_like, shape (n,)
        Positions (µm); any real values (periodic).
    weights : float or array_like, shape (n,)
        Quantity carried by each cell (e.g. its area in µm², or ``A_i f(c_i)``).
    nx, ny : int
        Grid cells along x and y.
    Lx, Ly : float
        Box sides (µm).

    Returns
    -------
    density : ndarray, shape (nx*ny,)
        Weight per unit area (weight/µm²), flat x-fastest (``index = j nx + i``);
        ``density.sum() * dx * dy == sum(weights)`` to round-off.
    """
    nx, ny, Lx, Ly = _check(nx, ny, Lx, Ly)
    x = np.ascontiguousarray(x, np.float64).ravel()
    y = np.ascontiguousarray(y, np.float64).ravel()
    w = np.ascontiguousarray(np.broadcast_to(np.asarray(weights, np.float64), x.shape))
    out = np.zeros(nx * ny)
    _deposit_kernel(x, y, w, nx, ny, Lx, Ly, out)
    return out


def interpolate(field, x, y, nx: int, ny: int, Lx: float, Ly: float) -> np.ndarray:
    """Bilinear interpolation of a cell-centred periodic field at positions (numba kernel).

    Parameters
    ----------
    field : array_like, shape (nx*ny,) or (ny, nx)
        Cell values, x-fastest.
    x, y : array_like, shape (n,)
        Positions (µm).
    nx, ny, Lx, Ly
        Grid and box as in :func:`deposit`.

    Returns
    -------
    values : ndarray, shape (n,)
    """
    nx, ny, Lx, Ly = _check(nx, ny, Lx, Ly)
    f = np.ascontiguousarray(field, np.float64).ravel()
    if f.size != nx * ny:
        raise ValueError(f"field has {f.size} values, grid has {nx * ny}")
    x = np.ascontiguousarray(x, np.float64).ravel()
    y = np.ascontiguousarray(y, np.float64).ravel()
    out = np.empty(x.size)
    _interp_kernel(f, x, y, nx, ny, Lx, Ly, out)
    return out


def bilinear_weights(x, y, nx: int, ny: int, Lx: float, Ly: float) -> tuple[np.ndarray, np.ndarray]:
    """Flat cell indices and weights of the 4 grid cells each point couples to (numpy).

    Returns
    -------
    index : ndarray of int64, shape (n, 4)
        ``j nx + i`` of the cells ``(i0, j0), (i1, j0), (i0, j1), (i1, j1)``.
    weight : ndarray of float64, shape (n, 4)
        The bilinear weights (rows sum to 1). E.g. a sparse deposit matrix is
        ``W[index, point] = weight / (dx dy)``.
    """
    nx, ny, Lx, Ly = _check(nx, ny, Lx, Ly)
    x = np.asarray(x, np.float64).ravel()
    y = np.asarray(y, np.float64).ravel()
    xi = x / (Lx / nx) - 0.5
    yi = y / (Ly / ny) - 0.5
    fx, fy = np.floor(xi), np.floor(yi)
    wx, wy = xi - fx, yi - fy
    i0 = np.mod(fx.astype(np.int64), nx)
    j0 = np.mod(fy.astype(np.int64), ny)
    i1 = (i0 + 1) % nx
    j1 = (j0 + 1) % ny
    index = np.stack([j0 * nx + i0, j0 * nx + i1, j1 * nx + i0, j1 * nx + i1], axis=1)
    weight = np.stack([(1 - wx) * (1 - wy), wx * (1 - wy), (1 - wx) * wy, wx * wy], axis=1)
    return index, weight


def deposit_reference(x, y, weights, nx: int, ny: int, Lx: float, Ly: float) -> np.ndarray:
    """Plain numpy reference of :func:`deposit` (``np.add.at``)."""
    nx, ny, Lx, Ly = _check(nx, ny, Lx, Ly)
    index, weight = bilinear_weights(x, y, nx, ny, Lx, Ly)
    w = np.broadcast_to(np.asarray(weights, np.float64), (index.shape[0],))
    out = np.zeros(nx * ny)
    np.add.at(out, index.ravel(), (weight * w[:, None]).ravel())
    return out / ((Lx / nx) * (Ly / ny))


def interpolate_reference(field, x, y, nx: int, ny: int, Lx: float, Ly: float) -> np.ndarray:
    """Plain numpy reference of :func:`interpolate`."""
    nx, ny, Lx, Ly = _check(nx, ny, Lx, Ly)
    f = np.asarray(field, np.float64).ravel()
    index, weight = bilinear_weights(x, y, nx, ny, Lx, Ly)
    return np.sum(f[index] * weight, axis=1)
