"""Closest points of two rod axes (line segments) in a periodic box.

Rod ``i`` has axis ``P(s) = r_i + s u_i`` with ``s ∈ [-a, a]``, ``a = l_i/2``, ``u_i = (cos θ_i,
sin θ_i)``; rod ``j`` has ``Q(t) = r_j + t u_j``, ``t ∈ [-b, b]``. We minimise

    |P(s) - Q(t)|² = |d|² + s² + t² + 2 s p - 2 t q - 2 s t c,

with ``d = r_i - r_j`` (minimum image), ``c = u_i·u_j``, ``p = u_i·d``, ``q = u_j·d``. This is a
convex quadratic on the rectangle ``[-a, a] × [-b, b]``; the clamped-parameter algorithm of
Ericson (Real-Time Collision Detection, §5.1.9) finds its minimum:

1. ``s = clamp((c q - p)/(1 - c²), -a, a)`` (the unconstrained line-line solution for s),
2. ``t = q + s c`` (the best t for that s); if t lies outside ``[-b, b]`` clamp it and recompute
   ``s = clamp(t c - p, -a, a)`` (the best s for that t).

Parallel and antiparallel rods (``1 - c² <= PARALLEL_EPS``) have a whole segment of closest
points when their projections overlap. We then take the midpoint of the overlap of the projection
of j's axis on i's axis, so that two side-by-side parallel rods push each other without a spurious
torque; if the projections do not overlap (collinear or parallel rods one beyond the other) the
nearest ends are taken. Coincident rods give ``r = 0`` (the force module then chooses a
direction).

All routines return ``(s, t, dx, dy, r)``: the parameters along each axis (µm, in ``[-l/2, l/2]``),
the separation vector ``(dx, dy) = P(s) - Q(t)`` pointing from j to i (µm) and its length r.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "PARALLEL_EPS",
    "segment_closest",
    "segment_closest_many",
    "segment_closest_reference",
]

PARALLEL_EPS = 1e-12
"""Threshold on ``1 - (u_i·u_j)² = sin² Δθ`` below which rods are treated as parallel
(|Δθ| < 1e-6 rad). In that branch the returned distance exceeds the true minimum by at most
``2 (a + b) sqrt(PARALLEL_EPS)`` (rotating j by Δθ about its centre moves its points by at most
``b |Δθ|``); above it the generic formula loses ~1e-16 |d| / sin Δθ to round-off."""


@numba.njit(cache=True)
def closest_offset(dx0, dy0, uxi, uyi, ai, uxj, uyj, bj):
    """Core of :func:`segment_closest` for a given centre offset ``(dx0, dy0) = r_i - r_j``.

    Returns ``(s, t, dx, dy, r²)`` (the squared distance, so that callers can reject pairs
    before the square root).
    """
    c = uxi * uxj + uyi * uyj
    p = uxi * dx0 + uyi * dy0
    q = uxj * dx0 + uyj * dy0
    denom = 1.0 - c * c
    if denom > PARALLEL_EPS:
        s = min(max((c * q - p) / denom, -ai), ai)
    else:
        # parallel: projection of j's axis on i's axis is [m - bj, m + bj], m = -p
        m = -p
        lo = max(-ai, m - bj)
        hi = min(ai, m + bj)
        if lo <= hi:
            s = 0.5 * (lo + hi)
        elif m > 0.0:
            s = ai
        else:
            s = -ai
    # written with min/max and a select so that the clamping compiles without branches
    t = q + s * c
    tc = min(max(t, -bj), bj)
    s2 = min(max(tc * c - p, -ai), ai)
    s = s2 if tc != t else s
    t = tc
    dx = dx0 + s * uxi - t * uxj
    dy = dy0 + s * uyi - t * uyj
    return s, t, dx, dy, dx * dx + dy * dy


@numba.njit(cache=True, inline="always")
def min_image_wrapped(d, L, half_L):
    """Minimum image of a difference of two coordinates that both lie in ``[0, L)``."""
    if d > half_L:
        return d - L
    if d < -half_L:
        return d + L
    return d


@numba.njit(cache=True)
def segment_closest(xi, yi, uxi, uyi, ai, xj, yj, uxj, uyj, bj, Lx, Ly):
    """Closest points of two segments, periodic minimum image (numba, scalar).

    Parameters
    ----------
    xi, yi : float
        Centre of rod i (µm).
    uxi, uyi : float
        Unit axis of rod i.
    ai : float
        Half cylinder length ``l_i/2`` of rod i (µm).
    xj, yj, uxj, uyj, bj : float
        Same for rod j.
    Lx, Ly : float
        Periodic box (µm); the centre separation is taken in minimum image. Pass ``inf`` for no
        periodicity.

    Returns
    -------
    s, t : float
        Parameters of the closest points along i and j (µm), ``|s| <= ai``, ``|t| <= bj``.
    dx, dy : float
        ``P(s) - Q(t)``, pointing from j to i (µm).
    r : float
        Distance between the axes (µm).
    """
    dx0 = xi - xj
    dy0 = yi - yj
    if Lx < np.inf:
        dx0 -= Lx * np.floor(dx0 / Lx + 0.5)
    if Ly < np.inf:
        dy0 -= Ly * np.floor(dy0 / Ly + 0.5)
    s, t, dx, dy, r2 = closest_offset(dx0, dy0, uxi, uyi, ai, uxj, uyj, bj)
    r = np.sqrt(r2)
    return s, t, dx, dy, r


@numba.njit(cache=True)
def _segment_closest_many(xi, yi, thi, li, xj, yj, thj, lj, Lx, Ly, out):
    for k in range(xi.size):
        s, t, dx, dy, r = segment_closest(
            xi[k],
            yi[k],
            np.cos(thi[k]),
            np.sin(thi[k]),
            0.5 * li[k],
            xj[k],
            yj[k],
            np.cos(thj[k]),
            np.sin(thj[k]),
            0.5 * lj[k],
            Lx,
            Ly,
        )
        out[0, k] = s
        out[1, k] = t
        out[2, k] = dx
        out[3, k] = dy
        out[4, k] = r


def _prep(xi, yi, thi, li, xj, yj, thj, lj):
    arrs = np.broadcast_arrays(
        *(np.asarray(a, np.float64) for a in (xi, yi, thi, li, xj, yj, thj, lj))
    )
    return [np.ascontiguousarray(a.ravel()) for a in arrs], arrs[0].shape


def segment_closest_many(
    xi, yi, thi, li, xj, yj, thj, lj, Lx: float = np.inf, Ly: float = np.inf
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised :func:`segment_closest` over arrays of rod pairs (numba kernel).

    Parameters
    ----------
    xi, yi, thi, li : array_like
        Centre (µm), orientation (rad) and cylinder length (µm) of rods i (broadcast together).
    xj, yj, thj, lj : array_like
        Same for rods j.
    Lx, Ly : float
        Periodic box (µm); ``inf`` (default) for none.

    Returns
    -------
    s, t, dx, dy, r : ndarray
        See :func:`segment_closest`.
    """
    arrs, shape = _prep(xi, yi, thi, li, xj, yj, thj, lj)
    out = np.empty((5, arrs[0].size))
    _segment_closest_many(*arrs, float(Lx), float(Ly), out)
    return tuple(o.reshape(shape) for o in out)


def segment_closest_reference(
    xi, yi, thi, li, xj, yj, thj, lj, Lx: float = np.inf, Ly: float = np.inf
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Plain numpy reference of :func:`segment_closest_many` (same algorithm, vectorised)."""
    (xi, yi, thi, li, xj, yj, thj, lj), shape = _prep(xi, yi, thi, li, xj, yj, thj, lj)
    dx0 = xi - xj
    dy0 = yi - yj
    if np.isfinite(Lx):
        dx0 = dx0 - Lx * np.floor(dx0 / Lx + 0.5)
    if np.isfinite(Ly):
        dy0 = dy0 - Ly * np.floor(dy0 / Ly + 0.5)
    ux, uy, vx, vy = np.cos(thi), np.sin(thi), np.cos(thj), np.sin(thj)
    a, b = 0.5 * li, 0.5 * lj
    c = ux * vx + uy * vy
    p = ux * dx0 + uy * dy0
    q = vx * dx0 + vy * dy0
    denom = 1.0 - c * c
    par = ~(denom > PARALLEL_EPS)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_gen = np.clip((c * q - p) / np.where(par, 1.0, denom), -a, a)
    m = -p
    lo = np.maximum(-a, m - b)
    hi = np.minimum(a, m + b)
    s_par = np.where(lo <= hi, 0.5 * (lo + hi), np.where(m > 0, a, -a))
    s = np.where(par, s_par, s_gen)
    t = q + s * c
    t_cl = np.clip(t, -b, b)
    out = t_cl != t
    s = np.where(out, np.clip(t_cl * c - p, -a, a), s)
    t = t_cl
    dx = dx0 + s * ux - t * vx
    dy = dy0 + s * uy - t * vy
    r = np.sqrt(dx * dx + dy * dy)
    return tuple(o.reshape(shape) for o in (s, t, dx, dy, r))
