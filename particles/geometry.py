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

Line contact of nearly parallel rods
------------------------------------
For two nearly parallel rods side by side the closest points sit at one end of the overlap of
their projections and jump to the other end when the angle between them changes sign: the
torque of a contact placed there is discontinuous, and in a grown colony most cells sit on such a
switch (``particles.motion``). :func:`line_contact_point` moves the points of application to the
*load centroid of the line contact*: on the interval ``[lo, hi]`` of i's axis whose feet on j's
axis lie inside j, the signed distance from j's line is linear, ``g(s) = g0 + s σ`` with ``σ =
u_i × u_j = sin Δθ``, and the overlap along it is ``d0 - |g(s)|``; the centroid ``s_c`` of its
positive part (a trapezoid, or a triangle) is continuous in Δθ through 0, where it is the
midpoint of the overlap. The same on j's axis gives ``t_c``. The points returned are

    s* = s + w (s_c - s),   t* = t + w (t_c - t),
    w = min(1, h_line / h) · S((|σ| - W/3) / (2W/3)),

with ``h`` the closest-point overlap, ``h_line = min`` over the two sides of the deepest line
overlap (``w = 1`` when the closest points lie on the line contact, falling continuously to 0
when they leave it, e.g. at an end cap), ``W`` the width (``line_contact``, in |sin Δθ|) and
``S`` the smooth step from 1 (``|σ| <= W/3``) to 0 (``|σ| >= W``). Axes that cross inside the
interval (``h = d0``) keep the closest points. At ``W = 0`` the closest points are returned.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "PARALLEL_EPS",
    "line_contact_point",
    "line_contact_point_reference",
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


@numba.njit(cache=True, inline="always")
def _side_centroid(dx0, dy0, uxi, uyi, ai, uxj, uyj, bj, d0):
    """Load centroid ``s_c`` on rod i's axis of its line contact with rod j, and ``h_line``, the
    deepest overlap ``d0 - |g|`` on the interval (``-1``: no interval, or the axes cross in it).
    ``(dx0, dy0) = r_i - r_j`` (minimum image)."""
    c = uxi * uxj + uyi * uyj
    sg = uxi * uyj - uyi * uxj
    q = uxj * dx0 + uyj * dy0
    if abs(c) > PARALLEL_EPS:
        e1 = (-bj - q) / c
        e2 = (bj - q) / c
        lo = max(-ai, min(e1, e2))
        hi = min(ai, max(e1, e2))
    elif abs(q) <= bj:
        lo = -ai
        hi = ai
    else:
        return 0.0, -1.0
    if lo > hi:
        return 0.0, -1.0
    g0 = dx0 * uyj - dy0 * uxj
    glo = g0 + lo * sg
    ghi = g0 + hi * sg
    if glo * ghi < 0.0 or (glo == 0.0 and ghi == 0.0):
        return 0.0, -1.0
    hlo = d0 - abs(glo)
    hhi = d0 - abs(ghi)
    ln = hi - lo
    if hlo > 0.0 and hhi > 0.0:
        sc = lo + ln * (hlo + 2.0 * hhi) / (3.0 * (hlo + hhi))
    elif hlo > 0.0:
        sc = lo + ln * hlo / (3.0 * (hlo - hhi))
    elif hhi > 0.0:
        sc = hi - ln * hhi / (3.0 * (hhi - hlo))
    else:
        return 0.0, -1.0
    return sc, max(hlo, hhi)


@numba.njit(cache=True)
def line_contact_point(dx0, dy0, uxi, uyi, ai, uxj, uyj, bj, s, t, h, d0, width):
    """Points of application of a contact (module docstring, *Line contact*) (numba, scalar).

    Parameters
    ----------
    dx0, dy0 : float
        ``r_i - r_j`` (minimum image, µm).
    uxi, uyi, ai, uxj, uyj, bj : float
        Unit axes and half cylinder lengths (µm) of rods i and j.
    s, t : float
        Closest points (µm along each axis), of overlap ``h = d0 - r > 0`` (µm).
    d0 : float
        Diameter (µm).
    width : float
        ``W`` (|sin Δθ|): closest points from ``|sin Δθ| >= W`` on; ``0`` for closest points
        always.

    Returns
    -------
    s, t : float
        The points of application along each axis (µm).
    w : float
        The weight of the line-contact centroid, in ``[0, 1]``.
    """
    sg = abs(uxi * uyj - uyi * uxj)
    if sg >= width:
        return s, t, 0.0
    sc, hli = _side_centroid(dx0, dy0, uxi, uyi, ai, uxj, uyj, bj, d0)
    tc, hlj = _side_centroid(-dx0, -dy0, uxj, uyj, bj, uxi, uyi, ai, d0)
    w = min(hli, hlj) / h
    if not w > 0.0:
        return s, t, 0.0
    w = min(w, 1.0)
    lo = width / 3.0
    if sg > lo:
        z = (width - sg) / (width - lo)
        w *= z * z * (3.0 - 2.0 * z)
    return s + w * (sc - s), t + w * (tc - t), w


def _side_centroid_reference(dx0, dy0, ux, uy, a, vx, vy, b, d0):
    c = ux * vx + uy * vy
    sg = ux * vy - uy * vx
    q = vx * dx0 + vy * dy0
    gen = np.abs(c) > PARALLEL_EPS
    with np.errstate(divide="ignore", invalid="ignore"):
        e1 = np.where(gen, (-b - q) / np.where(gen, c, 1.0), -np.inf)
        e2 = np.where(gen, (b - q) / np.where(gen, c, 1.0), np.inf)
    lo = np.maximum(-a, np.minimum(e1, e2))
    hi = np.minimum(a, np.maximum(e1, e2))
    ok = np.where(gen, lo <= hi, np.abs(q) <= b)
    g0 = dx0 * vy - dy0 * vx
    glo, ghi = g0 + lo * sg, g0 + hi * sg
    ok &= ~((glo * ghi < 0) | ((glo == 0) & (ghi == 0)))
    hlo, hhi = d0 - np.abs(glo), d0 - np.abs(ghi)
    ln = hi - lo
    with np.errstate(divide="ignore", invalid="ignore"):
        trap = lo + ln * (hlo + 2 * hhi) / (3 * (hlo + hhi))
        tri_lo = lo + ln * hlo / (3 * (hlo - hhi))
        tri_hi = hi - ln * hhi / (3 * (hhi - hlo))
    sc = np.where((hlo > 0) & (hhi > 0), trap, np.where(hlo > 0, tri_lo, tri_hi))
    ok &= (hlo > 0) | (hhi > 0)
    return np.where(ok, sc, 0.0), np.where(ok, np.maximum(hlo, hhi), -1.0)


def line_contact_point_reference(dx0, dy0, ux, uy, a, vx, vy, b, s, t, h, d0, width):
    """Plain numpy reference of :func:`line_contact_point` (vectorised over pairs)."""
    sg = np.abs(ux * vy - uy * vx)
    sc, hli = _side_centroid_reference(dx0, dy0, ux, uy, a, vx, vy, b, d0)
    tc, hlj = _side_centroid_reference(-dx0, -dy0, vx, vy, b, ux, uy, a, d0)
    w = np.clip(np.minimum(hli, hlj) / h, 0.0, 1.0)
    lo = width / 3.0
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.clip((width - sg) / (width - lo), 0.0, 1.0)
    w = np.where(sg >= width, 0.0, np.where(sg > lo, w * z * z * (3 - 2 * z), w))
    return s + w * (sc - s), t + w * (tc - t), w
