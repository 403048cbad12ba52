r"""numba kernels of the continuum fast path (`pdebact.solvers.spectral`, the model step).

Each kernel fuses passes that numpy would make one array operation at a time (and with
temporaries): the 5-point operator and its residual, the vector updates of the preconditioned CG,
the Thomas sweeps of the line solves, and the clipping/restoring of totals after a solve. They
compute the same quantities as the numpy code they replace, in float64, with no fast-math (no
reassociation, no FMA contraction), so the elementwise results are the same numbers; only the
order of summation in reductions differs (each reduction is documented).
`tests/solvers/test_kernels.py` compares every kernel with a plain-numpy reference. The noise's
kernels are in `pdebact.noise.kernels`.

All kernels are compiled on first use (``cache=True``: the compiled code is kept in
``__pycache__`` beside the module between processes) and run in the calling thread. Their
caches are keyed by the sources of all kernel modules of this folder
(`particles._cache.key_caches_by_sources`, called in the package's ``__init__``), so a kernel
that calls one of another module of the folder is recompiled when either changes.

Sums
----
Totals that enter mass conservation (`clip_sum`, `weighted_total`, `scale_gain`, `total`) are
accumulated in blocks of 128 terms whose partial sums are added with Neumaier's compensated
summation: the error is at most about 128 ε × Σ|terms| (numpy's pairwise sum: about
ε log₂(n) × Σ|terms|). The CG's inner products (`dot`, ``*_dot``, the norms of
`residual_norms`) are plain sequential sums: they only steer the iteration and its stopping
test, as the numpy sums they replace did.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

__all__ = [
    "add_scaled",
    "apply_operator",
    "extrapolate",
    "logistic_transfer",
    "patankar_system",
    "patankar_unscale",
    "clip_sum",
    "dot",
    "clip_sums",
    "matvec_dot",
    "residual",
    "residual_norms",
    "row_means",
    "scale",
    "scale_gain",
    "split_matvec_dot",
    "thomas_factor",
    "thomas_solve",
    "total",
    "update_direction",
    "update_direction_split",
    "update_xr",
    "weighted_total",
]

_BLOCK = 128


# ----------------------------------------------------------------------------------------------
# sums


@njit(cache=True)
def _add(s, comp, v):
    """Neumaier's compensated s + v: returns (s, comp); the sum is s + comp."""
    t = s + v
    if abs(s) >= abs(v):
        comp += (s - t) + v
    else:
        comp += (v - t) + s
    return t, comp


@njit(cache=True)
def total(a):
    """Σ a (1-D), blocked + compensated (see the module docstring)."""
    n = a.size
    s = 0.0
    comp = 0.0
    i = 0
    while i < n:
        stop = min(i + _BLOCK, n)
        part = 0.0
        for k in range(i, stop):
            part += a[k]
        s, comp = _add(s, comp, part)
        i = stop
    return s + comp


@njit(cache=True)
def _weighted_sum(f, w, wscale, clip):
    """Σ f·(1 + wscale·w) (w: 1-D or empty: Σ f), blocked and compensated; with ``clip`` the
    negative entries of f are set to 0 in place first (NaN stays NaN, as with np.maximum)."""
    n = f.size
    weighted = w.size > 0
    s = 0.0
    comp = 0.0
    i = 0
    while i < n:
        stop = min(i + _BLOCK, n)
        part = 0.0
        for k in range(i, stop):
            v = f[k]
            if clip and v < 0.0:
                v = 0.0
                f[k] = 0.0
            if weighted:
                part += v * (1.0 + wscale * w[k])
            else:
                part += v
        s, comp = _add(s, comp, part)
        i = stop
    return s + comp


@njit(cache=True)
def clip_sum(f, w, wscale):
    """Clip f (1-D, in place) to ≥ 0 and return Σ f·(1 + wscale·w) (w: 1-D or empty: Σ f).

    The reference is ``np.maximum(f, 0, out=f); (f * (1 + wscale * w)).sum()`` (`fvm.restore_total`
    with ``weights = wscale * w``); the terms are the same numbers, the summation is blocked.
    """
    return _weighted_sum(f, w, wscale, True)


@njit(cache=True)
def weighted_total(f, w, wscale):
    """Σ f·(1 + wscale·w) (w: 1-D or empty: Σ f), f unchanged: `clip_sum` without the clip.

    The reference is ``(f * (1 + wscale * w)).sum()``; blocked, compensated summation.
    """
    return _weighted_sum(f, w, wscale, False)


@njit(cache=True)
def scale(f, k):
    """f *= k in place (1-D)."""
    for i in range(f.size):
        f[i] *= k


@njit(cache=True)
def scale_gain(f, k, w, wscale, gain_out, divisor):
    """f *= k; gain_out = (wscale·w)·f / divisor; return Σ (wscale·w)·f (blocked, compensated).

    With ``w = ρ_B``, ``wscale = Δt γ`` and ``divisor = Δt`` this is the model's restore of
    the nutrient and its transfer to the bacteria: ``c *= k``, ``gain = (Δt γ ρ_B) c``,
    ``T = gain / Δt``, returning Σ gain.
    """
    n = f.size
    s = 0.0
    comp = 0.0
    i = 0
    while i < n:
        stop = min(i + _BLOCK, n)
        part = 0.0
        for j in range(i, stop):
            v = f[j] * k
            f[j] = v
            g = (wscale * w[j]) * v
            gain_out[j] = g / divisor
            part += g
        s, comp = _add(s, comp, part)
        i = stop
    return s + comp


@njit(cache=True)
def row_means(a, nx):
    """Mean of each row of the flat (ny·nx) array ``a``, sequential sums per row."""
    ny = a.size // nx
    out = np.empty(ny)
    for j in range(ny):
        s = 0.0
        base = j * nx
        for i in range(nx):
            s += a[base + i]
        out[j] = s / nx
    return out


# ----------------------------------------------------------------------------------------------
# the 5-point operator: (A f)_P = d_P f_P + Σ_faces c_f (f_P − f_N)
#
# F, O: (ny, nx). D: a float or (ny, nx); CX: a float, or (ny, nx) if periodic in x else
# (ny, nx − 1) (face i between cells i and i + 1, the last one the wrap-around face); CY: a
# float, or (ny, nx) / (ny − 1, nx) likewise. px, py: periodic in x, in y. The face terms are
# added to d_P f_P in the order east, west, north, south.


def _at(c, j, i):  # pragma: no cover - replaced by the overload inside numba
    return c if np.ndim(c) == 0 else c[j, i]


@overload(_at, inline="always")
def _at_overload(c, j, i):
    if isinstance(c, types.Number):
        return lambda c, j, i: c
    return lambda c, j, i: c[j, i]


@njit(cache=True)
def _operator_row(F, D, CX, CY, px, py, j, o):
    """o = (A F)[j] for one grid row j."""
    ny, nx = F.shape
    for i in range(nx):
        o[i] = _at(D, j, i) * F[j, i]
    if nx > 1:
        for i in range(nx - 1):  # east faces
            o[i] += _at(CX, j, i) * (F[j, i] - F[j, i + 1])
        if px:
            o[nx - 1] += _at(CX, j, nx - 1) * (F[j, nx - 1] - F[j, 0])
            o[0] += _at(CX, j, nx - 1) * (F[j, 0] - F[j, nx - 1])
        for i in range(1, nx):  # west faces
            o[i] += _at(CX, j, i - 1) * (F[j, i] - F[j, i - 1])
    if ny > 1:
        if j < ny - 1:  # north faces
            for i in range(nx):
                o[i] += _at(CY, j, i) * (F[j, i] - F[j + 1, i])
        elif py:
            for i in range(nx):
                o[i] += _at(CY, ny - 1, i) * (F[j, i] - F[0, i])
        if j > 0:  # south faces
            for i in range(nx):
                o[i] += _at(CY, j - 1, i) * (F[j, i] - F[j - 1, i])
        elif py:
            for i in range(nx):
                o[i] += _at(CY, ny - 1, i) * (F[j, i] - F[ny - 1, i])


@njit(cache=True)
def apply_operator(F, D, CX, CY, px, py, O):
    """O = A F (2-D arrays, see above)."""
    ny, nx = F.shape
    o = np.empty(nx)
    for j in range(ny):
        _operator_row(F, D, CX, CY, px, py, j, o)
        for i in range(nx):
            O[j, i] = o[i]


@njit(cache=True)
def residual(B, F, D, CX, CY, px, py, R):
    """R = B − A F; return ‖R‖² (sequential sum)."""
    ny, nx = F.shape
    o = np.empty(nx)
    s = 0.0
    for j in range(ny):
        _operator_row(F, D, CX, CY, px, py, j, o)
        for i in range(nx):
            r = B[j, i] - o[i]
            R[j, i] = r
            s += r * r
    return s


@njit(cache=True)
def residual_norms(B, F, D, CX, CY, px, py, R):
    """R = B − A F; return (‖R‖², ‖B‖², ‖F‖²) (sequential sums)."""
    ny, nx = F.shape
    o = np.empty(nx)
    s = 0.0
    sb = 0.0
    sf = 0.0
    for j in range(ny):
        _operator_row(F, D, CX, CY, px, py, j, o)
        for i in range(nx):
            b = B[j, i]
            f = F[j, i]
            r = b - o[i]
            R[j, i] = r
            s += r * r
            sb += b * b
            sf += f * f
    return s, sb, sf


@njit(cache=True)
def matvec_dot(P, D, CX, CY, px, py, Q):
    """Q = A P; return P·Q (sequential sum)."""
    ny, nx = P.shape
    o = np.empty(nx)
    s = 0.0
    for j in range(ny):
        _operator_row(P, D, CX, CY, px, py, j, o)
        for i in range(nx):
            Q[j, i] = o[i]
            s += P[j, i] * o[i]
    return s


# ----------------------------------------------------------------------------------------------
# CG vector updates (1-D arrays)


@njit(cache=True)
def dot(a, b):
    """Σ a·b (sequential sum)."""
    s = 0.0
    for i in range(a.size):
        s += a[i] * b[i]
    return s


@njit(cache=True)
def split_matvec_dot(e, p, w, q):
    """q = e·p + w (A p = E p + P p in the split form); return p·q."""
    s = 0.0
    for i in range(p.size):
        v = e[i] * p[i] + w[i]
        q[i] = v
        s += p[i] * v
    return s


@njit(cache=True)
def add_scaled(a, alpha, b, out):
    """out = a + alpha·b (the right-hand side f_old + dt s)."""
    for i in range(a.size):
        out[i] = a[i] + alpha * b[i]


@njit(cache=True)
def extrapolate(a, b, r, out):
    """out = a + r·(b − a) (the second stage's right-hand side of SDIRK2); returns Σ min(out, 0)
    (a plain sequential sum: it only tells whether an entry is negative)."""
    neg = 0.0
    for i in range(a.size):
        v = a[i] + r * (b[i] - a[i])
        out[i] = v
        if v < 0.0:
            neg += v
    return neg


@njit(cache=True)
def clip_sums(f):
    """(Σ f, Σ max(f, 0)) of f (1-D), clipping f to ≥ 0 in place, in one pass; blocked and
    compensated as `clip_sum` (the reference: ``f.sum()``, then `clip_sum` with no weights)."""
    n = f.size
    s, comp, s2, comp2 = 0.0, 0.0, 0.0, 0.0
    i = 0
    while i < n:
        stop = min(i + _BLOCK, n)
        part = 0.0
        part2 = 0.0
        for k in range(i, stop):
            v = f[k]
            part += v
            if v < 0.0:
                v = 0.0
                f[k] = 0.0
            part2 += v
        s, comp = _add(s, comp, part)
        s2, comp2 = _add(s2, comp2, part2)
        i = stop
    return s + comp, s2 + comp2


@njit(cache=True)
def patankar_system(f, c1, w_max, tau, k, b):
    """The second MPRK22 stage's system (`pdebact.models.continuum.ContinuumModel._mprk22`): per
    cell w = 1 + f/c1 (2 where c1 = 0, where f = 0 too), capped at w_max (a bound in exact
    arithmetic); k = (w_max/w − 1)/τ ≥ 0 and b = w_max f."""
    for i in range(f.size):
        w = 1.0 + f[i] / c1[i] if c1[i] > 0.0 else 2.0
        if w > w_max:
            w = w_max
        k[i] = (w_max / w - 1.0) / tau
        b[i] = w_max * f[i]


@njit(cache=True)
def patankar_unscale(y, k, w_max, tau):
    """y ← y/w = y (1 + τ k)/w_max in place (the MPRK22 result from its scaled unknown)."""
    for i in range(y.size):
        y[i] = y[i] * (1.0 + tau * k[i]) / w_max


@njit(cache=True)
def logistic_transfer(rb, cc, rate_tau):
    r"""The exact flow of :math:`\rho_B' = \gamma\rho_B c`, :math:`c' = -\gamma\rho_B c` over a time
    τ in every cell (in place; ``rate_tau`` = γτ).

    With :math:`s = \rho_B + c` (constant) and :math:`q = e^{-\gamma s\tau}`:
    :math:`\rho_B(\tau) = s\rho_B/(cq + \rho_B)`, :math:`c(\tau) = s\,cq/(cq + \rho_B)`, both
    ≥ 0 and with componentwise relative accuracy (no differences are taken, no overflow for any
    τ); their sum is s to a few ε. A cell with ρ_B ≤ 0 or c ≤ 0 is a fixed point (unchanged).
    The reference is the closed form :math:`\rho_B(\tau) = s\rho_B e^{\gamma s\tau}/(c +
    \rho_B e^{\gamma s\tau})` evaluated in numpy (`tests/solvers/test_kernels.py`).
    """
    for i in range(rb.size):
        r = rb[i]
        c = cc[i]
        if r <= 0.0 or c <= 0.0:
            continue
        s = r + c
        cq = c * math.exp(-rate_tau * s)
        k = s / (cq + r)
        rb[i] = k * r
        cc[i] = k * cq


@njit(cache=True)
def update_xr(alpha, p, q, x, r):
    """x += α p; r −= α q; return r·r."""
    s = 0.0
    for i in range(x.size):
        x[i] += p[i] * alpha
        v = r[i] + q[i] * -alpha
        r[i] = v
        s += v * v
    return s


@njit(cache=True)
def update_direction(beta, z, p):
    """z += β p (z becomes the new search direction)."""
    for i in range(z.size):
        z[i] += p[i] * beta


@njit(cache=True)
def update_direction_split(beta, z, p, w, r):
    """z += β p and w = β w + r (P p_new = r + β P p)."""
    for i in range(z.size):
        z[i] += p[i] * beta
        w[i] = w[i] * beta + r[i]


# ----------------------------------------------------------------------------------------------
# tridiagonal systems along y, one per x mode (Thomas algorithm, all modes of a row at once)


@njit(cache=True)
def thomas_factor(a_rows, glam, c, counts, rep, inv, g):
    """Pivots of the y systems of every x mode.

    Mode k of row j has the diagonal ``a_rows[j] + glam[k] + c·counts[j]`` and the off-diagonals
    −c. Writes ``inv[j, rep·k + t] = 1/d_jk`` and ``g[j, rep·k + t] = c/d_jk`` (the elimination
    factor, last row 0) for t < rep (rep = 2: the re/im pairs of complex modes seen as floats).
    Same operations as `pdebact.solvers.spectral.ConstantSolver._factor_rows`.
    """
    ny = a_rows.size
    m = glam.size
    prev = np.empty(m)
    for k in range(m):
        prev[k] = (a_rows[0] + glam[k]) + c * counts[0]
    for j in range(1, ny):
        cc = c * counts[j]
        for k in range(m):
            gk = c / prev[k]
            d = ((gk * -c) + (a_rows[j] + glam[k])) + cc
            for t in range(rep):
                g[j - 1, rep * k + t] = gk
                inv[j - 1, rep * k + t] = 1.0 / prev[k]
            prev[k] = d
    for k in range(m):
        for t in range(rep):
            g[ny - 1, rep * k + t] = 0.0
            inv[ny - 1, rep * k + t] = 1.0 / prev[k]


@njit(cache=True)
def thomas_solve(v, g, inv):
    """Solve in place: forward elimination v[j] += g[j−1] v[j−1], then v[j] = inv[j] v[j] +
    g[j] v[j+1] backwards (v, g, inv: (ny, M) float64)."""
    ny, m = v.shape
    for j in range(1, ny):
        for k in range(m):
            v[j, k] += v[j - 1, k] * g[j - 1, k]
    for k in range(m):
        v[ny - 1, k] *= inv[ny - 1, k]
    for j in range(ny - 2, -1, -1):
        for k in range(m):
            v[j, k] = v[j, k] * inv[j, k] + v[j + 1, k] * g[j, k]
