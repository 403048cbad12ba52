"""Neighbour search: periodic cell list (O(N)) and a brute-force O(N²) reference.

A pair ``(i, j)``, ``i < j``, is a candidate when the minimum-image distance of the centres is
below ``cutoff``. Two rods can touch only if their centres are closer than
``(l_i + l_j)/2 + d0 <= l_max + d0``, so ``cutoff = l_max + d0`` (plus a Verlet skin) finds every
contact.

Cell list: the box is cut into ``nbx = max(1, floor(Lx/cutoff))`` × ``nby`` bins, each at least
``cutoff`` wide, so every candidate pair lies in the same or in adjacent bins (periodically). The
cells are counting-sorted by bin (O(N), no cap on the number per bin) and gathered into bin order,
so that the cells of a bin are contiguous in memory. With >= 3 bins along both axes each bin is
paired with itself and 4 forward neighbours (half stencil), which visits every pair of adjacent
bins once. With fewer bins along an axis the periodic stencil wraps onto itself, so each bin is
paired with its *distinct* neighbour bins (offsets {-1, 0, 1} for >= 3 bins, {0, 1} for 2 bins,
{0} for 1 bin) and a pair is kept only from its lower index; either way each pair appears once.

Minimum image is unique (and the contact found is the only one) when ``L >= 2 cutoff``; with a
smaller box a pair is still reported once, for its minimum-image separation.
"""

from __future__ import annotations

import numba
import numpy as np

from .geometry import closest_offset, min_image_wrapped
from .state import Box

__all__ = ["bin_counts", "brute_force_pairs", "cell_list_pairs"]


def bin_counts(L: float, cutoff: float) -> int:
    """Number of bins ``max(1, floor(L / cutoff))`` along a side of length L."""
    if not cutoff > 0:
        raise ValueError(f"cutoff must be > 0, got {cutoff}")
    return max(1, int(np.floor(L / cutoff)))


@numba.njit(cache=True)
def _bin_index(v, L, nb):
    w = v - L * np.floor(v / L)
    k = int(w * nb / L)
    if k >= nb:
        k = nb - 1
    if k < 0:
        k = 0
    return k


@numba.njit(cache=True)
def _bin_sort(x, y, n, Lx, Ly, nbx, nby):
    """Counting sort of cells into bins (O(N), stable).

    Returns ``(start, order)``: bin ``b = by*nbx + bx`` holds the cells
    ``order[start[b]:start[b+1]]``.
    """
    nbins = nbx * nby
    start = np.zeros(nbins + 1, dtype=np.int64)
    cellof = np.empty(n, dtype=np.int64)
    for i in range(n):
        b = _bin_index(y[i], Ly, nby) * nbx + _bin_index(x[i], Lx, nbx)
        cellof[i] = b
        start[b + 1] += 1
    for b in range(nbins):
        start[b + 1] += start[b]
    fill = start[:nbins].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        b = cellof[i]
        order[fill[b]] = i
        fill[b] += 1
    return start, order


@numba.njit(cache=True)
def _stencil(nbx, nby):
    """Bin offsets to visit and whether they form a half stencil.

    With >= 3 bins along both axes, the half stencil (0,0), (1,0), (-1,1), (0,1), (1,1) visits
    every pair of neighbouring bins once. Otherwise all *distinct* offsets (per axis {-1,0,1},
    {0,1} or {0}) are visited and pairs are deduplicated by index order.
    """
    if nbx >= 3 and nby >= 3:
        offs = np.array([[0, 0], [1, 0], [-1, 1], [0, 1], [1, 1]], dtype=np.int64)
        return offs, True
    kx = 3 if nbx >= 3 else nbx
    ky = 3 if nby >= 3 else nby
    offs = np.empty((kx * ky, 2), dtype=np.int64)
    m = 0
    for oy in range(ky):
        for ox in range(kx):
            offs[m, 0] = ox - 1 if kx == 3 else ox
            offs[m, 1] = oy - 1 if ky == 3 else oy
            m += 1
    return offs, False


@numba.njit(cache=True)
def _grow(buf, need):
    new = np.empty(max(need, 2 * buf.size), dtype=buf.dtype)
    new[: buf.size] = buf
    return new


@numba.njit(cache=True)
def _sorted_pairs(
    x, y, ux, uy, half, Lx, Ly, nbx, nby, start, cutoff, d0, skin, segment_filter, pi, pj
):
    """Candidate pairs of cells stored in bin order (cells of bin b are ``start[b]..``).

    Positions must lie in ``[0, L)``. A pair ``(a, c)``, ``a < c``, is kept when its
    minimum-image centre distance is below ``cutoff``; with ``segment_filter`` also below
    ``half_a + half_c + d0 + skin`` and with axis distance below ``d0 + skin``. ``pi``/``pj`` are
    output buffers, grown if needed; returns ``(pi, pj, npairs)``.
    """
    offs, half_stencil = _stencil(nbx, nby)
    hx = 0.5 * Lx
    hy = 0.5 * Ly
    c2 = cutoff * cutoff
    seg_cut = d0 + skin
    seg2 = seg_cut * seg_cut
    npairs = 0
    for by in range(nby):
        for bx in range(nbx):
            b = by * nbx + bx
            for k in range(offs.shape[0]):
                cx = bx + offs[k, 0]
                cy = by + offs[k, 1]
                if cx < 0:
                    cx += nbx
                elif cx >= nbx:
                    cx -= nbx
                if cy < 0:
                    cy += nby
                elif cy >= nby:
                    cy -= nby
                b2 = cy * nbx + cx
                same = b2 == b
                for a in range(start[b], start[b + 1]):
                    xa = x[a]
                    ya = y[a]
                    lo = start[b2]
                    if same or not half_stencil:
                        lo = max(lo, a + 1)
                    for c in range(lo, start[b2 + 1]):
                        dx = min_image_wrapped(xa - x[c], Lx, hx)
                        dy = min_image_wrapped(ya - y[c], Ly, hy)
                        d2 = dx * dx + dy * dy
                        if d2 >= c2:
                            continue
                        if segment_filter:
                            cc = half[a] + half[c] + seg_cut
                            if d2 >= cc * cc:
                                continue
                            r2 = closest_offset(
                                dx, dy, ux[a], uy[a], half[a], ux[c], uy[c], half[c]
                            )[4]
                            if r2 >= seg2:
                                continue
                        if npairs >= pi.size:
                            pi = _grow(pi, npairs + 1)
                            pj = _grow(pj, npairs + 1)
                        if a < c:
                            pi[npairs] = a
                            pj[npairs] = c
                        else:
                            pi[npairs] = c
                            pj[npairs] = a
                        npairs += 1
    return pi, pj, npairs


@numba.njit(cache=True)
def _wrap_into(v, L):
    out = np.empty(v.size)
    for i in range(v.size):
        w = v[i]
        if w < 0.0 or w >= L:
            w -= L * np.floor(w / L)
            if w >= L:
                w = 0.0
        out[i] = w
    return out


@numba.njit(cache=True)
def _pairs(x, y, theta, length, n, Lx, Ly, cutoff, d0, skin, segment_filter, pi, pj):
    """Candidate pairs ``i < j`` in the original cell order (see :func:`_sorted_pairs`)."""
    nbx = max(1, int(np.floor(Lx / cutoff)))
    nby = max(1, int(np.floor(Ly / cutoff)))
    xw = _wrap_into(x[:n], Lx)
    yw = _wrap_into(y[:n], Ly)
    start, order = _bin_sort(xw, yw, n, Lx, Ly, nbx, nby)
    xs = np.empty(n)
    ys = np.empty(n)
    ux = np.empty(n)
    uy = np.empty(n)
    half = np.empty(n)
    for a in range(n):
        i = order[a]
        xs[a] = xw[i]
        ys[a] = yw[i]
        ux[a] = np.cos(theta[i])
        uy[a] = np.sin(theta[i])
        half[a] = 0.5 * length[i]
    pi, pj, m = _sorted_pairs(
        xs, ys, ux, uy, half, Lx, Ly, nbx, nby, start, cutoff, d0, skin, segment_filter, pi, pj
    )
    for k in range(m):
        i = order[pi[k]]
        j = order[pj[k]]
        if i < j:
            pi[k] = i
            pj[k] = j
        else:
            pi[k] = j
            pj[k] = i
    return pi, pj, m


def cell_list_pairs(x, y, box: Box, cutoff: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``i < j`` with minimum-image centre distance ``< cutoff`` (periodic cell list, O(N)).

    Parameters
    ----------
    x, y : array_like, shape (n,)
        Centres (µm); need not be wrapped into the box.
    box : Box
        Periodic box (µm).
    cutoff : float
        Centre-distance cutoff (µm), e.g. ``l_max + d0`` (+ skin).

    Returns
    -------
    i, j : ndarray of int64, shape (npairs,)
        Each pair once, ``i < j``, in cell-list order (not sorted).
    """
    bin_counts(box.Lx, cutoff)  # validates cutoff
    x = np.ascontiguousarray(x, np.float64)
    y = np.ascontiguousarray(y, np.float64)
    n = x.size
    pi = np.empty(max(16, 8 * n), np.int64)
    pj = np.empty_like(pi)
    dummy = np.zeros(n)
    pi, pj, m = _pairs(
        x, y, dummy, dummy, n, box.Lx, box.Ly, float(cutoff), 0.0, 0.0, False, pi, pj
    )
    return pi[:m].copy(), pj[:m].copy()


def brute_force_pairs(
    x, y, box: Box, cutoff: float, chunk: int = 2048
) -> tuple[np.ndarray, np.ndarray]:
    """O(N²) numpy reference of :func:`cell_list_pairs`; pairs sorted by (i, j)."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    n = x.size
    out_i, out_j = [], []
    for s in range(0, n, chunk):
        e = min(n, s + chunk)
        dx, dy = box.min_image(x[None, :] - x[s:e, None], y[None, :] - y[s:e, None])
        close = dx * dx + dy * dy < cutoff * cutoff
        ii, jj = np.nonzero(close)
        ii = ii + s
        keep = jj > ii
        out_i.append(ii[keep])
        out_j.append(jj[keep])
    if not out_i:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    i = np.concatenate(out_i).astype(np.int64)
    j = np.concatenate(out_j).astype(np.int64)
    o = np.lexsort((j, i))
    return i[o], j[o]
