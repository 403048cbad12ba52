r"""Growth and division of the cells.

Growth (paper §II): ``dl/dt = φ (A/Ā) f(c)`` with ``A = π r0² + 2 r0 l``,
``Ā = π r0² + (3/2) r0 l_max`` and the Monod factor ``f(c) = c/(1 + c)`` (c in units of the
half-saturation constant; negative c is treated as 0). A cell grows about its fixed centre until
``l = l_max``; it is then clamped there and becomes ``ready``.

Exact step at fixed c. With ``α = φ f(c)/Ā`` the law is linear in l,
``dl/dt = α (π r0² + 2 r0 l) = 2 r0 α (l + π r0/2)``, so over a step dt

    l(t + dt) = l + (l + π r0/2) · expm1(2 r0 α dt),

exact for any dt (``expm1`` keeps it accurate for tiny steps), then clamped to ``l_max``. The
only approximation is holding c fixed over the step (operator splitting with the nutrient).

Division: each ready cell divides within a step dt with probability ``1 - exp(-k_div dt)``
(exact for a Poisson process of rate k_div). A mother of length l (= l_max) at r with axis u is
replaced by two daughters of length ``l_d = (l - d0)/2`` (= ``(l_max - d0)/2``) with centres
``r ± ((l_d + d0)/2) u``, i.e. placed end to end inside the mother's outline: the two inner caps
just touch and ``2 l_d + d0 = l`` (total length kept). Each daughter's orientation gets an
independent kick uniform in ``[-kick, kick]``. The first daughter takes the mother's slot, the
second is appended; both get new ids (``next_id``, ...) and the mother's id is retired. Random
numbers come from the ``numpy.random.Generator`` passed in, drawn in this order: one uniform per
ready cell (in storage order), then, if any divide, the ``2 m`` kicks of the m dividing mothers
(first daughters, then second daughters); one seed gives one run.

Population growth rate (`population_growth_rate`). A daughter is born at ``l_d`` and grows
deterministically (at fixed c) to ``l_max`` in the time `generation_time`,
``T_g = ln((l_max + π r0/2)/(l_d + π r0/2)) · Ā/(2 r0 φ f(c))``; it then waits an exponential
time of rate ``k_div`` and splits into two cells of length ``l_d`` again. Growth does not depend
on a cell's neighbours or on the pressure on it, so the number of cells of an uncrowded or
crowded colony at uniform c is a Bellman–Harris branching process with generation time
``T_g + Exp(k_div)``. Its mean grows like ``e^{r t}`` with the Malthusian rate r of the
Euler–Lotka equation ``1 = 2 ∫ e^{-r a} g(a) da = 2 e^{-r T_g} k_div/(k_div + r)``, i.e.
``r = W_0(2 k_div T_g e^{k_div T_g})/T_g - k_div`` (W_0 the principal Lambert W). With a time
step dt the step rule gives ``T_g → m dt`` (m whole steps of growth) and the geometric wait
``P(K ≥ k) = e^{-k_div k dt}``, so ``1 = 2 p e^{-r m dt}/(1 - (1 - p) e^{-r dt})``,
``p = 1 - e^{-k_div dt}``, the same r to O(dt).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .params import CellParams
from .state import Box, CellState

__all__ = [
    "divide",
    "generation_time",
    "grow",
    "grow_lengths",
    "grow_lengths_reference",
    "growth_rate",
    "monod",
    "population_growth_rate",
]


def monod(c) -> np.ndarray:
    """Monod factor ``f(c) = c/(1 + c)`` for ``c >= 0`` (0 for ``c <= 0``)."""
    c = np.maximum(np.asarray(c, np.float64), 0.0)
    return c / (1.0 + c)


def growth_rate(length, c, params: CellParams) -> np.ndarray:
    """Growth rate ``dl/dt = φ (A/Ā) f(c)`` (µm/h) of a growing cell (ready cells do not grow)."""
    length = np.asarray(length, np.float64)
    return params.phi * params.area(length) / params.area_mean * monod(c)


@numba.njit(cache=True)
def _grow_kernel(length, ready, c, n, scalar_c, phi, r0, area_mean, l_max, dt):
    shift = 0.5 * np.pi * r0
    k0 = 2.0 * r0 * phi * dt / area_mean
    for i in range(n):
        if ready[i]:
            continue
        ci = c[0] if scalar_c else c[i]
        if ci <= 0.0:
            continue
        f = ci / (1.0 + ci)
        li = length[i]
        lnew = li + (li + shift) * np.expm1(k0 * f)
        if lnew >= l_max:
            lnew = l_max
            ready[i] = True
        length[i] = lnew


def _c_array(c, n):
    c = np.asarray(c, np.float64)
    if c.ndim == 0:
        return c.reshape(1).copy(), True
    c = np.ascontiguousarray(c.ravel())
    if c.size != n:
        raise ValueError(f"c must be a scalar or have one value per cell ({n}), got {c.size}")
    return c, False


def grow_lengths(length, ready, c, params: CellParams, dt: float) -> None:
    """Advance lengths in place by the exact step at fixed c (numba kernel).

    Parameters
    ----------
    length : ndarray of float64, shape (n,)
        Cylinder lengths (µm), updated in place.
    ready : ndarray of bool, shape (n,)
        Ready flags, updated in place (set when l reaches ``l_max``); ready cells do not grow.
    c : float or array_like, shape (n,)
        Nutrient concentration at each cell (units of the half-saturation constant).
    params : CellParams
    dt : float
        Step (h), >= 0.
    """
    if not dt >= 0:
        raise ValueError(f"dt must be >= 0, got {dt}")
    carr, scalar = _c_array(c, length.size)
    _grow_kernel(
        length,
        ready,
        carr,
        length.size,
        scalar,
        params.phi,
        params.r0,
        params.area_mean,
        params.l_max,
        float(dt),
    )


def grow_lengths_reference(
    length, ready, c, params: CellParams, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Plain numpy reference of :func:`grow_lengths`; returns new ``(length, ready)`` arrays."""
    length = np.asarray(length, np.float64)
    ready = np.asarray(ready, np.bool_)
    f = monod(np.broadcast_to(np.asarray(c, np.float64), length.shape))
    k0 = 2.0 * params.r0 * params.phi * dt / params.area_mean
    lnew = length + (length + 0.5 * math.pi * params.r0) * np.expm1(k0 * f)
    lnew = np.where(ready | (f <= 0), length, lnew)
    reach = ~ready & (lnew >= params.l_max)
    return np.where(reach, params.l_max, lnew), ready | reach


def grow(state: CellState, c, params: CellParams, dt: float) -> CellState:
    """Grow the cells over ``dt`` hours at fixed nutrient c (donating; returns ``state``)."""
    if state.n:
        grow_lengths(state.length, state.ready, c, params, dt)
    return state


def divide(
    state: CellState, params: CellParams, box: Box, dt: float, rng: np.random.Generator
) -> tuple[CellState, np.ndarray]:
    """Divide ready cells with probability ``1 - exp(-k_div dt)`` each (donating).

    Parameters
    ----------
    state : CellState
        Cells; updated in place (mother slot → first daughter, second daughter appended).
    params : CellParams
        Uses ``d0, k_div, kick``.
    box : Box
        Daughter centres are wrapped into the box.
    dt : float
        Step (h).
    rng : numpy.random.Generator
        Source of all random numbers (see module docstring for the draw order).

    Returns
    -------
    state : CellState
    mothers : ndarray of int64
        Ids of the mothers that divided (now retired).
    """
    if not dt >= 0:
        raise ValueError(f"dt must be >= 0, got {dt}")
    idx = np.flatnonzero(state.ready)
    if idx.size == 0 or params.k_div == 0 or dt == 0:
        return state, np.zeros(0, np.int64)
    p = -math.expm1(-params.k_div * dt)
    u = rng.random(idx.size)
    div = idx[u < p]
    m = div.size
    if m == 0:
        return state, np.zeros(0, np.int64)
    kicks = rng.uniform(-params.kick, params.kick, size=(2, m))
    mothers = state.id[div].copy()
    th = state.theta[div]
    ln = state.length[div]
    x0, y0 = state.x[div], state.y[div]
    ld = 0.5 * (ln - params.d0)
    off = 0.5 * (ld + params.d0)
    ux, uy = np.cos(th), np.sin(th)
    xa, ya = box.wrap(x0 - off * ux, y0 - off * uy)
    xb, yb = box.wrap(x0 + off * ux, y0 + off * uy)
    # first daughters take the mothers' slots
    state.x[div] = xa
    state.y[div] = ya
    state.theta[div] = th + kicks[0]
    state.length[div] = ld
    state.ready[div] = False
    state.id[div] = np.arange(state.next_id, state.next_id + m, dtype=np.int64)
    state.next_id += m
    state.append(xb, yb, th + kicks[1], ld, False)
    return state, mothers


def _monod_scalar(c: float) -> float:
    """f(c) for one value, with f(∞) = 1."""
    if math.isinf(c) and c > 0:
        return 1.0
    return float(monod(c))


def generation_time(params: CellParams, c: float = math.inf) -> float:
    """Time (h) a newborn cell takes to grow from ``l_d`` to ``l_max`` at fixed nutrient c.

    From ``dl/dt = 2 r0 α (l + π r0/2)``, ``α = φ f(c)/Ā``:
    ``T_g = ln((l_max + π r0/2)/(l_d + π r0/2)) / (2 r0 α)``.

    Parameters
    ----------
    params : CellParams
    c : float
        Nutrient (units of the half-saturation constant); ``inf`` (default) means f(c) = 1.

    Returns
    -------
    float
        ``T_g`` in hours (``inf`` when the cell does not grow: φ = 0 or c ≤ 0).
    """
    rate = 2.0 * params.r0 * params.phi * _monod_scalar(c) / params.area_mean  # 1/h
    if rate <= 0:
        return math.inf
    shift = 0.5 * math.pi * params.r0
    return math.log((params.l_max + shift) / (params.l_d + shift)) / rate


def _growth_steps(params: CellParams, c: float, dt: float) -> int:
    """Whole steps of `grow_lengths`' exact update that take a newborn to ``l_max`` (the
    kernel's own arithmetic, so a step that lands on ``l_max`` to round-off counts as it does)."""
    f = _monod_scalar(c)
    g = math.expm1(2.0 * params.r0 * params.phi * dt / params.area_mean * f)
    shift = 0.5 * math.pi * params.r0
    length, m = params.l_d, 0
    while length < params.l_max:
        length += (length + shift) * g
        m += 1
    return m


def population_growth_rate(params: CellParams, c: float = math.inf, dt: float = 0.0) -> float:
    """Malthusian growth rate r (1/h) of the mean number of cells at uniform nutrient c.

    The root of the Euler–Lotka equation of the growth-then-division cycle (module docstring):
    ``1 = 2 e^{-r T_g} k_div/(k_div + r)`` for ``dt = 0``, or its form for the model's steps of
    length ``dt`` (``T_g`` → whole steps of growth, the wait → a geometric number of steps).
    The mean number of cells of a colony grows like ``e^{r t}`` once the transients of its
    initial ages have decayed (at a rate ≳ 1/T_g).

    Parameters
    ----------
    params : CellParams
        Uses ``d0, l_max, phi, k_div``.
    c : float
        Nutrient at every cell (units of the half-saturation constant); ``inf`` (default): f = 1.
    dt : float
        Coupling step (h); 0 (default): continuous time.

    Returns
    -------
    float
        r in 1/h; 0 when cells do not grow or do not divide.
    """
    if not dt >= 0:
        raise ValueError(f"dt must be >= 0, got {dt}")
    T = generation_time(params, c)
    k = params.k_div
    if not (math.isfinite(T) and k > 0):
        return 0.0
    if dt == 0:
        # log form, decreasing in r: h(r) = ln 2 + ln k - ln(k + r) - r T
        def h(r: float) -> float:
            return math.log(2.0 * k / (k + r)) - r * T

        hi = math.log(2.0) / T
    else:
        m = _growth_steps(params, c, dt)
        p = -math.expm1(-k * dt)

        def h(r: float) -> float:
            return math.log(2.0 * p) - r * m * dt - math.log1p(-(1.0 - p) * math.exp(-r * dt))

        hi = math.log(2.0) / (m * dt)
    lo = 0.0  # h(0) = ln 2 > 0 >= h(hi): bisect to round-off
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if h(mid) > 0:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * hi:
            break
    return 0.5 * (lo + hi)
