"""Tests of pdebact.noise.stream: the exact Dornic step, the demographic noise step, noise scaling.

Statistical tolerances are 5 standard errors of the estimator, with the standard error computed
from the theory (the compound Poisson-Gamma law of the step), never tuned to the data. Seeds are
fixed, so every test is deterministic.

Theory used: x* = G/lam with G = sum of N ~ Poisson(m) unit exponentials (Gamma(N), Gamma(0) = 0),
so G is compound Poisson with cumulants kappa_k = m k!: E[G] = m, Var[G] = 2m, fourth central
moment mu4[G] = kappa4 + 3 kappa2^2 = 24 m + 12 m^2, P(G = 0) = e^{-m}.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy import stats
from scipy.special import gammainc

from pdebact.noise.stream import as_generator, demographic_step, dornic, noise_sigma
from tests.solvers.test_kernels import python_demographic

N_SAMPLES = 1_000_000
N_KS = 200_000
Z = 5.0  # number of standard errors allowed


# ----------------------------------------------------------------------------------------------
# theory


def law(x0: float, sigma: float, dt: float, a: float = 0.0) -> dict[str, float]:
    """Exact moments of one Dornic step from x0 (see module docstring)."""
    z = a * dt
    lam = 2.0 / (sigma**2 * dt) if a == 0.0 else 2.0 * a / (sigma**2 * math.expm1(z))
    m = lam * x0 * math.exp(z)
    return {
        "lam": lam,
        "m": m,
        "mean": m / lam,
        "var": 2.0 * m / lam**2,
        "mu4": (24.0 * m + 12.0 * m**2) / lam**4,
        "p0": math.exp(-m),
    }


def se_mean(var: float, n: int) -> float:
    return math.sqrt(var / n)


def se_var(var: float, mu4: float, n: int) -> float:
    """Standard error of the unbiased sample variance of n iid samples."""
    return math.sqrt((mu4 - var**2 * (n - 3) / (n - 1)) / n)


def se_prob(p: float, n: int) -> float:
    return math.sqrt(p * (1.0 - p) / n)


def conditional_cdf(y: np.ndarray, m: float, lam: float) -> np.ndarray:
    """CDF of x* given x* > 0: sum_{n>=1} Pois(n; m) P(n, lam y) / (1 - e^{-m})."""
    n_max = int(stats.poisson.isf(1e-16, m)) + 1  # Poisson tail beyond n_max is < 1e-16
    t = lam * np.asarray(y, dtype=float)
    total = np.zeros_like(t)
    for n in range(1, n_max + 1):
        total += stats.poisson.pmf(n, m) * gammainc(n, t)
    return total / -math.expm1(-m)


# ----------------------------------------------------------------------------------------------
# dornic: the law of one step

SIGMA, DT = 1.0, 0.1
# (x0, a): m = lam x0 e^{a dt} is about 1 (P(0) ~ 0.35), 10, or 40 (P(0) ~ 1e-18), for a = 0,
# a > 0 (growth) and a < 0 (decay).
LAW_CASES = [
    (0.05, 0.0),
    (0.5, 0.0),
    (2.0, 0.0),
    (0.05, 2.0),
    (2.0, 2.0),
    (0.06, -3.0),
    (2.0, -3.0),
]


def test_law_helper_matches_design_formulas():
    # The variance in `law` (2m/lam^2) is the DESIGN formula sigma^2 x0 e^{a dt}(e^{a dt}-1)/a.
    for x0, a in LAW_CASES:
        th = law(x0, SIGMA, DT, a)
        z = a * DT
        var = SIGMA**2 * x0 * DT if a == 0 else SIGMA**2 * x0 * math.exp(z) * math.expm1(z) / a
        assert th["var"] == pytest.approx(var, rel=1e-12)
        assert th["mean"] == pytest.approx(x0 * math.exp(z), rel=1e-12)


@pytest.mark.parametrize(("x0", "a"), LAW_CASES)
def test_dornic_moments_and_zero_probability(x0, a):
    th = law(x0, SIGMA, DT, a)
    n = N_SAMPLES
    xs = dornic(np.full(n, x0), SIGMA, DT, a=a, seed=1234)
    assert xs.shape == (n,) and xs.dtype == np.float64
    assert (xs >= 0).all()

    mean = xs.mean()
    assert abs(mean - th["mean"]) <= Z * se_mean(th["var"], n)

    var = xs.var(ddof=1)
    assert abs(var - th["var"]) <= Z * se_var(th["var"], th["mu4"], n)

    p0 = np.count_nonzero(xs == 0.0) / n
    assert abs(p0 - th["p0"]) <= Z * se_prob(th["p0"], n)


@pytest.mark.parametrize(("x0", "a"), [(0.15, 0.0), (0.15, 2.0), (0.2, -3.0)])
def test_dornic_continuous_part_ks(x0, a):
    th = law(x0, SIGMA, DT, a)
    assert 2.0 < th["m"] < 4.0  # a genuine mixture of several Gamma laws
    xs = dornic(np.full(N_KS, x0), SIGMA, DT, a=a, seed=99)
    y = xs[xs > 0]
    res = stats.kstest(y, lambda v: conditional_cdf(v, th["m"], th["lam"]))
    assert res.pvalue > 1e-3


def test_ks_rejects_wrong_law():
    # Same comparison, but the samples come from a step with sigma doubled: must be rejected.
    x0, a = 0.15, 0.0
    th = law(x0, SIGMA, DT, a)
    xs = dornic(np.full(N_KS, x0), 2.0 * SIGMA, DT, a=a, seed=99)
    y = xs[xs > 0]
    res = stats.kstest(y, lambda v: conditional_cdf(v, th["m"], th["lam"]))
    assert res.pvalue < 1e-3
    # and a subtler error, sigma 5% too large, is still detected by the conditional law alone
    xs = dornic(np.full(N_KS, x0), 1.05 * SIGMA, DT, a=a, seed=99)
    res = stats.kstest(xs[xs > 0], lambda v: conditional_cdf(v, th["m"], th["lam"]))
    assert res.pvalue < 1e-3


def test_dornic_draws_one_poisson_per_active_cell_and_gamma_only_for_nonzero():
    # A reference implementation that draws exactly Poisson(m) for every cell with x > 0 (C
    # order), then Gamma(n) for the cells with n > 0, must give the same numbers and leave the
    # generator in the same state.
    x = np.array([[0.0, 0.01, 0.3, 0.0], [1e-4, 2.0, 0.0, 0.05]])
    sigma, dt, a = 1.5, 0.2, 0.7
    th_lam = 2 * a / (sigma**2 * math.expm1(a * dt))
    rng = np.random.default_rng(5)
    ref = np.random.default_rng(5)
    got = dornic(x, sigma, dt, a=a, seed=rng)

    act = x > 0
    n = ref.poisson(th_lam * x[act] * math.exp(a * dt))
    assert 0 < np.count_nonzero(n) < n.size  # both kinds of cells are present
    g = np.zeros(n.shape)
    g[n > 0] = ref.standard_gamma(n[n > 0])
    want = np.zeros_like(x)
    want[act] = g / th_lam
    assert_allclose(got, want, rtol=1e-14, atol=0)
    assert rng.bit_generator.state == ref.bit_generator.state


# ----------------------------------------------------------------------------------------------
# dornic: deterministic properties


def test_dornic_small_a_has_no_cancellation():
    x = np.linspace(0.0, 3.0, 10_001)
    base = dornic(x, 0.8, 0.05, a=0.0, seed=3)
    for a in (1e-300, 1e-12, -1e-12):
        # A naive 2a/(sigma^2 (exp(a dt) - 1)) is wrong by ~1e-3 relative at a dt = 5e-14.
        assert_allclose(dornic(x, 0.8, 0.05, a=a, seed=3), base, rtol=1e-11, atol=0)


def test_dornic_sigma_broadcasting():
    x = np.tile(np.linspace(0.0, 1.0, 4), (3, 1))  # shape (3, 4)
    sig_row = np.array([0.0, 1.0, 2.0, 0.5])  # broadcasts along rows
    got = dornic(x, sig_row, 0.1, a=0.3, seed=11)
    want = dornic(x, np.broadcast_to(sig_row, x.shape).copy(), 0.1, a=0.3, seed=11)
    assert got.shape == x.shape
    assert_array_equal(got, want)
    # column with sigma = 0 is deterministic
    assert_allclose(got[:, 0], x[:, 0] * math.exp(0.03), rtol=1e-15)
    sig_col = np.array([[0.0], [1.0], [2.0]])
    got = dornic(x, sig_col, 0.1, seed=11)
    assert_array_equal(got[0], x[0])
    with pytest.raises(ValueError, match="broadcast"):
        dornic(np.ones(3), np.ones((2, 3)), 0.1)
    with pytest.raises(ValueError, match="broadcast"):
        dornic(np.ones(3), 1.0, 0.1, a=np.ones(4))


def test_dornic_a_array():
    x = np.full((2, 200_000), 0.5)
    a = np.array([[-2.0], [3.0]])
    xs = dornic(x, 1.0, 0.1, a=a, seed=8)
    for row, ai in zip(xs, a[:, 0], strict=True):
        th = law(0.5, 1.0, 0.1, ai)
        assert abs(row.mean() - th["mean"]) <= Z * se_mean(th["var"], row.size)


def test_dornic_sigma_zero_is_deterministic_and_draws_nothing():
    x = np.array([0.0, 0.5, 2.0])
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    assert_allclose(dornic(x, 0.0, 0.2, a=-1.5, seed=rng), x * math.exp(-0.3), rtol=1e-15)
    assert_array_equal(dornic(x, 0.0, 0.2, seed=rng), x)
    assert rng.bit_generator.state == state


def test_dornic_zero_stays_zero_and_draws_nothing():
    x = np.array([0.0, 1.0, 0.0, 0.3])
    for a in (0.0, 2.0, -2.0):
        xs = dornic(x, 1.0, 0.1, a=a, seed=4)
        assert_array_equal(xs[x == 0], 0.0)
    rng = np.random.default_rng(2)
    state = rng.bit_generator.state
    out = dornic(np.zeros((5, 7)), np.ones(7), 0.1, a=1.0, seed=rng)
    assert_array_equal(out, 0.0)
    assert rng.bit_generator.state == state


def test_dornic_output_is_new_float_array_of_input_shape():
    x = np.arange(6).reshape(2, 3)  # int input
    xs = dornic(x, 0.5, 0.1, seed=1)
    assert xs.shape == (2, 3) and xs.dtype == np.float64
    assert xs is not x
    xf = x.astype(float)
    xs = dornic(xf, 0.0, 0.1)
    assert_array_equal(xs, xf)
    assert not np.shares_memory(xs, xf)
    scalar = dornic(0.5, 1.0, 0.1, seed=1)
    assert isinstance(scalar, np.ndarray) and scalar.shape == ()


def test_dornic_seed_reproducibility():
    x = np.linspace(0.0, 2.0, 1000)
    assert_array_equal(dornic(x, 1.0, 0.1, seed=7), dornic(x, 1.0, 0.1, seed=7))
    assert_array_equal(
        dornic(x, 1.0, 0.1, seed=np.random.SeedSequence(7)), dornic(x, 1.0, 0.1, seed=7)
    )
    assert not np.array_equal(dornic(x, 1.0, 0.1, seed=7), dornic(x, 1.0, 0.1, seed=8))


def test_dornic_generator_is_advanced():
    x = np.linspace(0.1, 2.0, 100)
    rng = np.random.default_rng(7)
    state = rng.bit_generator.state
    first = dornic(x, 1.0, 0.1, seed=rng)
    assert rng.bit_generator.state != state
    second = dornic(x, 1.0, 0.1, seed=rng)
    assert not np.array_equal(first, second)
    assert_array_equal(first, dornic(x, 1.0, 0.1, seed=7))


@pytest.mark.parametrize(
    ("x", "sigma", "dt", "a"),
    [
        ([-1.0, 1.0], 1.0, 0.1, 0.0),
        ([np.nan, 1.0], 1.0, 0.1, 0.0),
        ([np.inf], 1.0, 0.1, 0.0),
        ([1.0], -1.0, 0.1, 0.0),
        ([1.0], [np.nan], 0.1, 0.0),
        ([1.0, 1.0], [1.0, -0.5], 0.1, 0.0),
        ([1.0], 1.0, 0.0, 0.0),
        ([1.0], 1.0, -0.1, 0.0),
        ([1.0], 1.0, np.nan, 0.0),
        ([1.0], 1.0, np.inf, 0.0),
        ([1.0], 1.0, [0.1, 0.2], 0.0),
        ([1.0], 1.0, 0.1, np.nan),
        ([1.0], 1.0, 0.1, np.inf),
        ([1.0], 1.0, 1.0, 1e3),
    ],
)
def test_dornic_refuses_bad_input(x, sigma, dt, a):
    with pytest.raises(ValueError) as err:
        dornic(x, sigma, dt, a=a, seed=0)
    assert "\n" not in str(err.value) and str(err.value)


def test_as_generator():
    g = np.random.default_rng(1)
    assert as_generator(g) is g
    assert isinstance(as_generator(None), np.random.Generator)
    assert as_generator(5).random() == np.random.default_rng(5).random()
    assert as_generator(np.int64(5)).random() == np.random.default_rng(5).random()
    ss = np.random.SeedSequence(9)
    assert as_generator(ss).random() == np.random.default_rng(np.random.SeedSequence(9)).random()
    with pytest.raises(TypeError):
        as_generator(1.5)
    with pytest.raises(TypeError):
        as_generator("seed")


# ----------------------------------------------------------------------------------------------
# noise_sigma


def test_noise_sigma():
    assert noise_sigma(0.05, "lattice", 0.04) == 0.05
    assert noise_sigma(0.05, "continuum", 0.04) == pytest.approx(0.25, rel=1e-15)
    assert noise_sigma(0.05, "continuum", 1.0) == 0.05
    for bad in ("Lattice", "", "paper"):
        with pytest.raises(ValueError, match="scaling"):
            noise_sigma(0.05, bad, 0.04)
    with pytest.raises(ValueError):
        noise_sigma(0.05, "continuum", 0.0)
    with pytest.raises(ValueError):
        noise_sigma(-0.05, "lattice", 0.04)


# ----------------------------------------------------------------------------------------------
# demographic_step


def mixed_fields(seed: int, shape=(400, 500)):
    """rho_b, c >= 0 with cells where rho_b = 0, c = 0, or both (rho = 0)."""
    r = np.random.default_rng(seed)
    rb = r.exponential(1.0, shape)
    c = r.exponential(2.0, shape)
    kind = r.integers(0, 10, shape)
    rb[kind == 0] = 0.0
    c[kind == 1] = 0.0
    rb[kind == 2] = 0.0
    c[kind == 2] = 0.0
    return rb, c


def test_demographic_conserves_rho_and_positivity_with_clipping():
    rb, c = mixed_fields(1)
    rb0, c0 = rb.copy(), c.copy()
    # very strong noise: x* > 1 happens often, so the clip to [0, 1] is exercised
    rbn, cn = demographic_step(rb, c, 3.0, 0.5, np.random.default_rng(2))
    assert_array_equal(rb, rb0)  # inputs untouched without out=
    assert_array_equal(c, c0)
    assert rbn.shape == rb.shape and cn.shape == c.shape
    assert (rbn >= 0).all() and (cn >= 0).all()
    assert_allclose(rbn + cn, rb0 + c0, rtol=1e-14, atol=0)
    active = (rb0 > 0) & (c0 > 0)
    # inactive cells (u = 0, u = 1, rho = 0) are unchanged
    assert_array_equal(rbn[~active], rb0[~active])
    assert_array_equal(cn[~active], c0[~active])
    # the clip happened: the former majority species vanished in some cells
    upper = active & (rb0 > c0)
    lower = active & (rb0 <= c0)
    assert np.count_nonzero(rbn[upper] == 0) > 0
    assert np.count_nonzero(cn[lower] == 0) > 0


def test_demographic_inactive_field_draws_nothing():
    rb = np.array([[0.0, 1.0, 0.0], [2.0, 0.0, 0.0]])
    c = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 0.5]])
    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    rbn, cn = demographic_step(rb, c, 1.0, 0.1, rng)
    assert rng.bit_generator.state == state
    assert_array_equal(rbn, rb)
    assert_array_equal(cn, c)
    assert rbn is not rb and cn is not c
    # sigma = 0 everywhere, or on the only active cell: nothing drawn either
    rb2, c2 = np.array([1.0, 0.0]), np.array([1.0, 0.0])
    demographic_step(rb2, c2, 0.0, 0.1, rng)
    demographic_step(rb2, c2, np.array([0.0, 1.0]), 0.1, rng)
    assert rng.bit_generator.state == state


# (x0 = min(u0, 1 - u0), lower or upper half): with sigma = 0.5, dt = 0.1 (lam = 80) the Poisson
# mean m = lam x0 is 0.02, 0.7, 3 and 9.9 (counts of the Poisson process laid along the cells,
# `kernels.demographic`), 10.1 and 24 (one Poisson draw per cell)
UNIFORM_CASES = [
    (2.5e-4, False),
    (0.00875, True),
    (0.0375, False),
    (0.12375, True),
    (0.12625, False),
    (0.3, False),
    (0.3, True),
]


@pytest.mark.parametrize(("x0", "upper"), UNIFORM_CASES)
def test_demographic_statistics_uniform_field(x0, upper):
    n, sigma, dt, rho = N_SAMPLES, 0.5, 0.1, 2.0
    u0 = 1.0 - x0 if upper else x0
    rb = np.full(n, rho * u0)
    c = np.full(n, rho * (1.0 - u0))
    rbn, cn = demographic_step(rb, c, sigma, dt, np.random.default_rng(21))
    u = rbn / (rbn + cn)
    x0 = float(min(rb[0], c[0]) / (rb[0] + c[0]))  # the fraction the step actually sees
    th = law(x0, sigma, dt)  # the variance of u* is that of x*
    assert th["var"] == pytest.approx(sigma**2 * x0 * dt, rel=1e-12)
    assert abs(u.mean() - u0) <= Z * se_mean(th["var"], n)
    assert abs(u.var(ddof=1) - th["var"]) <= Z * se_var(th["var"], th["mu4"], n)
    xs = 1.0 - u if upper else u
    p0 = np.count_nonzero(xs == 0.0) / n  # the absorbing state, P = e^{-m}
    assert abs(p0 - th["p0"]) <= Z * se_prob(th["p0"], n)


@pytest.mark.parametrize("x0", [0.0375, 0.3])  # m = 3 (Poisson process) and 24 (Poisson draw)
def test_demographic_continuous_part_ks(x0):
    sigma, dt = 0.5, 0.1
    th = law(x0, sigma, dt)
    rb = np.full(N_KS, 2.0 * x0)
    c = np.full(N_KS, 2.0 * (1.0 - x0))
    rbn, cn = demographic_step(rb, c, sigma, dt, np.random.default_rng(31))
    y = rbn / (rbn + cn)
    res = stats.kstest(y[y > 0], lambda v: conditional_cdf(v, th["m"], th["lam"]))
    assert res.pvalue > 1e-3


def test_demographic_neighbours_are_independent():
    """The cells share one Poisson process (m < 10): their counts must still be independent.

    m = 0.7 everywhere: P(both of two neighbours absorbed) = e^{-2m}, and the correlation of
    neighbouring x* (and of their zero indicators) vanishes, within 5 standard errors.
    """
    n, sigma, dt, x0 = N_SAMPLES, 0.5, 0.1, 0.00875
    th = law(x0, sigma, dt)
    rb = np.full(n, 2.0 * x0)
    c = np.full(n, 2.0 * (1.0 - x0))
    rbn, cn = demographic_step(rb, c, sigma, dt, np.random.default_rng(41))
    xs = rbn / (rbn + cn)
    zero = xs == 0.0
    both = np.count_nonzero(zero[:-1] & zero[1:]) / (n - 1)
    p2 = th["p0"] ** 2
    assert abs(both - p2) <= Z * math.sqrt(p2 * (1 - p2) / (n - 1)) * 2  # pairs overlap: ≤ 2×
    for v in (xs, zero.astype(float)):
        r = np.corrcoef(v[:-1], v[1:])[0, 1]
        assert abs(r) <= Z / math.sqrt(n)


def test_demographic_tiny_means_fire_with_the_right_probability():
    """Ahead of a front most cells have m << 1: each must fire (n > 0) with P = 1 - e^{-m}.

    Heterogeneous m = 10^U(-6, -1) over 10^6 cells: the number of cells with x* > 0 matches
    Σ (1 - e^{-m_i}) ≈ 2.2·10^4 within 5 standard errors, also inside each decade of m.
    """
    n, sigma, dt = N_SAMPLES, 0.5, 0.1
    lam = 2.0 / (sigma**2 * dt)
    r = np.random.default_rng(51)
    m = 10.0 ** r.uniform(-6.0, -1.0, n)
    x = m / lam
    rb, c = x, 1.0 - x  # rho = 1, u = x (lower half)
    rbn, _ = demographic_step(rb, c, sigma, dt, np.random.default_rng(52))
    fired = rbn > 0
    m = lam * np.minimum(rb, c) / (rb + c)
    for lo in (-6, -5, -4, -3, -2, None):
        sel = slice(None) if lo is None else (m >= 10.0**lo) & (m < 10.0 ** (lo + 1))
        p = -np.expm1(-m[sel])
        k = np.count_nonzero(fired[sel])
        assert abs(k - p.sum()) <= Z * math.sqrt((p * (1 - p)).sum()) + 1


def test_demographic_same_law_as_one_poisson_draw_per_cell():
    """Against `dornic` (one Poisson draw per active cell): the same law of x* on a random field.

    Both methods get an iid random design x ~ 10^U(-5, log10 0.5) (m from 8e-4 to 40), so each
    sample of x* is iid from the same mixture: two-sample KS on x* > 0 and a two-proportion test
    on P(x* = 0).
    """
    n, sigma, dt = N_KS, 0.5, 0.1
    samples = []
    for seed in (61, 62):
        r = np.random.default_rng(seed)
        x = 10.0 ** r.uniform(-5.0, math.log10(0.5), n)
        rb, c = x, 1.0 - x
        if seed == 61:
            rbn, cn = demographic_step(rb, c, sigma, dt, np.random.default_rng(seed + 100))
            xs = rbn / (rbn + cn)
        else:
            xs = np.minimum(dornic(np.minimum(rb, c) / (rb + c), sigma, dt, seed=seed + 100), 1.0)
        samples.append(xs)
    a, b = samples
    res = stats.ks_2samp(a[a > 0], b[b > 0])
    assert res.pvalue > 1e-3
    pa, pb = np.mean(a == 0), np.mean(b == 0)
    pool = 0.5 * (pa + pb)
    assert abs(pa - pb) <= Z * math.sqrt(2 * pool * (1 - pool) / n)


def test_demographic_martingale_mixed_field():
    n, sigma, dt = N_SAMPLES, 0.3, 0.1
    r = np.random.default_rng(4)
    u0 = r.uniform(0.02, 0.98, n)
    rho = r.uniform(0.5, 3.0, n)
    rb = rho * u0
    c = rho - rb
    u0 = rb / (rb + c)  # the fraction the step actually sees
    rbn, cn = demographic_step(rb, c, sigma, dt, np.random.default_rng(5))
    du = rbn / (rbn + cn) - u0
    var_i = sigma**2 * np.minimum(u0, 1 - u0) * dt
    for sel in (u0 <= 0.5, u0 > 0.5, slice(None)):
        k = du[sel].size
        assert abs(du[sel].mean()) <= Z * math.sqrt(var_i[sel].sum()) / k


@pytest.mark.parametrize("u0", [0.3, 0.8, 0.01, 0.999])
def test_demographic_draws_follow_the_documented_order(u0):
    """The draw order is pinned (the same seed gives the same run): a plain-Python reference that
    draws, cell by cell in C order, exponential gaps of one Poisson process for m < 10 or one
    Poisson variate for m ≥ 10, then a Gamma variate if n > 0, gives the same numbers and leaves
    the generator in the same state. u0 = 0.3, 0.8: m = 23, 15; 0.01, 0.999: m = 0.8, 0.08.

    (Before the fused kernel, the draws were one Poisson per active cell, all cells first, then
    the Gamma variates: `dornic`'s order, which `dornic` keeps. The law is the same, see
    `test_demographic_same_law_as_one_poisson_draw_per_cell`.)
    """
    rho, sigma, dt = 2.0, 0.7, 0.05
    rb = np.full(1000, rho * u0)
    c = np.full(1000, rho * (1.0 - u0))
    rb[::7] = 0.0  # inactive cells in between draw nothing
    rng, ref = np.random.default_rng(6), np.random.default_rng(6)
    rbn, cn = demographic_step(rb, c, sigma, dt, rng)
    want_rb, want_c = python_demographic(rb, c, np.array([sigma**2 * dt]), ref)
    assert_array_equal(rbn, want_rb)
    assert_array_equal(cn, want_c)
    assert rng.bit_generator.state == ref.bit_generator.state
    minority = rbn if u0 <= 0.5 else cn
    assert np.any(minority[rb > 0] != (rb + c)[rb > 0] * min(u0, 1 - u0))  # noise acted


def test_demographic_out_in_place_and_shapes():
    rb, c = mixed_fields(7, shape=(60, 80))
    want_rb, want_c = demographic_step(rb, c, 0.8, 0.1, np.random.default_rng(8))
    assert want_rb.shape == (60, 80) and want_c.shape == (60, 80)

    rbi, ci = rb.copy(), c.copy()
    got = demographic_step(rbi, ci, 0.8, 0.1, np.random.default_rng(8), out=(rbi, ci))
    assert got[0] is rbi and got[1] is ci
    assert_array_equal(rbi, want_rb)
    assert_array_equal(ci, want_c)

    ro, co = np.empty_like(rb), np.empty_like(c)
    got = demographic_step(rb, c, 0.8, 0.1, np.random.default_rng(8), out=(ro, co))
    assert got[0] is ro and got[1] is co
    assert_array_equal(ro, want_rb)
    assert_array_equal(co, want_c)

    # outputs that alias the other input (swapped): still correct
    rbs, cs = rb.copy(), c.copy()
    demographic_step(rbs, cs, 0.8, 0.1, np.random.default_rng(8), out=(cs, rbs))
    assert_array_equal(cs, want_rb)
    assert_array_equal(rbs, want_c)


def test_demographic_non_contiguous_arrays_and_seed():
    rb, c = mixed_fields(9, shape=(60, 80))
    want_rb, want_c = demographic_step(rb, c, 0.8, 0.1, 10)
    # Fortran-ordered inputs and strided in-place outputs give the same numbers
    rbf, cf = np.asfortranarray(rb), np.asfortranarray(c)
    got_rb, got_c = demographic_step(rbf, cf, 0.8, 0.1, 10, out=(rbf, cf))
    assert_array_equal(got_rb, want_rb)
    assert_array_equal(got_c, want_c)
    big_rb, big_c = np.zeros((60, 160)), np.zeros((60, 160))
    big_rb[:, ::2], big_c[:, ::2] = rb, c
    demographic_step(
        big_rb[:, ::2], big_c[:, ::2], 0.8, 0.1, 10, out=(big_rb[:, ::2], big_c[:, ::2])
    )
    assert_array_equal(big_rb[:, ::2], want_rb)
    assert_array_equal(big_c[:, ::2], want_c)
    assert_array_equal(big_rb[:, 1::2], 0.0)
    # different seed, different result
    other = demographic_step(rb, c, 0.8, 0.1, 11)[0]
    assert not np.array_equal(other, want_rb)


def test_demographic_sigma_array():
    rb, c = mixed_fields(12, shape=(50, 40))
    sigma = np.zeros(40)
    sigma[::2] = 1.0  # noise on even columns only
    rbn, cn = demographic_step(rb, c, sigma, 0.1, np.random.default_rng(13))
    assert_array_equal(rbn[:, 1::2], rb[:, 1::2])
    assert_array_equal(cn[:, 1::2], c[:, 1::2])
    active = (rb > 0) & (c > 0)
    assert not np.array_equal(rbn[:, ::2][active[:, ::2]], rb[:, ::2][active[:, ::2]])
    assert_allclose(rbn + cn, rb + c, rtol=1e-14, atol=0)


def test_demographic_refuses_bad_input():
    ok = np.ones(4)
    rng = np.random.default_rng(0)
    bad_calls = [
        lambda: demographic_step(np.array([1.0, -1e-300, 1, 1]), ok, 1.0, 0.1, rng),
        lambda: demographic_step(ok, np.array([1.0, np.nan, 1, 1]), 1.0, 0.1, rng),
        lambda: demographic_step(ok, np.array([1.0, np.inf, 1, 1]), 1.0, 0.1, rng),
        lambda: demographic_step(ok, np.ones(5), 1.0, 0.1, rng),
        lambda: demographic_step(ok, ok, -1.0, 0.1, rng),
        lambda: demographic_step(ok, ok, 1.0, 0.0, rng),
        lambda: demographic_step(ok, ok, 1.0, 0.1, rng, out=(np.ones(3), np.ones(4))),
        lambda: demographic_step(ok, ok, 1.0, 0.1, rng, out=(np.ones(4, int), np.ones(4))),
        lambda: demographic_step(ok, ok, 1.0, 0.1, rng, out=(ok, ok)),
        lambda: demographic_step(ok, ok, 1.0, 0.1, rng, out=np.ones(4)),
    ]
    for call in bad_calls:
        with pytest.raises(ValueError) as err:
            call()
        assert "\n" not in str(err.value)
