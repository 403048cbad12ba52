r"""Exact integration of square-root (demographic) noise: the Dornic step.

The stochastic models sNB and sNBNL carry a multiplicative noise :math:`\mu\sqrt{\rho_B c}\,\eta`
that moves mass between the nutrient :math:`c` and the bacteria :math:`\rho_B`, leaving the total
:math:`\rho = \rho_B + c` unchanged. With the bacterial fraction :math:`u = \rho_B/\rho` the local
noise equation (step 1 of the continuum model's step, `pdebact.models.continuum`) is the Itô
equation

.. math:: \frac{du}{dt} = \sigma \sqrt{u (1 - u)}\, \eta(t), \qquad
          \langle \eta(t)\eta(t')\rangle = \delta(t - t').

As in the paper's appendix, :math:`\sqrt{u(1-u)}` is replaced by :math:`\sqrt{u}` for
:math:`u \le 1/2` and by :math:`\sqrt{1-u}` for :math:`u > 1/2`, so that in each half the
variable :math:`x = \min(u, 1 - u)` obeys the equation :math:`dx/dt = \sigma\sqrt{x}\,\eta`,
which can be integrated *exactly* over a step of any length.

Method (Dornic, Chaté & Muñoz 2005)
-----------------------------------
For the Itô equation

.. math:: \frac{dx}{dt} = a\,x + \sigma\sqrt{x}\,\eta(t), \qquad x \ge 0,

the Fokker-Planck equation :math:`\partial_t P = -a\,\partial_x(xP) +
\tfrac{\sigma^2}{2}\partial_x^2(xP)` has an exact propagator: an atom at zero plus a Bessel
density. With :math:`\lambda = 2a/(\sigma^2 (e^{a\,dt} - 1))` (:math:`\to 2/(\sigma^2 dt)` as
:math:`a \to 0`) and :math:`m = \lambda x_0 e^{a\,dt}`,

.. math:: P(x, dt \mid x_0) = e^{-m}\,\delta(x) + \sum_{n \ge 1}
          \frac{m^n e^{-m}}{n!}\, \frac{\lambda^n x^{n-1} e^{-\lambda x}}{(n-1)!},

i.e. a Poisson mixture of Gamma laws. A sample is therefore drawn exactly as

.. math:: n \sim \mathrm{Poisson}(m), \qquad x^* = \mathrm{Gamma}(\text{shape } n,
          \text{scale } 1)/\lambda, \qquad \mathrm{Gamma}(0) \equiv 0 .

Its moments are :math:`E[x^*] = x_0 e^{a\,dt}`,
:math:`\mathrm{Var}[x^*] = \sigma^2 x_0 e^{a\,dt}(e^{a\,dt} - 1)/a` (:math:`\sigma^2 x_0\,dt`
for :math:`a = 0`) and :math:`P(x^* = 0) = e^{-m}`: the absorbing state :math:`x = 0` is reached
with the right probability, and :math:`x^*` never becomes negative, whatever ``dt``.
The coefficients are evaluated with ``expm1`` in the forms
:math:`\lambda = 2/(\sigma^2 dt\,\varphi(a\,dt))` and
:math:`m = 2x_0/(\sigma^2 dt\,\varphi(-a\,dt))`,
:math:`\varphi(z) = (e^z - 1)/z`, :math:`\varphi(0) = 1`, which have no cancellation for
:math:`|a\,dt| \ll 1` and are exact at :math:`a = 0`.

Random numbers
--------------
A cell that needs no randomness draws none: cells with :math:`x = 0` or :math:`\sigma = 0`
(and, in :func:`demographic_step`, cells with :math:`\rho = 0`, :math:`\rho_B = 0` or
:math:`c = 0`, i.e. :math:`u \in \{0, 1\}`) are skipped.

:func:`dornic` draws exactly one Poisson variate per other ("active") cell, and one Gamma variate
only if its Poisson result is non-zero, vectorised over the active cells in C order of the array
(Poisson for all active cells first, then Gamma for those with :math:`n > 0`).

:func:`demographic_step` (the model's step) runs one fused pass over the cells
(`pdebact.noise.kernels.demographic`), drawing cell by cell in C order. Ahead of a front most active
cells have a tiny Poisson mean :math:`m` (a fraction :math:`x` at round-off level, e.g.
:math:`m < 10^{-3}` for ~80 % of them at 1024²): for :math:`m < 10` the counts are those of
one unit-rate Poisson process laid out along these cells (cell i owning an interval of length
:math:`m_i`), drawn as exponential gaps, so that such a cell costs a subtraction, not a Poisson
draw; the counts of disjoint intervals are independent Poisson(:math:`m_i`), the same joint law
as one Poisson draw per cell. Cells with :math:`m \ge 10` draw ``poisson(m)``; a Gamma variate
follows for :math:`n > 0`. About 10-15 ns per active cell plus ~50 ns per Gamma draw.

Noise amplitude
---------------
:func:`noise_sigma` converts the model's noise strength :math:`\mu` into the per-cell
:math:`\sigma`: ``"lattice"`` (the paper's convention, one noise of strength :math:`\mu` per
lattice site, :math:`\sigma = \mu`) or ``"continuum"`` (a grid-independent discretisation of
space-time white noise, :math:`\sigma^2 = \mu^2 / V_\text{cell}`).

References
----------
.. [1] I. Dornic, H. Chaté and M. A. Muñoz, "Integration of Langevin equations with
   multiplicative noise and the viability of field theories for absorbing phase transitions",
   Phys. Rev. Lett. 94, 100601 (2005).
.. [2] "Spreading of non-motile bacteria on a hard agar plate: comparison between agent-based and
   stochastic simulations", Appendix "Numerical Integration of Stochastic Part" (the
   :math:`\sqrt{u}` / :math:`\sqrt{1-u}` approximation and :math:`\lambda = 2/(\sigma^2 dt)`).
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from numpy.typing import ArrayLike

from . import kernels

__all__ = ["as_generator", "demographic_step", "dornic", "noise_sigma"]

_F64 = np.float64
#: Anything :func:`as_generator` accepts.
SeedLike = int | np.random.SeedSequence | np.random.Generator | None
# a*dt above this makes e^{a dt} overflow for any x of order 1e4 or more; refuse it.
_MAX_ADT = 700.0


def as_generator(seed: SeedLike = None) -> np.random.Generator:
    """Return a numpy random Generator for ``seed``.

    Parameters
    ----------
    seed : None, int, numpy.random.SeedSequence or numpy.random.Generator
        ``None``: a fresh, OS-seeded ``default_rng()``. An int (>= 0) or a ``SeedSequence``:
        ``default_rng(seed)``, reproducible. A ``Generator`` is returned as is (not copied), so
        drawing from the result advances the caller's generator.

    Returns
    -------
    numpy.random.Generator
    """
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None or isinstance(seed, np.random.SeedSequence):
        return np.random.default_rng(seed)
    if isinstance(seed, numbers.Integral) and not isinstance(seed, bool):
        if seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed}")
        return np.random.default_rng(int(seed))
    raise TypeError(
        f"seed must be None, an int, a SeedSequence or a Generator, not {type(seed).__name__}"
    )


def noise_sigma(mu: float, scaling: str, cell_volume: float | np.ndarray) -> float | np.ndarray:
    r"""Per-cell noise amplitude :math:`\sigma` for the noise strength :math:`\mu`.

    Parameters
    ----------
    mu : float
        Noise strength of the model, :math:`\mu \ge 0` (the paper's :math:`\mu = 5\times10^{-2}`),
        in the model's units of (density)^{1/2} time^{-1/2} for ``"lattice"`` and
        (density)^{1/2} length^{d/2} time^{-1/2} for ``"continuum"``.
    scaling : {"lattice", "continuum"}
        ``"lattice"``: :math:`\sigma = \mu`, one noise of strength :math:`\mu` per lattice
        site, as in the paper (the result then depends on the grid). ``"continuum"``:
        :math:`\sigma = \mu/\sqrt{V_\text{cell}}`, the grid-independent discretisation of
        space-time white noise (a cell average of white noise has variance :math:`1/V_\text{cell}`).
    cell_volume : float or ndarray
        Volume (area in 2D, length in 1D) of one mesh cell, > 0, in length^d; or the volume of
        every cell of an unstructured mesh (``"continuum"`` only: one noise per site means
        nothing on cells of unequal sizes).

    Returns
    -------
    float or ndarray
        :math:`\sigma` (per cell for an array of volumes) to pass to :func:`dornic` or
        :func:`demographic_step`.

    Raises
    ------
    ValueError
        Unknown ``scaling``, ``mu < 0``, a non-positive or non-finite ``cell_volume``, or
        volumes per cell with ``"lattice"``.
    """
    mu = float(mu)
    if not (math.isfinite(mu) and mu >= 0.0):
        raise ValueError(f"noise strength mu must be finite and >= 0, got {mu}")
    if np.ndim(cell_volume):
        vol = np.asarray(cell_volume, dtype=float)
        if not (np.all(np.isfinite(vol)) and np.all(vol > 0.0)):
            raise ValueError("cell volumes must be finite and > 0")
        if scaling != "continuum":
            raise ValueError(
                f"noise scaling {scaling!r} with a volume per cell: only 'continuum' is defined "
                "on cells of unequal sizes"
            )
        return mu / np.sqrt(vol)
    cell_volume = float(cell_volume)
    if not (math.isfinite(cell_volume) and cell_volume > 0.0):
        raise ValueError(f"cell_volume must be finite and > 0, got {cell_volume}")
    if scaling == "lattice":
        return mu
    if scaling == "continuum":
        return mu / math.sqrt(cell_volume)
    raise ValueError(f"noise scaling must be 'lattice' or 'continuum', got {scaling!r}")


# ----------------------------------------------------------------------------------------------
# validation helpers (each error is one line)


def _check_dt(dt: float, who: str) -> float:
    if np.ndim(dt) != 0:
        raise ValueError(f"{who}: dt must be a scalar, got an array of shape {np.shape(dt)}")
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"{who}: dt must be finite and > 0, got {dt}")
    return dt


def _check_field(v: ArrayLike, name: str, who: str, shape: tuple[int, ...] | None = None):
    """float64 view/copy of ``v``; refuse non-finite or negative entries, or a wrong shape."""
    arr = np.asarray(v, dtype=_F64)
    if shape is not None and np.broadcast_shapes(arr.shape, shape) != shape:
        raise ValueError(f"{who}: {name} of shape {arr.shape} does not broadcast to {shape}")
    if arr.size:
        lo = arr.min()
        hi = arr.max()
        # NaN propagates through min/max and fails both comparisons.
        if not (lo >= 0.0 and hi < np.inf):
            bad = "non-finite" if not (np.isfinite(lo) and np.isfinite(hi)) else "negative"
            raise ValueError(f"{who}: {name} must be finite and >= 0, found {bad} values")
    return arr


def _phi(z):
    """(e^z - 1)/z with phi(0) = 1, without cancellation (scalar or array)."""
    if np.ndim(z) == 0:
        z = float(z)
        return 1.0 if z == 0.0 else math.expm1(z) / z
    out = np.ones_like(z)
    nz = z != 0.0
    out[nz] = np.expm1(z[nz]) / z[nz]
    return out


def _exact_step(x: np.ndarray, s2dt, z, rng: np.random.Generator) -> np.ndarray:
    """Dornic draw for 1-D arrays of active cells (x > 0, s2dt = sigma^2 dt > 0).

    ``z = a*dt`` (scalar or array like x), or None for a = 0. Returns a new array x*.
    """
    if z is None:
        lam = 2.0 / s2dt
        m = lam * x
    else:
        lam = 2.0 / (s2dt * _phi(z))
        m = (2.0 * x) / (s2dt * _phi(-z))
    try:
        n = rng.poisson(m)
    except ValueError:  # numpy refuses Poisson means above ~9.2e18
        raise ValueError(
            f"dornic: Poisson mean lam*x*e^(a dt) up to {np.max(m):.3g} is beyond numpy's range; "
            "the noise is negligible there (sigma^2 dt << x): use a larger sigma or no noise"
        ) from None
    k = np.count_nonzero(n)
    if k == n.size:
        g = rng.standard_gamma(n)
    else:
        g = np.zeros(n.shape, dtype=_F64)
        if k:
            pos = np.flatnonzero(n)
            g[pos] = rng.standard_gamma(n[pos])
    # Only the cells with n > 0 need the division; doing it on all is cheaper than selecting.
    g /= lam
    return g


# ----------------------------------------------------------------------------------------------
# public steps


def dornic(
    x: ArrayLike,
    sigma: ArrayLike,
    dt: float,
    a: ArrayLike = 0.0,
    seed: SeedLike = None,
) -> np.ndarray:
    r"""One exact step of :math:`dx/dt = a\,x + \sigma\sqrt{x}\,\eta` for every element of ``x``.

    Itô equation with Gaussian white noise :math:`\eta`, integrated exactly over ``dt``
    (Dornic, Chaté & Muñoz 2005):

    .. math:: x^* = \mathrm{Gamma}\big(\mathrm{Poisson}(\lambda x e^{a\,dt})\big)/\lambda,
              \qquad \lambda = \frac{2a}{\sigma^2 (e^{a\,dt} - 1)}
              \;\xrightarrow{a\to 0}\; \frac{2}{\sigma^2 dt},

    with :math:`\mathrm{Gamma}(0) = 0`. Then :math:`E[x^*] = x e^{a\,dt}`,
    :math:`\mathrm{Var}[x^*] = \sigma^2 x e^{a\,dt}(e^{a\,dt}-1)/a` and
    :math:`P(x^* = 0) = e^{-\lambda x e^{a\,dt}}`.

    Parameters
    ----------
    x : array_like
        Current values, finite and >= 0 (a density or a fraction; any units).
    sigma : float or array_like
        Noise amplitude, >= 0, broadcastable to ``x`` (units of x^{1/2} time^{-1/2}).
        Where ``sigma == 0`` the step is deterministic, :math:`x e^{a\,dt}`.
    dt : float
        Step length, > 0 (time).
    a : float or array_like, optional
        Linear growth rate (1/time), any sign, broadcastable to ``x``. Default 0.
    seed : None, int, SeedSequence or Generator, optional
        Random source, see :func:`as_generator`; a Generator is advanced.

    Returns
    -------
    numpy.ndarray
        New float64 array of ``x``'s shape.

    Raises
    ------
    ValueError
        ``x < 0``, ``sigma < 0``, ``dt <= 0``, non-finite input, ``a*dt > 700``, or ``sigma``/``a``
        not broadcastable to ``x``'s shape.

    Notes
    -----
    Random numbers: one Poisson variate per element with ``x > 0`` and ``sigma > 0``, and one Gamma
    variate per non-zero Poisson result; elements with ``x == 0`` or ``sigma == 0`` draw nothing
    (an all-zero ``x`` leaves the generator untouched).
    """

    def prepare(shape):
        rng = as_generator(seed)
        return lambda active, x_act, s2dt, z_act: _exact_step(x_act, s2dt, z_act, rng)

    return _dornic_frame(x, sigma, dt, a, "dornic", prepare)


def _dornic_frame(x, sigma, dt: float, a, who: str, prepare) -> np.ndarray:
    r"""The Dornic step around its random draws, shared by `dornic` and
    `pdebact.noise.keyed.keyed_dornic`: the argument checks, the deterministic value
    :math:`x e^{a\,dt}` kept where nothing is drawn, and the active elements (x > 0, σ > 0).

    ``prepare(shape)`` is called once the fields are checked (the caller's own checks: the
    generator, or the key, step and ids) and returns ``draw(active, x, s2dt, z)``, the new values
    of the active elements: ``active`` their mask, ``x`` their values, ``s2dt`` = σ² dt (float or
    array), ``z`` = a dt (None where a = 0 everywhere, float or array).
    """
    dt = _check_dt(dt, who)
    xa = _check_field(x, "x", who)
    shape = xa.shape
    sig = _check_field(sigma, "sigma", who, shape)
    av = np.asarray(a, dtype=_F64)
    if np.broadcast_shapes(av.shape, shape) != shape:
        raise ValueError(f"{who}: a of shape {av.shape} does not broadcast to {shape}")
    if av.size and not np.isfinite(av).all():
        raise ValueError(f"{who}: a must be finite")
    draw = prepare(shape)

    zero_a = av.size == 0 or not av.any()
    z = None if zero_a else av * dt
    if z is not None and z.max() > _MAX_ADT:
        raise ValueError(f"{who}: a*dt = {z.max():.3g} > {_MAX_ADT:g}, e^(a dt) would overflow")

    out = np.empty(shape, dtype=_F64)
    if z is None:
        out[...] = xa
    else:
        np.multiply(xa, np.exp(z), out=out)  # deterministic value, kept where sigma == 0

    active = xa > 0.0
    if sig.ndim:
        active &= sig > 0.0
    elif not sig > 0.0:
        return out
    if not active.any():
        return out

    x_act = xa[active]
    if sig.ndim:
        s2dt = np.broadcast_to(sig, shape)[active]
        s2dt *= s2dt
        s2dt *= dt
    else:
        s2dt = float(sig) ** 2 * dt
    z_act = None
    if z is not None:
        z_act = np.broadcast_to(z, shape)[active] if z.ndim else float(z)
    out[active] = draw(active, x_act, s2dt, z_act)
    return out


def demographic_step(
    rho_b: ArrayLike,
    c: ArrayLike,
    sigma: ArrayLike,
    dt: float,
    rng: SeedLike,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    r"""The model's noise step (`pdebact.models.continuum`, step 1): bacteria and nutrient
    exchanged at fixed total.

    With :math:`\rho = \rho_B + c` and :math:`u = \rho_B/\rho` the step integrates, at fixed
    :math:`\rho`, the Itô equation

    .. math:: \frac{du}{dt} = \sigma\sqrt{u(1-u)}\,\eta

    in the paper's approximation :math:`\sqrt{u(1-u)} \approx \sqrt{u}` for :math:`u \le 1/2`,
    :math:`\sqrt{1-u}` for :math:`u > 1/2`: :math:`x = \min(u, 1-u)` gets one exact
    Dornic step with :math:`a = 0` (the law of :func:`dornic`,
    :math:`\lambda = 2/(\sigma^2 dt)`), then
    :math:`u^* = x^*` (or :math:`1 - x^*`), clipped to :math:`[0, 1]` (:math:`x^*` is unbounded
    above; the clip leaves :math:`\rho` untouched), :math:`\rho_B = \rho u^*`,
    :math:`c = \rho - \rho_B`. Hence :math:`E[u^*] = u` (martingale),
    :math:`\mathrm{Var}[u^*] = \sigma^2 \min(u, 1-u)\,dt` (before the clip), both fields stay
    >= 0 and :math:`\rho_B + c` equals :math:`\rho` to round-off.

    Parameters
    ----------
    rho_b, c : array_like
        Bacteria density and nutrient concentration per cell (same units, any equal shapes,
        e.g. flat FiPy cell arrays), finite and >= 0.
    sigma : float or array_like
        Noise amplitude of the fraction u, >= 0 (time^{-1/2}), broadcastable to the fields; see
        :func:`noise_sigma`. Cells with ``sigma == 0`` are left unchanged.
    dt : float
        Step length, > 0 (time).
    rng : numpy.random.Generator (or a seed, see :func:`as_generator`)
        Random source; it is advanced by exactly the draws described below.
    out : tuple of two float64 ndarrays, optional
        ``(rb_out, c_out)`` of the fields' shape to write into; they may be the input arrays
        themselves (in-place update). Default: new arrays.

    Returns
    -------
    (rho_b_new, c_new) : tuple of numpy.ndarray
        float64 arrays of the input shape (``out`` itself if given).

    Raises
    ------
    ValueError
        Negative or non-finite fields, mismatched shapes, ``sigma < 0``, ``dt <= 0`` or bad ``out``.

    Notes
    -----
    Active cells are those with :math:`\rho_B > 0` and :math:`c > 0` (so :math:`0 < u < 1`,
    :math:`\rho > 0`) and :math:`\sigma > 0`; the others (:math:`u` exactly 0 or 1, or
    :math:`\rho = 0`) are copied unchanged and draw no random numbers, so a field without active
    cells leaves ``rng`` untouched. Each active cell gets a Poisson count n of mean
    :math:`m = \lambda x` and, if n > 0, one Gamma variate, cell by cell in C order: for m < 10 n
    is the number of points of one unit-rate Poisson process (standard exponential gaps) that fall
    in the cell's interval of length m along the active cells, for m ≥ 10 one ``poisson(m)`` draw
    (see the module docstring and `pdebact.noise.kernels.demographic`); either way the counts are
    independent Poisson(m), as with one Poisson draw per cell. The minority species is computed
    as :math:`\rho x^*` and the majority one as :math:`\rho - \rho x^*`, which equals the
    formulas above and keeps a small :math:`c` (or :math:`\rho_B`) accurate to relative
    round-off. One compiled pass over the cells, in place; no temporaries of the field's size
    (except for non-contiguous inputs or a per-cell ``sigma``).
    """
    rng = as_generator(rng)

    def draw(rb_k, c_k, s2dt, shape):
        _check_poisson_range(rb_k, c_k, s2dt)
        kernels.demographic(rb_k, c_k, s2dt, rng)

    return _demographic_frame(rho_b, c, sigma, dt, out, "demographic_step", draw)


def _demographic_frame(rho_b, c, sigma, dt, out, who: str, draw) -> tuple[np.ndarray, np.ndarray]:
    r"""What every demographic step shares: the argument checks, the output buffers (copies of
    the untouched cells), :math:`\sigma^2 dt`, flat C-order views for the kernel, and the copy
    back; ``draw(rb_k, c_k, s2dt, shape)`` updates the flat fields in place
    (`demographic_step`, `pdebact.noise.keyed.keyed_demographic_step`)."""
    dt = _check_dt(dt, who)
    rb = _check_field(rho_b, "rho_b", who)
    shape = rb.shape
    cc = np.asarray(c, dtype=_F64)
    if cc.shape != shape:
        raise ValueError(f"{who}: rho_b {shape} and c {cc.shape} must have the same shape")
    cc = _check_field(cc, "c", who)
    sig = _check_field(sigma, "sigma", who, shape)

    if out is not None:
        rb_out, c_out = _check_out(out, shape, who)
        # Copy the untouched cells; guard against an output aliasing the *other* input.
        if np.may_share_memory(rb_out, cc) or np.may_share_memory(c_out, rb):
            rb, cc = rb.copy(), cc.copy()
        if rb_out is not rb:
            np.copyto(rb_out, rb)
        if c_out is not cc:
            np.copyto(c_out, cc)
    else:
        rb_out, c_out = rb.copy(), cc.copy()

    if sig.ndim == 0:
        if not sig > 0.0:
            return rb_out, c_out
        s2dt = np.full(1, float(sig) ** 2 * dt)
    else:
        s2dt = np.ascontiguousarray(np.broadcast_to(sig, shape), dtype=_F64).reshape(-1)
        s2dt = s2dt * s2dt
        s2dt *= dt
    # the kernel works in place on flat C-order arrays: views where possible, else copies
    rb_k = rb_out.reshape(-1) if rb_out.flags.c_contiguous else np.ascontiguousarray(rb_out)
    c_k = c_out.reshape(-1) if c_out.flags.c_contiguous else np.ascontiguousarray(c_out)
    rb_k, c_k = rb_k.reshape(-1), c_k.reshape(-1)
    draw(rb_k, c_k, s2dt, shape)
    if not np.shares_memory(rb_k, rb_out):
        rb_out[...] = rb_k.reshape(shape)
    if not np.shares_memory(c_k, c_out):
        c_out[...] = c_k.reshape(shape)
    return rb_out, c_out


# numpy's Generator.poisson refuses means above this (int64 range less 10 standard deviations)
_POISSON_MAX = float(np.iinfo(np.int64).max - 10.0 * np.sqrt(np.iinfo(np.int64).max))


def _check_poisson_range(
    rb: np.ndarray,
    c: np.ndarray,
    s2dt: np.ndarray,
    who: str = "demographic_step",
    limit: float = _POISSON_MAX,
    range_name: str = "numpy's range",
) -> None:
    """Refuse, before anything changes, a Poisson mean m = 2x/(σ² dt) above ``limit``.

    Since x = min(u, 1 − u) ≤ 1/2, m ≤ 1/(σ² dt): only a tiny σ² dt needs the cell-wise check.
    ``who`` and ``range_name`` name the step and its sampler's range in the message.
    """
    positive = s2dt[s2dt > 0.0]
    if positive.size == 0 or 1.0 / positive.min() <= limit:
        return
    active = (rb > 0.0) & (c > 0.0) & (s2dt > 0.0)
    if not active.any():
        return
    s = s2dt if s2dt.size == 1 else s2dt[active]
    m = 2.0 * np.minimum(rb[active], c[active]) / (rb[active] + c[active]) / s
    if m.max() > limit:
        raise ValueError(
            f"{who}: Poisson mean lam*x up to {m.max():.3g} is beyond {range_name}; "
            "the noise is negligible there (sigma^2 dt << x): use a larger sigma or no noise"
        )


def _check_out(out, shape: tuple[int, ...], who: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        rb_out, c_out = out
    except (TypeError, ValueError):
        raise ValueError(f"{who}: out must be a pair (rb_out, c_out) of arrays") from None
    for name, arr in (("rb_out", rb_out), ("c_out", c_out)):
        if not isinstance(arr, np.ndarray) or arr.dtype != _F64 or arr.shape != shape:
            raise ValueError(f"{who}: {name} must be a float64 ndarray of shape {shape}")
        if not arr.flags.writeable:
            raise ValueError(f"{who}: {name} is read-only")
    if np.may_share_memory(rb_out, c_out):
        raise ValueError(f"{who}: rb_out and c_out must not overlap")
    return rb_out, c_out
