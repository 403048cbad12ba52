"""Hertz contact forces and torques between rods.

For a pair (i, j) with closest axis points ``p_i = r_i + s u_i`` and ``p_j = r_j + t u_j``
(:mod:`particles.geometry`) at distance ``r`` the overlap is ``h = d0 - r``; if ``h > 0`` the rods
repel with the Hertz force (paper Eq. after (2.3))

    F = E d0^{1/2} h^{3/2}                     (E in Pa, lengths in µm)

along the unit separation ``n = (p_i - p_j)/r``: ``F_i = F n`` acts on i at ``p_i`` and
``F_j = -F n`` on j at ``p_j``. The torques (z components) are ``τ_i = (p_i - r_i) × F_i =
s (u_i × F_i)`` and ``τ_j = t (u_j × F_j)``. Newton's third law holds pair by pair, and the
total angular momentum balance ``τ_i + τ_j + r_i × F_i + r_j × F_j = (p_i - p_j) × F n = 0``
holds because the force is central between the contact points.

With a line-contact width ``W > 0`` (``CellParams.line_contact``) the force keeps its magnitude
``F(h)`` of the closest points but acts at the points ``p_i = r_i + s* u_i``, ``p_j = r_j + t* u_j``
of :func:`particles.geometry.line_contact_point` (the load centroid of the line contact of
nearly parallel rods), along ``n = (p_i - p_j)/|p_i - p_j|``: the torque no longer jumps where
the closest points switch ends, the force stays central (angular momentum balance as above) and
from ``|sin Δθ| >= W`` on it is the closest-point law. The dynamics is then not an exact gradient
flow in the rotations (the lever arm is not the closest point's).

Crossing or coincident axes (``r < 1e-9 d0``) have no separation direction (it would be
round-off); we then push along the centre-to-centre direction (minimum image), and if the centres
coincide too along the normal of rod i, ``n = (-sin θ_i, cos θ_i)``. The first rule is symmetric
under exchanging i and j; only the measure-zero last resort depends on the order.

The same loop also accumulates, per cell, the stiffness bound used by the adaptive step
(:mod:`particles.motion`): with ``k = dF/dh = (3/2) E d0^{1/2} h^{1/2}`` and the normal mobility of
the contact point of i, ``μ_i = (1 + 12 (s (u_i × n))² / l_i²) / (ζ l_i)`` (translation plus
rotation, ``l`` the guarded length ``max(l, d0)``), ``Λ_i = Σ_contacts k (μ_i + μ_j)``.
A line contact of weight ``w`` adds ``w (8/3) l_m² (1/l_i³ + 1/l_j³)/ζ`` to ``μ_i + μ_j``
(``l_m = min(l_i, l_j)``): its lever arm moves with the angle by at most ``L²/(3 h)`` per unit
``sin Δθ`` (``L <= l_m`` the length of the line contact), a torque stiffness of at most
``(2/9) k L²``.
"""

from __future__ import annotations

import numba
import numpy as np

from .geometry import (
    closest_offset,
    line_contact_point,
    line_contact_point_reference,
    min_image_wrapped,
    segment_closest_reference,
)
from .neighbours import cell_list_pairs
from .params import CellParams
from .state import Box, CellState

__all__ = [
    "DEGENERATE_R",
    "contact_forces",
    "contact_forces_reference",
    "contact_stiffness",
    "contact_stiffness_reference",
    "forces",
]

DEGENERATE_R = 1e-9
"""Axis distance (in units of d0) below which the separation direction is taken as rod i's
normal. The separation vector of crossing or coincident axes is round-off (~1e-16 µm times the
coordinates); above 1e-9 d0 its direction is good to ~1e-6."""


@numba.njit(cache=True)
def _pair_forces(
    x, y, ux, uy, half, ileff, pi, pj, npairs, Lx, Ly, d0, E, line, zeta, fx, fy, tau, lam,
    want_lam,
):  # fmt: skip
    """Accumulate Hertz forces/torques (and the stiffness bound) of pairs ``0..npairs-1``.

    Positions must lie in ``[0, L)`` (single-fold minimum image); ``ileff = 1/max(l, d0)``;
    ``line`` the line-contact width W (0: closest points).
    ``fx, fy, tau`` (and ``lam`` if ``want_lam``) must be zeroed by the caller. Returns the
    largest overlap h (0 if no contact) and the number of contacts.
    """
    sd0 = np.sqrt(d0)
    Es = E * sd0
    k_scale = 1.5 * Es / zeta
    tiny = DEGENERATE_R * d0
    d02 = d0 * d0
    hx = 0.5 * Lx
    hy = 0.5 * Ly
    hmax = 0.0
    ncontact = 0
    for k in range(npairs):
        i = pi[k]
        j = pj[k]
        uxi = ux[i]
        uyi = uy[i]
        uxj = ux[j]
        uyj = uy[j]
        dx0 = min_image_wrapped(x[i] - x[j], Lx, hx)
        dy0 = min_image_wrapped(y[i] - y[j], Ly, hy)
        s, t, dx, dy, r2 = closest_offset(dx0, dy0, uxi, uyi, half[i], uxj, uyj, half[j])
        if r2 >= d02:
            continue
        r = np.sqrt(r2)
        h = d0 - r
        ncontact += 1
        if h > hmax:
            hmax = h
        sh = np.sqrt(h)
        F = Es * h * sh
        w = 0.0
        if line > 0.0:
            s, t, w = line_contact_point(
                dx0, dy0, uxi, uyi, half[i], uxj, uyj, half[j], s, t, h, d0, line
            )
            if w > 0.0:
                dx = dx0 + s * uxi - t * uxj
                dy = dy0 + s * uyi - t * uyj
                r = np.sqrt(dx * dx + dy * dy)
        if r > tiny:
            inv = 1.0 / r
            nx = dx * inv
            ny = dy * inv
        else:
            rc = np.sqrt(dx0 * dx0 + dy0 * dy0)
            if rc > tiny:  # crossing axes: push the centres apart
                nx = dx0 / rc
                ny = dy0 / rc
            else:  # coincident centres
                nx = -uyi
                ny = uxi
        Fx = F * nx
        Fy = F * ny
        fx[i] += Fx
        fy[i] += Fy
        fx[j] -= Fx
        fy[j] -= Fy
        ci = uxi * ny - uyi * nx  # u_i × n
        cj = uxj * ny - uyj * nx  # u_j × n
        tau[i] += s * ci * F
        tau[j] -= t * cj * F
        if want_lam:
            ili = ileff[i]
            ilj = ileff[j]
            ai = s * ci * ili
            aj = t * cj * ilj
            mu = (1.0 + 12.0 * ai * ai) * ili + (1.0 + 12.0 * aj * aj) * ilj
            if w > 0.0:  # the lever arm of a line contact moves with the angle (docstring)
                lm = 2.0 * min(half[i], half[j])
                mu += w * (8.0 / 3.0) * lm * lm * (ili * ili * ili + ilj * ilj * ilj)
            kk = k_scale * sh * mu
            lam[i] += kk
            lam[j] += kk
    return hmax, ncontact


def _as_pairs(i, j):
    i = np.ascontiguousarray(i, np.int64)
    j = np.ascontiguousarray(j, np.int64)
    if i.shape != j.shape or i.ndim != 1:
        raise ValueError("pair index arrays must be 1-D and of equal size")
    return i, j


def contact_forces(
    x, y, theta, length, i, j, box: Box, d0: float, E: float, line_contact: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-cell Hertz force and torque from a list of candidate pairs (numba kernel).

    Parameters
    ----------
    x, y, theta, length : array_like, shape (n,)
        Cell centres (µm), orientations (rad), cylinder lengths (µm).
    i, j : array_like of int, shape (npairs,)
        Candidate pairs (each once); pairs not in contact contribute nothing.
    box : Box
        Periodic box (µm).
    d0 : float
        Diameter (µm).
    E : float
        Hertz modulus (Pa).
    line_contact : float, optional
        Line-contact width W in |sin Δθ| (module docstring); 0 (default): closest points.

    Returns
    -------
    fx, fy : ndarray, shape (n,)
        Total force on each cell (Pa·µm² in these units; ``dr/dt = F/(ζ l)`` is µm/h).
    tau : ndarray, shape (n,)
        z torque about each cell's centre.
    """
    x, y = box.wrap(x, y)
    theta = np.asarray(theta, np.float64)
    half = 0.5 * np.ascontiguousarray(length, np.float64)
    i, j = _as_pairs(i, j)
    n = x.size
    fx, fy, tau = np.zeros(n), np.zeros(n), np.zeros(n)
    _pair_forces(
        x,
        y,
        np.cos(theta),
        np.sin(theta),
        half,
        half,
        i,
        j,
        i.size,
        box.Lx,
        box.Ly,
        float(d0),
        float(E),
        float(line_contact),
        1.0,
        fx,
        fy,
        tau,
        fx[:0],
        False,
    )
    return fx, fy, tau


def _directions(x, y, theta, i, j, dx, dy, r, box, d0):
    """Unit separation n (numpy), with the same fallbacks as the kernel."""
    tiny = DEGENERATE_R * d0
    cx, cy = box.min_image(x[i] - x[j], y[i] - y[j])
    rc = np.hypot(cx, cy)
    deg = ~(r > tiny)
    cen = deg & (rc > tiny)
    with np.errstate(divide="ignore", invalid="ignore"):
        nx = np.where(deg, np.where(cen, cx / rc, -np.sin(theta[i])), dx / r)
        ny = np.where(deg, np.where(cen, cy / rc, np.cos(theta[i])), dy / r)
    return nx, ny


def _line_points_ref(x, y, theta, length, i, j, s, t, dx, dy, r, h, box, d0, line_contact):
    """Points of application of the contacts (numpy), as the kernel: the closest points, or
    with ``line_contact > 0`` those of :func:`particles.geometry.line_contact_point_reference`."""
    if not line_contact > 0:
        return s, t, dx, dy, r, np.zeros_like(s)
    cx, cy = box.min_image(x[i] - x[j], y[i] - y[j])
    ux, uy, vx, vy = np.cos(theta[i]), np.sin(theta[i]), np.cos(theta[j]), np.sin(theta[j])
    s2, t2, w = line_contact_point_reference(
        cx, cy, ux, uy, 0.5 * length[i], vx, vy, 0.5 * length[j], s, t, h, d0, line_contact
    )
    dx2 = cx + s2 * ux - t2 * vx
    dy2 = cy + s2 * uy - t2 * vy
    m = w > 0
    return (np.where(m, s2, s), np.where(m, t2, t), np.where(m, dx2, dx), np.where(m, dy2, dy),
            np.where(m, np.hypot(dx2, dy2), r), w)  # fmt: skip


def contact_forces_reference(
    x, y, theta, length, i, j, box: Box, d0: float, E: float, line_contact: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plain numpy reference of :func:`contact_forces` (vectorised over pairs, ``np.add.at``)."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    theta = np.asarray(theta, np.float64)
    length = np.asarray(length, np.float64)
    i, j = _as_pairs(i, j)
    n = x.size
    s, t, dx, dy, r = segment_closest_reference(
        x[i], y[i], theta[i], length[i], x[j], y[j], theta[j], length[j], box.Lx, box.Ly
    )
    h = d0 - r
    on = h > 0
    i, j, s, t, dx, dy, r, h = (a[on] for a in (i, j, s, t, dx, dy, r, h))
    s, t, dx, dy, r, w = _line_points_ref(x, y, theta, length, i, j, s, t, dx, dy, r, h, box, d0,
                                          line_contact)  # fmt: skip
    F = E * np.sqrt(d0) * h**1.5
    nx, ny = _directions(x, y, theta, i, j, dx, dy, r, box, d0)
    Fx, Fy = F * nx, F * ny
    ti = s * (np.cos(theta[i]) * Fy - np.sin(theta[i]) * Fx)
    tj = -t * (np.cos(theta[j]) * Fy - np.sin(theta[j]) * Fx)
    fx, fy, tau = np.zeros(n), np.zeros(n), np.zeros(n)
    np.add.at(fx, i, Fx)
    np.add.at(fx, j, -Fx)
    np.add.at(fy, i, Fy)
    np.add.at(fy, j, -Fy)
    np.add.at(tau, i, ti)
    np.add.at(tau, j, tj)
    return fx, fy, tau


def contact_stiffness(
    x, y, theta, length, i, j, box: Box, d0: float, E: float, zeta: float,
    line_contact: float = 0.0,
) -> np.ndarray:  # fmt: skip
    """Per-cell stiffness bound ``Λ_i = Σ_contacts k (μ_i + μ_j)`` (1/h) (numba kernel).

    ``k = (3/2) E d0^{1/2} h^{1/2}`` and ``μ = (1 + 12 (s (u × n))²/l²)/(ζ l)`` with the guarded
    length ``l = max(l, d0)``; see :mod:`particles.motion` for why ``max Λ`` bounds the spectral
    radius of the linearised overdamped dynamics.
    """
    x, y = box.wrap(x, y)
    theta = np.asarray(theta, np.float64)
    length = np.ascontiguousarray(length, np.float64)
    i, j = _as_pairs(i, j)
    n = x.size
    fx, fy, tau, lam = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    _pair_forces(
        x,
        y,
        np.cos(theta),
        np.sin(theta),
        0.5 * length,
        1.0 / np.maximum(length, d0),
        i,
        j,
        i.size,
        box.Lx,
        box.Ly,
        float(d0),
        float(E),
        float(line_contact),
        float(zeta),
        fx,
        fy,
        tau,
        lam,
        True,
    )
    return lam


def contact_stiffness_reference(
    x, y, theta, length, i, j, box: Box, d0: float, E: float, zeta: float,
    line_contact: float = 0.0,
) -> np.ndarray:  # fmt: skip
    """Plain numpy reference of :func:`contact_stiffness`."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    theta = np.asarray(theta, np.float64)
    length = np.asarray(length, np.float64)
    i, j = _as_pairs(i, j)
    s, t, dx, dy, r = segment_closest_reference(
        x[i], y[i], theta[i], length[i], x[j], y[j], theta[j], length[j], box.Lx, box.Ly
    )
    h = d0 - r
    on = h > 0
    i, j, s, t, dx, dy, r, h = (a[on] for a in (i, j, s, t, dx, dy, r, h))
    s, t, dx, dy, r, w = _line_points_ref(x, y, theta, length, i, j, s, t, dx, dy, r, h, box, d0,
                                          line_contact)  # fmt: skip
    nx, ny = _directions(x, y, theta, i, j, dx, dy, r, box, d0)
    ci = np.cos(theta[i]) * ny - np.sin(theta[i]) * nx
    cj = np.cos(theta[j]) * ny - np.sin(theta[j]) * nx
    le = np.maximum(length, d0)
    li, lj = le[i], le[j]
    k = 1.5 * E * np.sqrt(d0) * np.sqrt(h)
    mu = (1 + 12 * (s * ci / li) ** 2) / (zeta * li) + (1 + 12 * (t * cj / lj) ** 2) / (zeta * lj)
    lm = np.minimum(length[i], length[j])
    mu = mu + w * (8 / 3) * lm**2 * (1 / li**3 + 1 / lj**3) / zeta
    lam = np.zeros(x.size)
    np.add.at(lam, i, k * mu)
    np.add.at(lam, j, k * mu)
    return lam


def forces(
    state: CellState, params: CellParams, box: Box
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hertz forces and torques of a state (cell list with cutoff ``max(l) + d0``).

    Returns ``(fx, fy, tau)`` per live cell; see :func:`contact_forces`.
    """
    if state.n == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    cutoff = float(state.length.max()) + params.d0
    i, j = cell_list_pairs(state.x, state.y, box, cutoff)
    return contact_forces(
        state.x, state.y, state.theta, state.length, i, j, box, params.d0, params.E,
        params.line_contact,
    )  # fmt: skip
