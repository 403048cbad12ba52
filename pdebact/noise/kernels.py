r"""numba kernels of the demographic noise (`pdebact.noise.stream`, `pdebact.noise.keyed`).

`demographic` is the whole Dornic step of one field pair, drawing from the numpy Generator it is
given (numba's support for ``numpy.random.Generator``: the same bit stream, so the Generator's
state, checkpoints and seeds work as with numpy). numba's ``standard_exponential`` and
``standard_gamma`` draw numpy's numbers; its ``poisson`` does not (see `poisson_ptrs`), so the
kernel has its own. `put_minority` writes a cell back after a step of its minority fraction
(also used by the keyed kernels). No fast-math; `tests/solvers/test_kernels.py` compares every
kernel with a plain-numpy reference. The compiled code is cached (``cache=True``) and keyed by the
sources of all kernel modules of this folder (`particles._cache.key_caches_by_sources`, called
in the package's ``__init__``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["SMALL_MEAN", "demographic", "poisson_ptrs", "put_minority"]

#: Poisson means below this are drawn as counts of a unit-rate Poisson process (see
#: `demographic`); at or above it by `poisson_ptrs` (numpy's sampler for means ≥ 10).
SMALL_MEAN = 10.0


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
    floor and draws the same numbers as numpy's ``Generator.poisson``: see
    tests/solvers/test_kernels.py.)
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

    The kernel of `pdebact.noise.stream.demographic_step`.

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
