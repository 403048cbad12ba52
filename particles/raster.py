"""Rasterise the union of the cells' shapes on a fine periodic pixel grid (covered area).

A pixel is covered when its centre lies within ``d0/2`` of a cell's axis segment, i.e. inside the
spherocylinder. The covered area is the number of covered pixels times the pixel area. Its error
is bounded by the area of the band of width ``h/√2`` (half a pixel diagonal) around the outline, so
it shrinks linearly with the pixel size ``h`` (the paper's observables use ``h <= d0/4``; a test
checks the bound against the exact area π r0² + 2 r0 l of isolated capsules).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def _raster_kernel(x, y, theta, length, d0, Lx, Ly, nx, ny, out):
    hx = Lx / nx
    hy = Ly / ny
    r0 = 0.5 * d0
    r2 = r0 * r0
    for k in range(x.shape[0]):
        ux = math.cos(theta[k])
        uy = math.sin(theta[k])
        a = 0.5 * length[k]
        ext_x = abs(ux) * a + r0
        ext_y = abs(uy) * a + r0
        i0 = int(math.floor((x[k] - ext_x) / hx - 0.5))
        i1 = int(math.ceil((x[k] + ext_x) / hx - 0.5))
        j0 = int(math.floor((y[k] - ext_y) / hy - 0.5))
        j1 = int(math.ceil((y[k] + ext_y) / hy - 0.5))
        for j in range(j0, j1 + 1):
            py = (j + 0.5) * hy - y[k]
            jj = j % ny
            for i in range(i0, i1 + 1):
                px = (i + 0.5) * hx - x[k]
                s = px * ux + py * uy
                if s > a:
                    s = a
                elif s < -a:
                    s = -a
                dx = px - s * ux
                dy = py - s * uy
                if dx * dx + dy * dy <= r2:
                    out[jj, i % nx] = True


def coverage(x, y, theta, length, d0: float, Lx: float, Ly: float, h: float) -> np.ndarray:
    """Boolean pixel mask (shape ``(ny, nx)``) of the union of the cells, periodic box.

    Parameters
    ----------
    x, y, theta, length : array_like
        Cell centres (µm), orientations (rad) and cylinder lengths (µm).
    d0 : float
        Cell diameter (µm).
    Lx, Ly : float
        Box size (µm).
    h : float
        Largest allowed pixel size (µm); the grid has ``ceil(L/h)`` pixels per axis.
    """
    nx, ny = int(math.ceil(Lx / h)), int(math.ceil(Ly / h))
    out = np.zeros((ny, nx), dtype=np.bool_)
    args = [np.ascontiguousarray(a, dtype=np.float64) for a in (x, y, theta, length)]
    _raster_kernel(*args, float(d0), float(Lx), float(Ly), nx, ny, out)
    return out


def coverage_reference(x, y, theta, length, d0: float, Lx: float, Ly: float, h: float):
    """Plain numpy version of `coverage` (every pixel against every cell, minimum image)."""
    nx, ny = int(math.ceil(Lx / h)), int(math.ceil(Ly / h))
    px = (np.arange(nx) + 0.5) * (Lx / nx)
    py = (np.arange(ny) + 0.5) * (Ly / ny)
    gx, gy = np.meshgrid(px, py)
    out = np.zeros((ny, nx), dtype=bool)
    for xk, yk, tk, lk in zip(x, y, theta, length, strict=True):
        dx = gx - xk
        dy = gy - yk
        dx -= Lx * np.round(dx / Lx)
        dy -= Ly * np.round(dy / Ly)
        ux, uy = np.cos(tk), np.sin(tk)
        s = np.clip(dx * ux + dy * uy, -lk / 2, lk / 2)
        out |= (dx - s * ux) ** 2 + (dy - s * uy) ** 2 <= (d0 / 2) ** 2
    return out


def covered_area(x, y, theta, length, d0: float, Lx: float, Ly: float, h: float) -> float:
    """Area (µm²) of the union of the cells, rasterised with pixels no larger than ``h``."""
    mask = coverage(x, y, theta, length, d0, Lx, Ly, h)
    ny, nx = mask.shape
    return float(mask.sum()) * (Lx / nx) * (Ly / ny)
