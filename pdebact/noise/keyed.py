r"""Counter-based noise keyed by (seed, step, global cell id): partition-independent Dornic steps.

:mod:`pdebact.noise.stream` draws the Dornic step from one ``numpy.random.Generator`` over the
active cells in C order, so the number a cell receives depends on how many active cells come before
it: split the grid over MPI ranks and the noise changes. Here every random number is a *pure
function* of ``(seed, step, gid, j)`` - the run's seed, the step number, the cell's global id and
the index ``j`` of the draw within that cell - so a cell gets the same numbers whichever rank owns
it, in whatever order the cells are visited, and a block-by-block computation equals the whole-grid
one bit for bit.

Generator
---------
Philox-4x32-10 (Salmon, Moraes, Dror & Shaw 2011), the counter-based generator of Random123,
cuRAND and JAX: a 10-round keyed bijection of a 128-bit counter. One round maps the counter words
:math:`(c_0, c_1, c_2, c_3)` with key :math:`(k_0, k_1)` to

.. math:: (\mathrm{hi}(M_1 c_2) \oplus c_1 \oplus k_0,\; \mathrm{lo}(M_1 c_2),\;
          \mathrm{hi}(M_0 c_0) \oplus c_3 \oplus k_1,\; \mathrm{lo}(M_0 c_0)),

with :math:`M_0 = \mathtt{D2511F53_{16}}`, :math:`M_1 = \mathtt{CD9E8D57_{16}}` (hi/lo: upper and
lower 32 bits of the 64-bit product), and the key is bumped by
:math:`(\mathtt{9E3779B9_{16}}, \mathtt{BB67AE85_{16}})` between rounds. Here

* key :math:`(k_0, k_1)` = low and high 32 bits of ``seed`` (:math:`0 \le` seed :math:`< 2^{64}`),
* counter :math:`(c_0, c_1, c_2, c_3) = (j, \text{step}, \text{gid} \bmod 2^{32},
  \lfloor \text{gid}/2^{32} \rfloor)` (:math:`0 \le` step :math:`< 2^{32}`,
  :math:`0 \le` gid :math:`< 2^{63}`, :math:`0 \le j < 2^{32}`),

and the ``j``-th uniform of a cell is built from the first two output words
:math:`w = 2^{32} w_0 + w_1`:

.. math:: U_j = \big(\lfloor w / 2^{12} \rfloor + \tfrac12\big)\, 2^{-52} \in (0, 1),

never 0 or 1, so :math:`\log U` and :math:`\log(1 - U)` are finite. :func:`philox4x32_reference`
and :func:`uniform_reference` are plain-numpy implementations of the same generator, used by the
tests to check the numba kernels bit for bit (and checked themselves against Random123's
known-answer vectors).

Samplers (exact)
----------------
Within one cell the Poisson sampler uses the draws :math:`j = 0, 1, 2, \dots` and the Gamma
sampler the draws :math:`j = 2^{31}, 2^{31} + 1, \dots`, so the two never share a number.

* :math:`\mathrm{Poisson}(m)`: for :math:`m < 10` sequential inversion (one uniform:
  the smallest :math:`k` with :math:`U \le \sum_{i \le k} e^{-m} m^i / i!`); for
  :math:`m \ge 10` PTRS, the transformed rejection with squeeze of Hörmann (1993) (two uniforms
  per trial, about 1.1 trials), whose acceptance test uses :math:`\log p(k) =
  -\mathrm{stirlerr}(k) - \mathrm{bd0}(k, m) - \tfrac12\log(2\pi k)` (Loader 2000) instead of
  :math:`-m + k\log m - \log k!`, whose cancellation error :math:`\approx 2\cdot10^{-16}\,
  m\log m` is 0.006 at :math:`m = 10^{12}` and exceeds 1 above :math:`m \approx 10^{14}`.
* :math:`\mathrm{Gamma}(n, 1)` for an integer shape :math:`n`: 0 for :math:`n = 0`;
  :math:`-\log(U_1 \cdots U_n)` (sum of exponentials) for :math:`n \le 3`; otherwise
  Marsaglia & Tsang (2000): :math:`d = n - 1/3`, :math:`c = 1/\sqrt{9d}`, a normal :math:`Z`
  (Box-Muller, :math:`Z = \sqrt{-2\log U_1}\cos 2\pi U_2`), :math:`V = (1 + cZ)^3`, accept
  :math:`dV` if :math:`U_3 < 1 - 0.0331 Z^4` or :math:`\log U_3 < Z^2/2 + d(1 - V + \log V)`
  (with :math:`1 - V + \log V = 3\,\mathrm{log1p}(cZ) - cZ(3 + 3cZ + c^2Z^2)`, accurate for
  large :math:`d`). Three uniforms per trial, about 1.02 trials.

Dornic step
-----------
:func:`keyed_dornic` and :func:`keyed_demographic_step` are :func:`pdebact.noise.stream.dornic` and
:func:`pdebact.noise.stream.demographic_step` with the Poisson and Gamma draws taken from these
keyed streams: the same Poisson-Gamma exact step :math:`x^* = \mathrm{Gamma}(\mathrm{Poisson}(m))
/\lambda`, :math:`\lambda = 2/(\sigma^2 dt\,\varphi(a\,dt))`, :math:`m = 2x/(\sigma^2 dt\,
\varphi(-a\,dt))`, :math:`\varphi(z) = (e^z - 1)/z`, the same :math:`\sqrt{u}` /
:math:`\sqrt{1-u}` halves, the same clip and the same rule that cells with :math:`u \in \{0, 1\}`,
:math:`x = 0` or :math:`\sigma = 0` draw nothing (here: are not evaluated; drawing is stateless,
so skipping a cell changes no other cell). The results differ from :mod:`pdebact.noise.stream` only
in *which* random numbers are used, not in their law. One Dornic step costs about 0.1-0.3 µs per
active cell (one core).

Two noise processes drawn in the same step must not share a ``seed``: with equal
``(seed, step, gid)`` they would get the same numbers. Give each its own seed (e.g. from
``numpy.random.SeedSequence(run_seed).spawn(k)[i].generate_state(1, numpy.uint64)[0]``).

References
----------
.. [1] J. K. Salmon, M. A. Moraes, R. O. Dror and D. E. Shaw, "Parallel random numbers: as easy as
   1, 2, 3", SC11 (2011).
.. [2] W. Hörmann, "The transformed rejection method for generating Poisson random variables",
   Insurance: Mathematics and Economics 12, 39-45 (1993).
.. [3] C. Loader, "Fast and accurate computation of binomial probabilities" (2000).
.. [4] G. Marsaglia and W. W. Tsang, "A simple method for generating gamma variables",
   ACM Trans. Math. Softw. 26, 363-372 (2000).
.. [5] I. Dornic, H. Chaté and M. A. Muñoz, Phys. Rev. Lett. 94, 100601 (2005).
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from .kernels import put_minority
from .stream import _check_poisson_range as _check_range
from .stream import _demographic_frame, _dornic_frame, _phi  # shared

__all__ = [
    "GAMMA_J0",
    "MAX_POISSON_MEAN",
    "MAX_STEP",
    "keyed_demographic_step",
    "keyed_dornic",
    "keyed_poisson",
    "keyed_standard_gamma",
    "keyed_uniform",
    "philox4x32",
    "philox4x32_reference",
    "uniform_reference",
]

_F64 = np.float64
_U64 = np.uint64

#: First draw index ``j`` of the Gamma sampler within a cell (the Poisson sampler starts at 0).
GAMMA_J0 = 1 << 31
#: Steps are counter words of 32 bits: ``0 <= step < MAX_STEP``.
MAX_STEP = 1 << 32
#: Largest Poisson mean accepted (results stay well inside int64).
MAX_POISSON_MEAN = 2.0**62
_MAX_SEED = 1 << 64
_MAX_GID = 1 << 63

# Philox-4x32 constants (Random123), as uint64 so that numba keeps all arithmetic unsigned.
_M0 = _U64(0xD2511F53)
_M1 = _U64(0xCD9E8D57)
_W0 = _U64(0x9E3779B9)
_W1 = _U64(0xBB67AE85)
_MASK = _U64(0xFFFFFFFF)
_S32 = _U64(32)
_S12 = _U64(12)
_ROUNDS = 10
_TWO_M52 = 2.0**-52
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_TWO_PI = 2.0 * math.pi


# ----------------------------------------------------------------------------------------------
# the generator (numba)


@njit(cache=True)
def _philox(c0, c1, c2, c3, k0, k1):
    """Philox-4x32-10 of the counter (c0..c3) with key (k0, k1); uint64 words < 2**32."""
    for _ in range(_ROUNDS):
        p0 = _M0 * c0
        p1 = _M1 * c2
        c0, c1, c2, c3 = (
            (p1 >> _S32) ^ c1 ^ k0,
            p1 & _MASK,
            (p0 >> _S32) ^ c3 ^ k1,
            p0 & _MASK,
        )
        k0 = (k0 + _W0) & _MASK
        k1 = (k1 + _W1) & _MASK
    return c0, c1, c2, c3


@njit(cache=True)
def _u01(k0, k1, step, glo, ghi, j):
    """The j-th uniform in (0, 1) of the cell (glo, ghi) at ``step`` (all uint64 words)."""
    w0, w1, _, _ = _philox(_U64(j), step, glo, ghi, k0, k1)
    w = (w0 << _S32) | w1
    return (float(w >> _S12) + 0.5) * _TWO_M52


# ----------------------------------------------------------------------------------------------
# scalar samplers (numba)


@njit(cache=True)
def _stirlerr(n):
    """log(n!) - log(sqrt(2 pi n) (n/e)^n), n >= 1 (Loader 2000)."""
    if n <= 15.0:
        return math.lgamma(n + 1.0) - (n + 0.5) * math.log(n) + n - _LOG_SQRT_2PI
    nn = n * n
    s0 = 1.0 / 12.0
    s1 = 1.0 / 360.0
    s2 = 1.0 / 1260.0
    s3 = 1.0 / 1680.0
    s4 = 1.0 / 1188.0
    if n > 500.0:
        return (s0 - s1 / nn) / n
    if n > 80.0:
        return (s0 - (s1 - s2 / nn) / nn) / n
    if n > 35.0:
        return (s0 - (s1 - (s2 - s3 / nn) / nn) / nn) / n
    return (s0 - (s1 - (s2 - (s3 - s4 / nn) / nn) / nn) / nn) / n


@njit(cache=True)
def _bd0(x, m):
    """Deviance term x log(x/m) + m - x without cancellation (Loader 2000), x, m > 0."""
    d = x - m
    if abs(d) < 0.1 * (x + m):
        v = d / (x + m)
        s = d * v
        ej = 2.0 * x * v
        v2 = v * v
        for i in range(1, 1000):
            ej *= v2
            s1 = s + ej / (2 * i + 1)
            if s1 == s:
                return s1
            s = s1
        return s
    return x * math.log(x / m) + m - x


@njit(cache=True)
def _log_poisson_pmf(k, m):
    """log(e^-m m^k / k!) for integer k >= 0 and m > 0, accurate for any m."""
    if k == 0:
        return -m
    kf = float(k)
    return -_stirlerr(kf) - _bd0(kf, m) - 0.5 * math.log(2.0 * math.pi * kf)


@njit(cache=True)
def _poisson1(m, k0, k1, step, glo, ghi):
    """One Poisson(m) variate (int64) from draws j = 0, 1, ... of the cell."""
    if m <= 0.0:
        return 0
    if m < 10.0:
        # inversion: the smallest k with U <= F(k)
        u = _u01(k0, k1, step, glo, ghi, 0)
        p = math.exp(-m)
        f = p
        k = 0
        while u > f:
            k += 1
            p *= m / k
            f_new = f + p
            if f_new == f:  # F(k) has reached 1 in floating point: U is in the far tail
                break
            f = f_new
        return k
    # PTRS (Hormann 1993), as in numpy's random_poisson_ptrs, with an accurate log pmf
    slam = math.sqrt(m)
    b = 0.931 + 2.53 * slam
    a = -0.059 + 0.02483 * b
    log_invalpha = math.log(1.1239 + 1.1328 / (b - 3.4))
    vr = 0.9277 - 3.6224 / (b - 2.0)
    j = 0
    while True:
        uu = _u01(k0, k1, step, glo, ghi, j) - 0.5
        v = _u01(k0, k1, step, glo, ghi, j + 1)
        j += 2
        us = 0.5 - abs(uu)
        kf = math.floor((2.0 * a / us + b) * uu + m + 0.43)
        if us >= 0.07 and v <= vr:
            return np.int64(kf)
        if kf < 0.0 or (us < 0.013 and v > us):
            continue
        k = np.int64(kf)
        if math.log(v) + log_invalpha - math.log(a / (us * us) + b) <= _log_poisson_pmf(k, m):
            return k


@njit(cache=True)
def _gamma1(n, k0, k1, step, glo, ghi):
    """One Gamma(shape n, scale 1) variate for an integer n >= 0 (0.0 for n = 0)."""
    if n <= 0:
        return 0.0
    j = GAMMA_J0
    if n <= 3:
        prod = 1.0
        for i in range(n):
            prod *= _u01(k0, k1, step, glo, ghi, j + i)
        return -math.log(prod)
    d = float(n) - 1.0 / 3.0
    c = 1.0 / math.sqrt(9.0 * d)
    while True:
        u1 = _u01(k0, k1, step, glo, ghi, j)
        u2 = _u01(k0, k1, step, glo, ghi, j + 1)
        u3 = _u01(k0, k1, step, glo, ghi, j + 2)
        j += 3
        z = math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)
        t = c * z
        if t <= -1.0:
            continue
        v = (1.0 + t) * (1.0 + t) * (1.0 + t)
        z2 = z * z
        if u3 < 1.0 - 0.0331 * z2 * z2:
            return d * v
        # 1 - v + log v, without the cancellation of the naive form at large d
        w = 3.0 * math.log1p(t) - t * (3.0 + t * (3.0 + t))
        if math.log(u3) < 0.5 * z2 + d * w:
            return d * v


# ----------------------------------------------------------------------------------------------
# vector kernels (numba)


@njit(cache=True)
def _split_gid(g):
    gu = _U64(g)
    return gu & _MASK, gu >> _S32


@njit(cache=True)
def _uniform_kernel(k0, k1, step, gids, j, out):
    for i in range(gids.size):
        glo, ghi = _split_gid(gids[i])
        out[i] = _u01(k0, k1, step, glo, ghi, j)


@njit(cache=True)
def _poisson_kernel(m, k0, k1, step, gids, out):
    for i in range(m.size):
        glo, ghi = _split_gid(gids[i])
        out[i] = _poisson1(m[i], k0, k1, step, glo, ghi)


@njit(cache=True)
def _gamma_kernel(n, k0, k1, step, gids, out):
    for i in range(n.size):
        glo, ghi = _split_gid(gids[i])
        out[i] = _gamma1(n[i], k0, k1, step, glo, ghi)


@njit(cache=True)
def _poisson_gamma_kernel(m, k0, k1, step, gids, out):
    """out[i] = Gamma(Poisson(m[i])) of cell gids[i]: the Dornic draw before the 1/lambda."""
    for i in range(m.size):
        glo, ghi = _split_gid(gids[i])
        out[i] = _gamma1(_poisson1(m[i], k0, k1, step, glo, ghi), k0, k1, step, glo, ghi)


@njit(cache=True)
def _demographic_kernel(rb, cc, s2dt, k0, k1, step, gids):
    """The keyed demographic step in place on flat arrays; s2dt has size 1 or rb.size.

    Same arithmetic as ``pdebact.noise.kernels.demographic``: x = min(rho_b, c)/rho, lam = 2/s2dt,
    m = lam x, x* = min(Gamma(Poisson(m))/lam, 1), minority = rho x*, majority = rho - rho x*.
    """
    scalar = s2dt.size == 1
    for i in range(rb.size):
        b = rb[i]
        c = cc[i]
        if not (b > 0.0 and c > 0.0):
            continue
        s = s2dt[0] if scalar else s2dt[i]
        if not s > 0.0:
            continue
        rho = b + c
        upper = c < b  # u > 1/2
        x = (c if upper else b) / rho
        lam = 2.0 / s
        glo, ghi = _split_gid(gids[i])
        n = _poisson1(lam * x, k0, k1, step, glo, ghi)
        xs = 0.0
        if n > 0:
            xs = _gamma1(n, k0, k1, step, glo, ghi) / lam
            if xs > 1.0:
                xs = 1.0
        put_minority(rb, cc, i, xs, rho, upper)


@njit(cache=True)
def _philox_kernel(ctr, key, out):
    for i in range(ctr.shape[0]):
        r = _philox(
            _U64(ctr[i, 0]),
            _U64(ctr[i, 1]),
            _U64(ctr[i, 2]),
            _U64(ctr[i, 3]),
            _U64(key[i, 0]),
            _U64(key[i, 1]),
        )
        for w in range(4):
            out[i, w] = r[w]


# ----------------------------------------------------------------------------------------------
# argument checks: dt, fields and out buffers as in pdebact.noise.stream (its helpers); the key,
# step and global ids here


def _key(seed) -> tuple[np.uint64, np.uint64]:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise TypeError(f"seed must be an int, not {type(seed).__name__}")
    seed = int(seed)
    if not 0 <= seed < _MAX_SEED:
        raise ValueError(f"seed must be in [0, 2**64), got {seed}")
    return _U64(seed & 0xFFFFFFFF), _U64(seed >> 32)


def _step(step) -> np.uint64:
    if isinstance(step, bool) or not isinstance(step, numbers.Integral):
        raise TypeError(f"step must be an int, not {type(step).__name__}")
    step = int(step)
    if not 0 <= step < MAX_STEP:
        raise ValueError(f"step must be in [0, 2**32), got {step}")
    return _U64(step)


def _gids(gids, shape: tuple[int, ...] | None, who: str) -> np.ndarray:
    """gids as an int64 array (of ``shape`` if given), refusing negative or non-integer ids."""
    if gids is None:
        if shape is None:
            raise ValueError(f"{who}: gids are required")
        return np.arange(math.prod(shape), dtype=np.int64).reshape(shape)
    g = np.asarray(gids)
    if g.dtype.kind not in "iu":
        raise TypeError(f"{who}: gids must be integers, got dtype {g.dtype}")
    if shape is not None and g.shape != shape:
        raise ValueError(f"{who}: gids of shape {g.shape} must have the field's shape {shape}")
    if g.size:
        if g.dtype.kind == "u" and g.max() >= _MAX_GID:
            raise ValueError(f"{who}: gids must be < 2**63")
        if g.dtype.kind == "i" and g.min() < 0:
            raise ValueError(f"{who}: gids must be >= 0")
    return g.astype(np.int64, copy=False)


# ----------------------------------------------------------------------------------------------
# public samplers


def keyed_uniform(seed: int, step: int, gids: ArrayLike, j: int = 0) -> np.ndarray:
    r"""The ``j``-th uniform :math:`U_j \in (0, 1)` of each cell: a pure function of its key.

    .. math:: U_j(\text{seed}, \text{step}, \text{gid}) = \big(\lfloor w/2^{12}\rfloor
              + \tfrac12\big)\,2^{-52}, \qquad
              w = 2^{32} w_0 + w_1, \quad (w_0, w_1, \cdot, \cdot) =
              \mathrm{Philox}_{4\times32\text{-}10}\big((j, \text{step}, \text{gid}_{lo},
              \text{gid}_{hi}), (\text{seed}_{lo}, \text{seed}_{hi})\big).

    Parameters
    ----------
    seed : int
        Run seed, ``0 <= seed < 2**64`` (the Philox key).
    step : int
        Step number, ``0 <= step < 2**32``.
    gids : array_like of int
        Global cell ids, ``0 <= gid < 2**63``, any shape. Equal ids get equal numbers.
    j : int, optional
        Draw index within the cell, ``0 <= j < 2**32``. Default 0.

    Returns
    -------
    numpy.ndarray
        float64 array of ``gids``' shape, values in :math:`[2^{-53}, 1 - 2^{-53}]`.
    """
    k0, k1 = _key(seed)
    st = _step(step)
    if not 0 <= int(j) < 1 << 32:
        raise ValueError(f"j must be in [0, 2**32), got {j}")
    g = _gids(gids, None, "keyed_uniform")
    flat = np.ascontiguousarray(g).reshape(-1)
    out = np.empty(flat.size, dtype=_F64)
    _uniform_kernel(k0, k1, st, flat, _U64(int(j)), out)
    return out.reshape(g.shape)


def keyed_poisson(m: ArrayLike, seed: int, step: int, gids: ArrayLike) -> np.ndarray:
    r"""One :math:`\mathrm{Poisson}(m)` variate per cell, from that cell's keyed stream.

    .. math:: P(n = k) = e^{-m} m^k / k!, \qquad E[n] = \mathrm{Var}[n] = m .

    Inversion for :math:`m < 10` (draw ``j = 0``), PTRS (Hörmann 1993) for :math:`m \ge 10`
    (draws ``j = 0, 1, ...``, two per trial); see the module docstring.

    Parameters
    ----------
    m : array_like of float
        Means, finite, ``0 <= m <= MAX_POISSON_MEAN`` (:math:`2^{62}`); ``m = 0`` gives 0.
    seed, step :
        As in :func:`keyed_uniform`.
    gids : array_like of int
        Global cell ids, same shape as ``m``.

    Returns
    -------
    numpy.ndarray
        int64 array of ``m``'s shape.
    """
    k0, k1 = _key(seed)
    st = _step(step)
    mm = np.asarray(m, dtype=_F64)
    if mm.size and not (mm.min() >= 0.0 and mm.max() <= MAX_POISSON_MEAN):
        raise ValueError(f"keyed_poisson: m must be finite and in [0, 2**62], got {mm.max():.3g}")
    g = _gids(gids, mm.shape, "keyed_poisson")
    out = np.empty(mm.size, dtype=np.int64)
    _poisson_kernel(
        np.ascontiguousarray(mm).reshape(-1), k0, k1, st, np.ascontiguousarray(g).reshape(-1), out
    )
    return out.reshape(mm.shape)


def keyed_standard_gamma(n: ArrayLike, seed: int, step: int, gids: ArrayLike) -> np.ndarray:
    r"""One :math:`\mathrm{Gamma}(n, 1)` variate per cell for integer shapes :math:`n \ge 0`.

    .. math:: p(g) = \frac{g^{n-1} e^{-g}}{(n-1)!}, \qquad E[g] = \mathrm{Var}[g] = n,
              \qquad \mathrm{Gamma}(0) \equiv 0 .

    :math:`-\log(U_1\cdots U_n)` for :math:`n \le 3`, Marsaglia-Tsang otherwise; draws
    ``j = GAMMA_J0, GAMMA_J0 + 1, ...`` of the cell, so ``keyed_standard_gamma(keyed_poisson(m,
    ...), ...)`` with the same key is the Poisson-Gamma (Dornic) draw.

    Parameters
    ----------
    n : array_like of int
        Shapes, ``n >= 0``.
    seed, step :
        As in :func:`keyed_uniform`.
    gids : array_like of int
        Global cell ids, same shape as ``n``.

    Returns
    -------
    numpy.ndarray
        float64 array of ``n``'s shape, >= 0 (exactly 0 where ``n == 0``).
    """
    k0, k1 = _key(seed)
    st = _step(step)
    nn = np.asarray(n)
    if nn.dtype.kind not in "iu":
        raise TypeError(f"keyed_standard_gamma: n must be integers, got dtype {nn.dtype}")
    if nn.size and nn.min() < 0:
        raise ValueError("keyed_standard_gamma: n must be >= 0")
    nn = nn.astype(np.int64, copy=False)
    g = _gids(gids, nn.shape, "keyed_standard_gamma")
    out = np.empty(nn.size, dtype=_F64)
    _gamma_kernel(
        np.ascontiguousarray(nn).reshape(-1), k0, k1, st, np.ascontiguousarray(g).reshape(-1), out
    )
    return out.reshape(nn.shape)


# ----------------------------------------------------------------------------------------------
# reference generator (plain numpy)


def philox4x32_reference(counter: ArrayLike, key: ArrayLike) -> np.ndarray:
    r"""Philox-4x32-10 in plain numpy (vectorised): the reference for the numba kernels.

    Parameters
    ----------
    counter : array_like of uint32, shape (..., 4)
        Counter words :math:`(c_0, c_1, c_2, c_3)`.
    key : array_like of uint32, shape (..., 2)
        Key words :math:`(k_0, k_1)`, broadcastable against ``counter[..., 0]``.

    Returns
    -------
    numpy.ndarray
        uint32 array of shape (..., 4): the output words.
    """
    ctr = np.asarray(counter).astype(np.uint64)
    k = np.asarray(key).astype(np.uint64)
    c0, c1, c2, c3 = (ctr[..., i] for i in range(4))
    k0, k1 = k[..., 0], k[..., 1]
    mask = np.uint64(0xFFFFFFFF)
    s32 = np.uint64(32)
    for _ in range(_ROUNDS):
        p0 = np.uint64(0xD2511F53) * c0
        p1 = np.uint64(0xCD9E8D57) * c2
        c0, c1, c2, c3 = (p1 >> s32) ^ c1 ^ k0, p1 & mask, (p0 >> s32) ^ c3 ^ k1, p0 & mask
        k0 = (k0 + np.uint64(0x9E3779B9)) & mask
        k1 = (k1 + np.uint64(0xBB67AE85)) & mask
    return np.stack(np.broadcast_arrays(c0, c1, c2, c3), axis=-1).astype(np.uint32)


def philox4x32(counter: ArrayLike, key: ArrayLike) -> np.ndarray:
    """Philox-4x32-10 by the numba kernel; same arguments and result as the reference.

    Parameters
    ----------
    counter : array_like of uint32, shape (N, 4)
    key : array_like of uint32, shape (N, 2)

    Returns
    -------
    numpy.ndarray
        uint32 array of shape (N, 4).
    """
    ctr = np.ascontiguousarray(counter, dtype=np.uint32).reshape(-1, 4).astype(np.uint64)
    k = np.ascontiguousarray(np.broadcast_to(key, (ctr.shape[0], 2)), dtype=np.uint64)
    out = np.empty(ctr.shape, dtype=np.uint64)
    _philox_kernel(ctr, k, out)
    return out.astype(np.uint32)


def uniform_reference(seed: int, step: int, gids: ArrayLike, j: ArrayLike = 0) -> np.ndarray:
    """:func:`keyed_uniform` computed with :func:`philox4x32_reference` (plain numpy).

    ``j`` may be an array broadcastable against ``gids`` (several draws of a cell at once).
    """
    k0, k1 = _key(seed)
    st = _step(step)
    g, jj = np.broadcast_arrays(np.asarray(gids, dtype=np.uint64), np.asarray(j, dtype=np.uint64))
    ctr = np.stack(
        [jj, np.full(g.shape, st, dtype=np.uint64), g & np.uint64(0xFFFFFFFF), g >> np.uint64(32)],
        axis=-1,
    )
    key = np.array([k0, k1], dtype=np.uint64)
    w = philox4x32_reference(ctr, key).astype(np.uint64)
    x = (w[..., 0] << np.uint64(32)) | w[..., 1]
    return ((x >> np.uint64(12)).astype(_F64) + 0.5) * _TWO_M52


# ----------------------------------------------------------------------------------------------
# Dornic steps


def _keyed_exact_step(x, s2dt, z, k0, k1, st, gids) -> np.ndarray:
    """Keyed Dornic draw for 1-D arrays of active cells; same formulas as noise._exact_step."""
    if z is None:
        lam = 2.0 / s2dt
        m = lam * x
    else:
        lam = 2.0 / (s2dt * _phi(z))
        m = (2.0 * x) / (s2dt * _phi(-z))
    mmax = float(np.max(m))
    if not mmax <= MAX_POISSON_MEAN:
        raise ValueError(
            f"keyed_dornic: Poisson mean lam*x*e^(a dt) up to {mmax:.3g} is beyond 2**62; "
            "the noise is negligible there (sigma^2 dt << x): use a larger sigma or no noise"
        )
    m = np.ascontiguousarray(m, dtype=_F64)
    g = np.empty(m.size, dtype=_F64)
    _poisson_gamma_kernel(m, k0, k1, st, np.ascontiguousarray(gids, dtype=np.int64), g)
    g /= lam
    return g


def keyed_dornic(
    x: ArrayLike,
    sigma: ArrayLike,
    dt: float,
    a: ArrayLike = 0.0,
    *,
    seed: int,
    step: int,
    gids: ArrayLike | None = None,
) -> np.ndarray:
    r"""One exact step of :math:`dx/dt = a\,x + \sigma\sqrt{x}\,\eta`, noise keyed per cell.

    The mathematics of :func:`pdebact.noise.stream.dornic`:

    .. math:: x^* = \mathrm{Gamma}\big(\mathrm{Poisson}(m)\big)/\lambda, \qquad
              \lambda = \frac{2}{\sigma^2 dt\,\varphi(a\,dt)}, \qquad
              m = \frac{2x}{\sigma^2 dt\,\varphi(-a\,dt)} = \lambda x e^{a\,dt},

    :math:`\varphi(z) = (e^z - 1)/z`, so :math:`E[x^*] = x e^{a\,dt}`,
    :math:`\mathrm{Var}[x^*] = \sigma^2 x e^{a\,dt}(e^{a\,dt}-1)/a` (:math:`\sigma^2 x\,dt` at
    :math:`a = 0`) and :math:`P(x^* = 0) = e^{-m}`; but the Poisson and Gamma variates of the cell
    with global id ``gid`` come from the Philox stream keyed by ``(seed, step, gid)``.

    Parameters
    ----------
    x : array_like
        Current values, finite and >= 0.
    sigma : float or array_like
        Noise amplitude, >= 0, broadcastable to ``x``; ``sigma == 0``: deterministic
        :math:`x e^{a\,dt}`.
    dt : float
        Step length, > 0.
    a : float or array_like, optional
        Linear growth rate, broadcastable to ``x``, ``a*dt <= 700``. Default 0.
    seed : int
        Run seed, ``0 <= seed < 2**64``.
    step : int
        Step number, ``0 <= step < 2**32``; use a new one for every call that must be
        independent of the previous ones.
    gids : array_like of int, optional
        Global ids of ``x``'s elements, same shape as ``x``, ``0 <= gid < 2**63``. Default:
        ``arange(x.size).reshape(x.shape)`` (``x`` is the whole grid, ids in C order).

    Returns
    -------
    numpy.ndarray
        New float64 array of ``x``'s shape. Element ``i`` depends only on ``x[i]``,
        ``sigma[i]``, ``a[i]``, ``dt``, ``seed``, ``step`` and ``gids[i]``.

    Raises
    ------
    ValueError
        As :func:`pdebact.noise.stream.dornic`, plus bad ``seed``/``step``/``gids`` or a Poisson
        mean above :math:`2^{62}`.
    TypeError
        Non-integer ``seed``, ``step`` or ``gids``.
    """
    who = "keyed_dornic"

    def prepare(shape):
        k0, k1 = _key(seed)
        st = _step(step)
        gid = _gids(gids, shape, who)
        return lambda active, x_act, s2dt, z_act: _keyed_exact_step(
            x_act, s2dt, z_act, k0, k1, st, gid[active]
        )

    return _dornic_frame(x, sigma, dt, a, who, prepare)


def keyed_demographic_step(
    rho_b: ArrayLike,
    c: ArrayLike,
    sigma: ArrayLike,
    dt: float,
    *,
    seed: int,
    step: int,
    gids: ArrayLike | None = None,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    r""":func:`pdebact.noise.stream.demographic_step` with noise keyed by (seed, step, global cell
    id).

    At fixed :math:`\rho = \rho_B + c`, :math:`x = \min(u, 1-u)` with :math:`u = \rho_B/\rho`
    gets one exact Dornic step with :math:`a = 0`,

    .. math:: x^* = \mathrm{Gamma}\big(\mathrm{Poisson}(\lambda x)\big)/\lambda, \qquad
              \lambda = \frac{2}{\sigma^2 dt},

    the paper's :math:`\sqrt{u}` (:math:`u \le 1/2`) / :math:`\sqrt{1-u}` (:math:`u > 1/2`)
    approximation of :math:`du/dt = \sigma\sqrt{u(1-u)}\,\eta`; then :math:`x^*` is clipped to
    1, the minority species becomes :math:`\rho x^*` and the majority one :math:`\rho - \rho x^*`.
    Hence :math:`E[u^*] = u`, :math:`\mathrm{Var}[u^*] = \sigma^2\min(u, 1-u)\,dt` (before the
    clip), both fields stay >= 0 and :math:`\rho_B + c = \rho` to round-off.

    Parameters
    ----------
    rho_b, c : array_like
        Bacteria density and nutrient per cell, equal shapes, finite and >= 0.
    sigma : float or array_like
        Noise amplitude of u, >= 0, broadcastable to the fields (see
        :func:`pdebact.noise.stream.noise_sigma`).
    dt : float
        Step length, > 0.
    seed : int
        Run seed, ``0 <= seed < 2**64``.
    step : int
        Step number, ``0 <= step < 2**32`` (the model's step counter).
    gids : array_like of int, optional
        Global ids of the cells, same shape as the fields. Default: the fields are the whole grid,
        ids ``arange(size)`` in C order. On an MPI rank: the global ids of the rank's own cells
        (see :func:`pdebact.parallel.comm.global_ids`, or FiPy's
        ``mesh._globalNonOverlappingCellIDs``).
    out : tuple of two float64 ndarrays, optional
        ``(rb_out, c_out)`` to write into; may be the inputs themselves (in place).

    Returns
    -------
    (rho_b_new, c_new) : tuple of numpy.ndarray

    Notes
    -----
    Active cells are those with :math:`\rho_B > 0`, :math:`c > 0` and :math:`\sigma > 0`; the
    others are copied unchanged and nothing is drawn for them. Cell ``i``'s result depends only
    on its own values, ``dt``, ``seed``, ``step`` and ``gids[i]``: computing the step block by
    block (each block with its global ids) gives the whole-grid result bit for bit.
    """
    who = "keyed_demographic_step"
    k0, k1 = _key(seed)
    st = _step(step)

    def draw(rb_k, c_k, s2dt, shape):
        gid = np.ascontiguousarray(_gids(gids, shape, who)).reshape(-1)
        _check_poisson_range(rb_k, c_k, s2dt, who)
        _demographic_kernel(rb_k, c_k, s2dt, k0, k1, st, gid)

    return _demographic_frame(rho_b, c, sigma, dt, out, who, draw)


def _check_poisson_range(rb: np.ndarray, c: np.ndarray, s2dt: np.ndarray, who: str) -> None:
    """`pdebact.noise.stream`'s check of the Poisson means, with this module's sampler range
    (2**62)."""
    _check_range(rb, c, s2dt, who, MAX_POISSON_MEAN, "2**62")
