r"""numba kernels of the continuum fast path (`pdebact.spectral`, `pdebact.noise`, the model step).

Each kernel fuses passes that numpy would make one array operation at a time (and with
temporaries): the 5-point operator and its residual, the vector updates of the preconditioned CG,
the Thomas sweeps of the line solves, the Dornic noise step, and the clipping/restoring of totals
after a solve. They compute the same quantities as the numpy code they replace, in float64, with
no fast-math (no reassociation, no FMA contraction), so the elementwise results are the same
numbers; only the order of summation in reductions differs (each reduction is documented).
`tests/test_kernels.py` compares every kernel with a plain-numpy reference.

All kernels are compiled on first use (``cache=True``: the compiled code is kept in
``pdebact/__pycache__`` between processes) and run in the calling thread. The caches of this
package's kernels are keyed by the sources of all its kernel modules
(`particles._cache.key_caches_by_sources`), so a kernel that calls one of another module
(``keyed_noise`` calls `put_minority`) is recompiled when either changes.

Sums
----
Totals that enter mass conservation (`clip_sum`, `weighted_total`, `scale_gain`, `total`) are
accumulated in blocks of 128 terms whose partial sums are added with Neumaier's compensated
summation: the error is at most about 128 ε × Σ|terms| (numpy's pairwise sum: about
ε log₂(n) × Σ|terms|). The CG's inner products (`dot`, ``*_dot``, the norms of
`residual_norms`) are plain sequential sums: they only steer the iteration and its stopping
test, as the numpy sums they replace did.

Random numbers: `demographic` draws from the numpy Generator it is given (numba's support for
``numpy.random.Generator``: the same bit stream, so the Generator's state, checkpoints and seeds
work as with numpy). numba's ``standard_exponential`` and ``standard_gamma`` draw numpy's
numbers; its ``poisson`` does not (see `poisson_ptrs`), so the kernel has its own.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit, types
from numba.extending import overload

from particles._cache import key_caches_by_sources

# before any @njit(cache=True) of this package is decorated (kernels, keyed_noise)
key_caches_by_sources(os.path.dirname(os.path.abspath(__file__)))

__all__ = [
    "add_scaled",
    "apply_operator",
    "extrapolate",
    "logistic_transfer",
    "patankar_system",
    "patankar_unscale",
    "clip_sum",
    "demographic",
    "dot",
    "clip_sums",
    "matvec_dot",
    "poisson_ptrs",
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
    "SMALL_MEAN",
]

_BLOCK = 128
#: Poisson means below this are drawn as counts of a unit-rate Poisson process (see
#: `demographic`); at or above it by `poisson_ptrs` (numpy's sampler for means ≥ 10).
SMALL_MEAN = 10.0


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
def put_minority(rb, cc, i, xs, rho, upper):
    """Cell i after a Dornic step of its minority fraction: the minority species (c when
    ``upper``, i.e. u > 1/2, else ρ_B) becomes ``xs ρ``, the majority ``ρ − xs ρ``."""
    small = xs * rho
    large = rho - small
    if upper:
        rb[i] = large
        cc[i] = small
    else:
        rb[i] = small
        cc[i] = large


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
    """The second MPRK22 stage's system (`pdebact.continuum.ContinuumModel._mprk22`): per cell
    w = 1 + f/c1 (2 where c1 = 0, where f = 0 too), capped at w_max (a bound in exact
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
    \rho_B e^{\gamma s\tau})` evaluated in numpy (`tests/test_kernels.py`).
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
    Same operations as `pdebact.spectral.ConstantSolver._factor_rows`.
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


# ----------------------------------------------------------------------------------------------
# the demographic noise step

_LOGGAM_A = np.array([
    8.333333333333333e-02, -2.777777777777778e-03, 7.936507936507937e-04,
    -5.952380952380952e-04, 8.417508417508418e-04, -1.917526917526918e-03,
    6.410256410256410e-03, -2.955065359477124e-02, 1.796443723688307e-01,
    -1.39243221690590e00,
])  # fmt: skip


@njit(cache=True)
def _loggam(x):
    """log Γ(x), numpy's ``random_loggam`` (numpy/random/src/distributions/distributions.c)."""
    if x == 1.0 or x == 2.0:
        return 0.0
    n = int(7.0 - x) if x < 7.0 else 0
    x0 = x + n
    x2 = (1.0 / x0) * (1.0 / x0)
    gl0 = _LOGGAM_A[9]
    for k in range(8, -1, -1):
        gl0 *= x2
        gl0 += _LOGGAM_A[k]
    gl = gl0 / x0 + 0.5 * 1.8378770664093453 + (x0 - 0.5) * math.log(x0) - x0
    if x < 7.0:
        for _ in range(n):
            gl -= math.log(x0 - 1.0)
            x0 -= 1.0
    return gl


@njit(cache=True)
def poisson_ptrs(rng, lam):
    """Poisson(lam) for lam ≥ 10 by Hörmann's PTRS, numpy's ``random_poisson_ptrs`` line by line.

    (numba 0.68's own ``Generator.poisson`` truncates k toward zero where numpy takes the floor,
    which accepts k = 0 for k ∈ (−1, 0): P(0) twice too large at lam = 10. This port takes the
    floor and draws the same numbers as numpy's ``Generator.poisson``: see tests/test_kernels.py.)
    """
    slam = math.sqrt(lam)
    loglam = math.log(lam)
    b = 0.931 + 2.53 * slam
    a = -0.059 + 0.02483 * b
    invalpha = 1.1239 + 1.1328 / (b - 3.4)
    vr = 0.9277 - 3.6224 / (b - 2)
    while True:
        U = rng.random() - 0.5
        V = rng.random()
        us = 0.5 - abs(U)
        k = math.floor((2 * a / us + b) * U + lam + 0.43)
        if us >= 0.07 and V <= vr:
            return k
        if k < 0 or (us < 0.013 and V > us):
            continue
        if (math.log(V) + math.log(invalpha) - math.log(a / (us * us) + b)) <= (
            -lam + k * loglam - _loggam(k + 1)
        ):
            return k


@njit(cache=True)
def demographic(rb, cc, s2dt, rng):
    r"""The Dornic step of :math:`du/dt = \sigma\sqrt{u(1-u)}\eta`, in place.

    The kernel of `pdebact.noise.demographic_step`.

    rb, cc: flat float64 arrays (ρ_B, c ≥ 0), updated in place; s2dt: σ² Δt, one value for all
    cells (size 1) or one per cell; rng: a numpy Generator (advanced).

    A cell is active if ρ_B > 0, c > 0 and σ² Δt > 0; the others are not touched and draw
    nothing. For an active cell, x = min(ρ_B, c)/ρ, λ = 2/(σ² Δt), m = λ x and

    - n ~ Poisson(m): for m < `SMALL_MEAN` as the number of points that a unit-rate Poisson
      process, laid out along the active cells with small m in C order (cell i owns an interval
      of length m_i), puts in the cell's interval: one standard exponential per point plus one to
      start, so a cell with m ≪ 1 costs a subtraction instead of a Poisson draw. The counts of
      disjoint intervals of a Poisson process are independent Poisson(m_i): the law of the step
      is exactly that of one Poisson draw per cell. For m ≥ `SMALL_MEAN`: one PTRS draw
      (`poisson_ptrs`, the same numbers as ``rng.poisson(m)``);
    - x* = min(Gamma(n)/λ, 1) (Gamma(0) = 0), ``rng.standard_gamma(n)`` only for n > 0;
    - minority ← ρ x*, majority ← ρ − ρ x* (ρ_B is the majority where c < ρ_B).

    Draws happen cell by cell in C order (exponential gaps as the process crosses the cell, or
    one Poisson variate; then the Gamma variate if n > 0). The leftover gap is discarded at the
    end of the step (the process is memoryless). Returns the number of active cells.
    """
    n = rb.size
    scalar = s2dt.size == 1
    gap = -1.0  # distance to the next point of the Poisson process; < 0: not drawn yet
    active = 0
    for i in range(n):
        b = rb[i]
        c = cc[i]
        if not (b > 0.0 and c > 0.0):
            continue
        s = s2dt[0] if scalar else s2dt[i]
        if not s > 0.0:
            continue
        active += 1
        rho = b + c
        upper = c < b  # u > 1/2
        x = (c if upper else b) / rho
        lam = 2.0 / s
        m = lam * x
        if m < SMALL_MEAN:
            if gap < 0.0:
                gap = rng.standard_exponential()
            k = 0
            rem = m
            while gap < rem:
                k += 1
                rem -= gap
                gap = rng.standard_exponential()
            gap -= rem
        else:
            k = poisson_ptrs(rng, m)
        if k > 0:
            xs = rng.standard_gamma(float(k)) / lam
            if xs > 1.0:
                xs = 1.0
        else:
            xs = 0.0
        put_minority(rb, cc, i, xs, rho, upper)
    return active
