"""Keyed noise: generator bits, exact samplers, Dornic moments, partition independence.

Statistical tests use a fixed seed, so each is deterministic: it either always passes or always
fails. The thresholds are chosen so that a *correct* sampler would fail with probability about
1e-3 per test at a random seed (goodness-of-fit p-value > 1e-3), or far less (moment checks at
5 standard errors, two-sided probability 6e-7); a sampler off by a few per cent in any bin
probability, or by 5 standard errors in a moment, fails.
"""

from __future__ import annotations

import decimal
import math

import numpy as np
import pytest
from scipy import stats

from pdebact.noise import keyed as kn
from pdebact.noise import stream as noise
from tests.parallel.mpi_prototype import global_ids, partition

P_MIN = 1e-3  # goodness-of-fit threshold, see the module docstring
Z = 5.0  # moment tolerance in standard errors


def bits(a):
    """Bit pattern of a float64 array (tells -0.0 from 0.0; NaN never appears here)."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


# ----------------------------------------------------------------------------------------------
# the generator


# Random123 known-answer vectors for philox4x32-10 (kat_vectors): counter, key, output.
KAT = [
    ([0, 0, 0, 0], [0, 0], [0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8]),
    ([0xFFFFFFFF] * 4, [0xFFFFFFFF] * 2, [0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD]),
    (
        [0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344],
        [0xA4093822, 0x299F31D0],
        [0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1],
    ),
]


@pytest.mark.parametrize("impl", [kn.philox4x32_reference, kn.philox4x32])
def test_philox_known_answers(impl):
    ctr = np.array([k[0] for k in KAT], dtype=np.uint32)
    key = np.array([k[1] for k in KAT], dtype=np.uint32)
    want = np.array([k[2] for k in KAT], dtype=np.uint32)
    np.testing.assert_array_equal(impl(ctr, key), want)


def test_philox_numba_equals_numpy_reference():
    rng = np.random.default_rng(1)
    ctr = rng.integers(0, 2**32, (2000, 4), dtype=np.uint64).astype(np.uint32)
    key = rng.integers(0, 2**32, (2000, 2), dtype=np.uint64).astype(np.uint32)
    np.testing.assert_array_equal(kn.philox4x32(ctr, key), kn.philox4x32_reference(ctr, key))


@pytest.mark.parametrize(
    ("seed", "step", "j"),
    [(0, 0, 0), (12345, 7, 3), (2**64 - 1, 2**32 - 1, 2**32 - 1), (2**40 + 5, 99, kn.GAMMA_J0)],
)
def test_uniform_numba_equals_numpy_reference(seed, step, j):
    rng = np.random.default_rng(2)
    gids = np.concatenate(
        [np.arange(50), rng.integers(0, 2**63 - 1, 200, dtype=np.int64), [2**63 - 1, 2**32]]
    )
    u = kn.keyed_uniform(seed, step, gids, j)
    ref = kn.uniform_reference(seed, step, gids, j)
    np.testing.assert_array_equal(bits(u), bits(ref))
    assert u.min() > 0.0 and u.max() < 1.0


def test_uniforms_are_uniform_and_keys_matter():
    gids = np.arange(100_000)
    u = kn.keyed_uniform(3, 4, gids)
    assert stats.kstest(u, "uniform").pvalue > P_MIN
    # neighbouring cells, steps, draws and seeds are uncorrelated
    for other in (
        kn.keyed_uniform(3, 4, gids + 1),
        kn.keyed_uniform(3, 5, gids),
        kn.keyed_uniform(4, 4, gids),
        kn.keyed_uniform(3, 4, gids, 1),
    ):
        r = np.corrcoef(u, other)[0, 1]
        assert abs(r) < Z / math.sqrt(gids.size)
        assert not np.array_equal(u, other)
    np.testing.assert_array_equal(kn.keyed_uniform(3, 4, gids), u)  # pure function


# ----------------------------------------------------------------------------------------------
# samplers: bit-for-bit against an independent scalar transcription


def _u(seed, step, gid, j):
    return float(kn.uniform_reference(seed, step, np.array([gid], dtype=np.uint64), j)[0])


def ref_logpmf(k, m):
    """log Poisson pmf: scipy below 1e6; above, in 50-digit decimals with Stirling's series.

    scipy's ``xlogy(k, m) - gammaln(k + 1) - m`` cancels catastrophically for large m (an error
    of about ``eps * m * log m``: ~400 at m = 1e17), so it cannot be the reference there.
    """
    if m < 1e6 or k < 1000:
        return float(stats.poisson.logpmf(k, m))
    with decimal.localcontext() as ctx:
        ctx.prec = 50
        kd, md = decimal.Decimal(int(k)), decimal.Decimal(m)
        log_fact = (
            (kd + decimal.Decimal("0.5")) * kd.ln()
            - kd
            + decimal.Decimal(2 * math.pi).ln() / 2
            + 1 / (12 * kd)
            - 1 / (360 * kd**3)
        )
        return float(-md + kd * md.ln() - log_fact)


def ref_poisson(m, seed, step, gid):
    """Transcription of the documented algorithm (inversion below 10, PTRS above)."""
    if m == 0.0:
        return 0
    if m < 10.0:
        u = _u(seed, step, gid, 0)
        p = math.exp(-m)
        f, k = p, 0
        while u > f:
            k += 1
            p *= m / k
            if f + p == f:
                break
            f += p
        return k
    slam = math.sqrt(m)
    b = 0.931 + 2.53 * slam
    a = -0.059 + 0.02483 * b
    log_invalpha = math.log(1.1239 + 1.1328 / (b - 3.4))
    vr = 0.9277 - 3.6224 / (b - 2.0)
    j = 0
    while True:
        uu = _u(seed, step, gid, j) - 0.5
        v = _u(seed, step, gid, j + 1)
        j += 2
        us = 0.5 - abs(uu)
        k = math.floor((2.0 * a / us + b) * uu + m + 0.43)
        if us >= 0.07 and v <= vr:
            return k
        if k < 0 or (us < 0.013 and v > us):
            continue
        if math.log(v) + log_invalpha - math.log(a / (us * us) + b) <= ref_logpmf(k, m):
            return k


def ref_gamma(n, seed, step, gid):
    if n == 0:
        return 0.0
    j = kn.GAMMA_J0
    if n <= 3:
        prod = 1.0
        for i in range(n):
            prod *= _u(seed, step, gid, j + i)
        return -math.log(prod)
    d = n - 1.0 / 3.0
    c = 1.0 / math.sqrt(9.0 * d)
    while True:
        u1, u2, u3 = (_u(seed, step, gid, j + i) for i in range(3))
        j += 3
        z = math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
        t = c * z
        if t <= -1.0:
            continue
        v = (1.0 + t) * (1.0 + t) * (1.0 + t)
        if u3 < 1.0 - 0.0331 * (z * z) * (z * z):
            return d * v
        if math.log(u3) < 0.5 * z * z + d * (3.0 * math.log1p(t) - t * (3.0 + t * (3.0 + t))):
            return d * v


@pytest.mark.parametrize("m", [0.0, 0.3, 5.0, 9.999, 10.0, 37.5, 1e4, 1e9, 1e17])
def test_poisson_matches_scalar_reference(m):
    gids = np.arange(1000, 1025)
    got = kn.keyed_poisson(np.full(gids.size, m), 11, 3, gids)
    want = [ref_poisson(m, 11, 3, int(g)) for g in gids]
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 4, 7, 60, 10**6, 10**15])
def test_gamma_matches_scalar_reference(n):
    gids = np.arange(7, 32)
    got = kn.keyed_standard_gamma(np.full(gids.size, n), 11, 3, gids)
    want = [ref_gamma(n, 11, 3, int(g)) for g in gids]
    np.testing.assert_array_equal(bits(got), bits(np.array(want)))


def test_log_poisson_pmf_accurate_for_huge_means():
    for m in (10.0, 123.4, 1e6, 1e12, 1e17):
        ks = np.unique(np.round(m + np.array([-3, -0.5, 0, 0.7, 4]) * math.sqrt(m)))
        for k in ks.astype(np.int64):
            want = ref_logpmf(k, m)
            assert kn._log_poisson_pmf(k, m) == pytest.approx(want, rel=1e-9, abs=1e-9)


# ----------------------------------------------------------------------------------------------
# samplers: distributions


def _chi2_discrete(sample, cdf, ppf):
    """Chi-square p-value of integer samples against a discrete law, ~20 equiprobable bins."""
    edges = np.unique(ppf(np.linspace(0.0, 1.0, 21)[1:-1]))  # bins (-inf, e0], (e0, e1], ...
    probs = np.diff(np.concatenate([[0.0], cdf(edges), [1.0]]))
    counts = np.bincount(np.searchsorted(edges, sample, side="left"), minlength=probs.size)
    return stats.chisquare(counts, probs * sample.size).pvalue


@pytest.mark.parametrize("m", [0.7, 4.0, 9.5, 10.0, 25.0, 300.0, 1e6, 1e13])
def test_poisson_distribution(m):
    n = 20_000
    x = kn.keyed_poisson(np.full(n, m), 2024, 1, np.arange(n))
    if m <= 1e6:
        law = stats.poisson(m)
        assert _chi2_discrete(x, law.cdf, law.ppf) > P_MIN
    else:  # scipy's ppf fails here; the standardised law is normal to O(m^-1/2) = 3e-7
        assert stats.kstest((x - m) / math.sqrt(m), "norm").pvalue > P_MIN
    xf = x.astype(np.float64)
    assert abs(xf.mean() - m) < Z * math.sqrt(m / n)
    # Var of the sample variance ~ (mu4 - sigma^4)/n = (m + 2 m^2)/n for a Poisson law
    assert abs(xf.var(ddof=1) - m) < Z * math.sqrt((m + 2 * m * m) / n)


@pytest.mark.parametrize("shape", [1, 2, 3, 4, 10, 1000, 10**12])
def test_gamma_distribution(shape):
    n = 20_000
    g = kn.keyed_standard_gamma(np.full(n, shape), 2024, 1, np.arange(n))
    assert stats.kstest(g, stats.gamma(shape).cdf).pvalue > P_MIN
    assert abs(g.mean() - shape) < Z * math.sqrt(shape / n)
    assert abs(g.var(ddof=1) - shape) < Z * math.sqrt((2 * shape**2 + 6 * shape) / n)


def test_poisson_gamma_fused_equals_composition():
    m = np.geomspace(1e-3, 1e7, 500)
    gids = np.arange(500) * 7919
    n = kn.keyed_poisson(m, 5, 6, gids)
    g = kn.keyed_standard_gamma(n, 5, 6, gids)
    fused = np.empty(m.size)
    k0, k1 = kn._key(5)
    kn._poisson_gamma_kernel(m, k0, k1, kn._step(6), gids.astype(np.int64), fused)
    np.testing.assert_array_equal(bits(fused), bits(g))
    assert np.array_equal(g == 0.0, n == 0)


# ----------------------------------------------------------------------------------------------
# Dornic step: moments (same law as pdebact.noise.stream.dornic)


@pytest.mark.parametrize("a", [0.0, 0.8, -1.5])
def test_keyed_dornic_moments(a):
    n, x0, sigma, dt = 200_000, 0.3, 1.0, 0.2
    xs = kn.keyed_dornic(np.full(n, x0), sigma, dt, a, seed=99, step=0)
    e = math.exp(a * dt)
    mean = x0 * e
    var = sigma**2 * x0 * dt if a == 0.0 else sigma**2 * x0 * e * (e - 1.0) / a
    lam = 2.0 / (sigma**2 * dt) if a == 0.0 else 2.0 * a / (sigma**2 * (e - 1.0))
    p0 = math.exp(-lam * x0 * e)
    assert abs(xs.mean() - mean) < Z * math.sqrt(var / n)
    mu4 = np.mean((xs - xs.mean()) ** 4)
    assert abs(xs.var(ddof=1) - var) < Z * math.sqrt((mu4 - var**2) / n)
    assert abs(np.mean(xs == 0.0) - p0) < Z * math.sqrt(p0 * (1 - p0) / n)
    assert xs.min() >= 0.0


def test_keyed_dornic_same_law_as_numpy_dornic():
    n = 50_000
    x = np.full(n, 0.05)
    keyed = kn.keyed_dornic(x, 1.0, 0.1, 0.5, seed=1, step=2)
    plain = noise.dornic(x, 1.0, 0.1, 0.5, seed=3)
    assert stats.ks_2samp(keyed, plain).pvalue > P_MIN
    assert stats.ks_2samp(keyed[keyed > 0], plain[plain > 0]).pvalue > P_MIN


def test_keyed_dornic_deterministic_cells():
    x = np.array([0.0, 0.5, 0.5, 2.0])
    sigma = np.array([1.0, 0.0, 1.0, 0.0])
    out = kn.keyed_dornic(x, sigma, 0.1, 0.3, seed=0, step=0)
    e = math.exp(0.03)
    assert out[0] == 0.0 and out[1] == 0.5 * e and out[3] == 2.0 * e
    assert out[2] != 0.5 * e


def test_keyed_demographic_moments_and_conservation():
    n, u, rho, sigma, dt = 200_000, 0.3, 2.0, 0.5, 0.1
    rb = np.full(n, rho * u)
    c = rho - rb
    rb2, c2 = kn.keyed_demographic_step(rb, c, sigma, dt, seed=5, step=17)
    np.testing.assert_allclose(rb2 + c2, rho, rtol=0, atol=4e-16)
    assert rb2.min() >= 0.0 and c2.min() >= 0.0
    us = rb2 / rho
    var = sigma**2 * min(u, 1 - u) * dt
    assert abs(us.mean() - u) < Z * math.sqrt(var / n)
    mu4 = np.mean((us - us.mean()) ** 4)
    assert abs(us.var(ddof=1) - var) < Z * math.sqrt((mu4 - var**2) / n)


def test_keyed_demographic_upper_half_and_inactive_cells():
    rb = np.array([0.0, 1.0, 0.9, 0.2, 0.0, 0.7])
    c = np.array([1.0, 0.0, 0.1, 0.0, 0.0, 0.3])
    sigma = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0])
    rb2, c2 = kn.keyed_demographic_step(rb, c, sigma, 0.5, seed=1, step=1)
    idle = [0, 1, 3, 4, 5]  # u in {0, 1}, rho = 0, or sigma = 0: copied
    np.testing.assert_array_equal(rb2[idle], rb[idle])
    np.testing.assert_array_equal(c2[idle], c[idle])
    # u = 0.9 > 1/2: x = 1 - u gets the Dornic step, c = rho x*
    lam = 2.0 / (1.0 * 0.5)
    g = kn.keyed_standard_gamma(kn.keyed_poisson(np.array([lam * 0.1]), 1, 1, [2]), 1, 1, [2])
    xs = min(g[0] / lam, 1.0)
    assert c2[2] == 1.0 * xs and rb2[2] == 1.0 - 1.0 * xs


def test_keyed_demographic_out_in_place():
    rng = np.random.default_rng(0)
    rb, c = rng.random((2, 6, 5))
    want = kn.keyed_demographic_step(rb, c, 0.8, 0.1, seed=3, step=4)
    res = kn.keyed_demographic_step(rb, c, 0.8, 0.1, seed=3, step=4, out=(rb, c))
    assert res[0] is rb and res[1] is c
    np.testing.assert_array_equal(bits(rb), bits(want[0]))
    np.testing.assert_array_equal(bits(c), bits(want[1]))


# ----------------------------------------------------------------------------------------------
# keys: partition independence and reproducibility


def _fields(ny, nx, seed=0):
    rng = np.random.default_rng(seed)
    rb = rng.uniform(0.0, 1.0, (ny, nx))
    c = rng.uniform(0.0, 1.0, (ny, nx))
    rb[rng.random((ny, nx)) < 0.15] = 0.0
    c[rng.random((ny, nx)) < 0.15] = 0.0
    sigma = rng.uniform(0.0, 2.0, (ny, nx))
    sigma[rng.random((ny, nx)) < 0.1] = 0.0
    return rb, c, sigma


@pytest.mark.parametrize("nprocs", [1, 2, 3, 5, 8, 37])
@pytest.mark.parametrize("scheme", ["even", "fipy"])
def test_blockwise_equals_whole_grid(nprocs, scheme):
    ny, nx = 37, 23
    rb, c, sigma = _fields(ny, nx)
    whole = kn.keyed_demographic_step(rb, c, sigma, 0.07, seed=42, step=9)
    blocks_rb, blocks_c = [], []
    for part in partition(ny, nx, nprocs, scheme):
        r, cc = kn.keyed_demographic_step(
            rb[part], c[part], sigma[part], 0.07, seed=42, step=9, gids=global_ids(part, nx)
        )
        blocks_rb.append(r)
        blocks_c.append(cc)
    np.testing.assert_array_equal(bits(np.concatenate(blocks_rb)), bits(whole[0]))
    np.testing.assert_array_equal(bits(np.concatenate(blocks_c)), bits(whole[1]))
    # and for the general Dornic step, with a growth rate field
    a = np.linspace(-2.0, 2.0, ny * nx).reshape(ny, nx)
    whole_x = kn.keyed_dornic(rb, sigma, 0.07, a, seed=42, step=9)
    parts = [
        kn.keyed_dornic(rb[p], sigma[p], 0.07, a[p], seed=42, step=9, gids=global_ids(p, nx))
        for p in partition(ny, nx, nprocs, scheme)
    ]
    np.testing.assert_array_equal(bits(np.concatenate(parts)), bits(whole_x))


def test_cell_order_and_neighbours_do_not_matter():
    ny, nx = 11, 13
    rb, c, sigma = _fields(ny, nx, seed=3)
    whole = kn.keyed_demographic_step(rb, c, sigma, 0.2, seed=1, step=2)
    perm = np.random.default_rng(4).permutation(ny * nx)
    flat = [v.reshape(-1)[perm] for v in (rb, c, sigma)]
    shuffled = kn.keyed_demographic_step(*flat, 0.2, seed=1, step=2, gids=perm)
    np.testing.assert_array_equal(bits(shuffled[0]), bits(whole[0].reshape(-1)[perm]))
    # making one cell inactive changes no other cell (noise.py's single stream would shift)
    rb2 = rb.copy()
    rb2[5, 6] = 0.0
    other = kn.keyed_demographic_step(rb2, c, sigma, 0.2, seed=1, step=2)
    mask = np.ones((ny, nx), bool)
    mask[5, 6] = False
    np.testing.assert_array_equal(bits(other[0][mask]), bits(whole[0][mask]))
    # a non-contiguous view gives the same as its contiguous copy
    view = kn.keyed_demographic_step(
        rb[:, ::2], c[:, ::2], sigma[:, ::2], 0.2, seed=1, step=2,
        gids=np.arange(ny * nx).reshape(ny, nx)[:, ::2],
    )  # fmt: skip
    np.testing.assert_array_equal(bits(view[0]), bits(whole[0][:, ::2]))


def test_same_key_same_draws_new_step_new_draws():
    rb, c, sigma = _fields(20, 20, seed=8)
    a = kn.keyed_demographic_step(rb, c, sigma, 0.1, seed=7, step=3)
    b = kn.keyed_demographic_step(rb, c, sigma, 0.1, seed=7, step=3)
    np.testing.assert_array_equal(bits(a[0]), bits(b[0]))
    active = (rb > 0) & (c > 0) & (sigma > 0)
    for kw in ({"seed": 7, "step": 4}, {"seed": 8, "step": 3}):
        d = kn.keyed_demographic_step(rb, c, sigma, 0.1, **kw)
        np.testing.assert_array_equal(d[0][~active], a[0][~active])
        assert np.mean(d[0][active] != a[0][active]) > 0.9


def test_argument_checks():
    x = np.ones(3)
    with pytest.raises(ValueError, match="seed"):
        kn.keyed_dornic(x, 1.0, 0.1, seed=-1, step=0)
    with pytest.raises(ValueError, match="seed"):
        kn.keyed_dornic(x, 1.0, 0.1, seed=2**64, step=0)
    with pytest.raises(TypeError, match="seed"):
        kn.keyed_dornic(x, 1.0, 0.1, seed=1.5, step=0)
    with pytest.raises(ValueError, match="step"):
        kn.keyed_dornic(x, 1.0, 0.1, seed=0, step=2**32)
    with pytest.raises(ValueError, match="shape"):
        kn.keyed_dornic(x, 1.0, 0.1, seed=0, step=0, gids=[0, 1])
    with pytest.raises(TypeError, match="gids"):
        kn.keyed_dornic(x, 1.0, 0.1, seed=0, step=0, gids=[0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="gids"):
        kn.keyed_dornic(x, 1.0, 0.1, seed=0, step=0, gids=[0, -1, 2])
    with pytest.raises(ValueError, match="negative"):
        kn.keyed_demographic_step([1.0, -1.0], [1.0, 1.0], 1.0, 0.1, seed=0, step=0)
    with pytest.raises(ValueError, match="2\\*\\*62"):
        kn.keyed_dornic(np.array([1e30]), 1e-10, 1.0, seed=0, step=0)
    with pytest.raises(ValueError, match="m must be"):
        kn.keyed_poisson([np.inf], 0, 0, [0])
    with pytest.raises(ValueError, match="n must be"):
        kn.keyed_standard_gamma([-1], 0, 0, [0])


def test_poisson_means_beyond_the_samplers_range_are_refused_before_any_change():
    rb, c = np.array([0.5, 0.0]), np.array([0.5, 1.0])
    with pytest.raises(ValueError, match=r"^demographic_step: .* beyond numpy's range"):
        noise.demographic_step(rb, c, 1e-12, 1e-10, np.random.default_rng(1))
    with pytest.raises(ValueError, match=r"^keyed_demographic_step: .* beyond 2\*\*62"):
        kn.keyed_demographic_step(rb, c, 1e-12, 1e-10, seed=1, step=0)
    np.testing.assert_array_equal(rb, [0.5, 0.0])  # untouched
