"""`pdebact.solvers.kernels`: every numba kernel against a plain-numpy (or plain-Python) reference.

Elementwise results must be the same numbers (the kernels use the same operations, no fast-math);
reductions may differ in summation order only (rtol 1e-13).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from numpy.testing import assert_allclose, assert_array_equal

from pdebact.noise import kernels as NK
from pdebact.solvers import kernels as K

# ---------------------------------------------------------------------------------------- sums


def test_total_and_clip_sum():
    rng = np.random.default_rng(0)
    a = rng.standard_normal(100_003) * 10.0 ** rng.uniform(-5, 5, 100_003)
    assert K.total(a) == pytest.approx(math.fsum(a), rel=1e-15, abs=1e-12 * np.abs(a).sum())
    assert K.total(np.zeros(0)) == 0.0

    w = rng.random(a.size)
    ref = a.copy()
    np.maximum(ref, 0.0, out=ref)
    want = (ref * (1.0 + 0.07 * w)).sum()
    got_f = a.copy()
    got = K.clip_sum(got_f, w, 0.07)
    assert_array_equal(got_f, ref)  # the clip, exactly
    assert got == pytest.approx(want, rel=1e-13)
    got_f = a.copy()
    assert K.clip_sum(got_f, np.empty(0), 0.0) == pytest.approx(ref.sum(), rel=1e-13)
    assert_array_equal(got_f, ref)


def test_compensated_sum_beats_naive():
    # 1e16 (alone in the first block of 128), then ones: a sequential sum loses every one of
    # them (1e16 + 1 rounds to 1e16); the block sums, added with compensation, keep them all
    a = np.ones(128 + 10_000)
    a[:128] = 0.0
    a[0] = 1e16
    naive = 0.0
    for v in a[:300]:
        naive += v
    assert naive == 1e16
    assert K.total(a) == 1e16 + 10_000


def test_scale_and_scale_gain():
    rng = np.random.default_rng(1)
    f = rng.random(5000)
    rb = rng.random(5000)
    k, dtg, dt = 1.0000003, 0.05 * 1.3, 0.05
    ref = f * k
    gain = (dtg * rb) * ref
    got = f.copy()
    transfer = np.empty_like(f)
    total = K.scale_gain(got, k, rb, dtg, transfer, dt)
    assert_array_equal(got, ref)
    assert_array_equal(transfer, gain / dt)
    assert total == pytest.approx(gain.sum(), rel=1e-14)
    got = f.copy()
    K.scale(got, k)
    assert_array_equal(got, ref)


def test_extrapolate():
    rng = np.random.default_rng(2)
    a, b = rng.random(1001), rng.random(1001)
    out = np.empty_like(a)
    neg = K.extrapolate(a, b, 1.0 + math.sqrt(2.0), out)
    want = a + (1.0 + math.sqrt(2.0)) * (b - a)
    assert_array_equal(out, want)
    assert neg == pytest.approx(np.minimum(want, 0.0).sum(), rel=1e-13) and neg < 0


def test_patankar_kernels_and_clip_sums():
    rng = np.random.default_rng(5)
    f, c1 = rng.random(1001), rng.random(1001)
    f[:2], c1[:2] = 0.0, 0.0  # c1 = 0 (then f = 0): w = 2
    c1[2] = 1e-300  # w above its cap
    w_max, tau = 7.5, 0.3
    w = np.where(c1 > 0, 1.0 + np.divide(f, c1, out=np.zeros_like(f), where=c1 > 0), 2.0)
    w = np.minimum(w, w_max)
    k, b = np.empty_like(f), np.empty_like(f)
    K.patankar_system(f, c1, w_max, tau, k, b)
    assert_array_equal(k, (w_max / w - 1.0) / tau)
    assert_array_equal(b, w_max * f)
    y = rng.random(1001)
    want = y * (1.0 + tau * k) / w_max
    K.patankar_unscale(y, k, w_max, tau)
    assert_array_equal(y, want)
    a = rng.standard_normal(1001)
    got = a.copy()
    raw, clipped = K.clip_sums(got)
    assert raw == pytest.approx(a.sum(), rel=1e-13)
    assert clipped == pytest.approx(np.maximum(a, 0.0).sum(), rel=1e-13)
    assert_array_equal(got, np.maximum(a, 0.0))


def test_logistic_transfer_is_the_closed_form():
    r"""The exact flow of ρ' = γρc, c' = −γρc against the textbook closed form
    :math:`\rho(\tau) = s\rho e^{\gamma s\tau}/(c + \rho e^{\gamma s\tau})`, c = s − ρ (in numpy,
    for moderate values; the kernel's form is the same divided by :math:`e^{\gamma s\tau}`, so
    a few ε apart), plus the edge cases: ρ or c zero (fixed points), tiny ρ (relative accuracy
    ahead of a front), a huge step (all nutrient consumed, no overflow)."""
    rng = np.random.default_rng(3)
    rb, cc = rng.random(2000), rng.random(2000)
    rb[:3], cc[3:6] = 0.0, 0.0
    g = 0.37
    s = rb + cc
    E = np.exp(g * s)
    ref_r = s * rb * E / (cc + rb * E)
    ref_c = s * cc / (cc + rb * E)
    r, c = rb.copy(), cc.copy()
    K.logistic_transfer(r, c, g)
    assert_allclose(r, ref_r, rtol=1e-14)
    assert_allclose(c, ref_c, rtol=1e-14)
    assert_array_equal(r[:6], rb[:6])  # fixed points: unchanged
    assert_array_equal(c[:6], cc[:6])
    assert np.abs(r + c - s).max() <= 4 * np.finfo(float).eps * s.max()
    tiny = np.array([1e-280]), np.array([1.0])
    K.logistic_transfer(*tiny, 0.5)
    assert tiny[0][0] == pytest.approx(1e-280 * math.exp(0.5 * (1.0 + 1e-280)), rel=1e-14)
    huge = np.array([0.5]), np.array([0.5])
    K.logistic_transfer(*huge, 1e6)
    assert huge[0][0] == 1.0 and huge[1][0] == 0.0


def test_row_means():
    a = np.random.default_rng(2).random(37 * 11)
    assert_allclose(K.row_means(a, 11), a.reshape(37, 11).mean(axis=1), rtol=1e-14)


# ---------------------------------------------------------------------------- the operator


def numpy_operator(F, D, CX, CY, px, py):
    """The flux-form numpy operator (the former `SpectralEquation._apply`)."""
    ny, nx = F.shape
    O = D * F
    if nx > 1:
        fx = np.empty((ny, nx if px else nx - 1))
        np.subtract(F[:, 1:], F[:, :-1], out=fx[:, : nx - 1])
        if px:
            np.subtract(F[:, 0], F[:, -1], out=fx[:, -1])
        fx *= CX
        O[:, : nx - 1] -= fx[:, : nx - 1]
        O[:, 1:] += fx[:, : nx - 1]
        if px:
            O[:, -1] -= fx[:, -1]
            O[:, 0] += fx[:, -1]
    if ny > 1:
        fy = np.empty((ny if py else ny - 1, nx))
        np.subtract(F[1:], F[:-1], out=fy[: ny - 1])
        if py:
            np.subtract(F[0], F[-1], out=fy[-1])
        fy *= CY
        O[:-1] -= fy[: ny - 1]
        O[1:] += fy[: ny - 1]
        if py:
            O[-1] -= fy[-1]
            O[0] += fy[-1]
    return O


SHAPES = [(7, 9), (1, 6), (6, 1), (2, 2), (1, 1)]


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize(("px", "py"), [(False, False), (True, False), (True, True)])
@pytest.mark.parametrize("scalars", [True, False])
def test_operator_kernels_equal_numpy(shape, px, py, scalars):
    ny, nx = shape
    rng = np.random.default_rng(3)
    F, B = rng.random(shape), rng.random(shape)
    if scalars:
        D, CX, CY = 1.3, 0.7, 2.1
    else:
        D = 1.0 + rng.random(shape)
        CX = rng.random((ny, nx if px else max(nx - 1, 0)))
        CY = rng.random((ny if py else max(ny - 1, 0), nx))
    want = numpy_operator(F, D, CX, CY, px, py)
    kx = 0.0 if nx == 1 else CX  # as `SpectralEquation._operator` passes them
    ky = 0.0 if ny == 1 else CY
    O = np.empty(shape)
    K.apply_operator(F, D, kx, ky, px, py, O)
    assert_allclose(O, want, rtol=1e-14, atol=1e-15)
    R = np.empty(shape)
    rr = K.residual(B, F, D, kx, ky, px, py, R)
    assert_allclose(R, B - want, rtol=1e-13, atol=1e-15)
    assert rr == pytest.approx(float(((B - want) ** 2).sum()), rel=1e-13)
    rr2, bb, ff = K.residual_norms(B, F, D, kx, ky, px, py, R)
    assert_allclose(R, B - want, rtol=1e-13, atol=1e-15)
    assert rr2 == rr
    assert bb == pytest.approx(float((B * B).sum()), rel=1e-13)
    assert ff == pytest.approx(float((F * F).sum()), rel=1e-13)
    Q = np.empty(shape)
    pq = K.matvec_dot(F, D, kx, ky, px, py, Q)
    assert_allclose(Q, want, rtol=1e-14, atol=1e-15)
    assert pq == pytest.approx(float((F * want).sum()), rel=1e-13)


# ------------------------------------------------------------------------ CG vector updates


def test_cg_vector_kernels_equal_numpy():
    rng = np.random.default_rng(4)
    e, p, w, q, x, r, z = (rng.standard_normal(1001) for _ in range(7))
    alpha, beta = 0.37, -1.9

    assert K.dot(p, q) == pytest.approx(float(p @ q), rel=1e-13)

    out = np.empty_like(p)
    K.add_scaled(p, 0.05, q, out)
    want = p.copy()
    want += 0.05 * q  # the former numpy right-hand side f_old.copy(); b += dt * s
    assert_array_equal(out, want)

    q_ref = e * p + w
    qq = np.empty_like(q)
    assert K.split_matvec_dot(e, p, w, qq) == pytest.approx(float(p @ q_ref), rel=1e-13)
    assert_array_equal(qq, q_ref)

    x_ref = x + alpha * p
    r_ref = r + (-alpha) * q
    xx, rr_ = x.copy(), r.copy()
    assert K.update_xr(alpha, p, q, xx, rr_) == pytest.approx(float(r_ref @ r_ref), rel=1e-13)
    assert_array_equal(xx, x_ref)
    assert_array_equal(rr_, r_ref)

    zz = z.copy()
    K.update_direction(beta, zz, p)
    assert_array_equal(zz, z + beta * p)
    zz, ww = z.copy(), w.copy()
    K.update_direction_split(beta, zz, p, ww, r)
    assert_array_equal(zz, z + beta * p)
    assert_array_equal(ww, w * beta + r)


# ---------------------------------------------------------------------------- Thomas sweeps


def numpy_factor(a_rows, glam, c, counts, rep):
    """The former row-by-row numpy `ConstantSolver._factor_rows`, with one a per row."""
    ny, m = a_rows.size, glam.size
    d = np.empty((ny, m))
    g = np.zeros((ny, m))
    d[0] = (a_rows[0] + glam) + c * counts[0]
    for j in range(1, ny):
        np.divide(c, d[j - 1], out=g[j - 1])
        np.multiply(g[j - 1], -c, out=d[j])
        d[j] += a_rows[j] + glam
        d[j] += c * counts[j]
    np.reciprocal(d, out=d)
    if rep == 2:
        d, g = np.repeat(d, 2, axis=1), np.repeat(g, 2, axis=1)
    return d, g


def numpy_thomas(v, g, inv):
    """The former vectorised numpy sweep of `ConstantSolver._tridiagonal`."""
    for j in range(1, v.shape[0]):
        v[j] += v[j - 1] * g[j - 1]
    v *= inv
    for j in range(v.shape[0] - 2, -1, -1):
        v[j] += v[j + 1] * g[j]


@pytest.mark.parametrize("rep", [1, 2])
@pytest.mark.parametrize("rows", [False, True])
def test_thomas_kernels_equal_numpy(rep, rows):
    ny, m = 23, 6
    rng = np.random.default_rng(5)
    a_rows = 1.0 + (rng.random(ny) if rows else np.zeros(ny))
    glam = 0.3 * np.arange(m) ** 2
    counts = np.full(ny, 2.0)
    counts[[0, -1]] = 1.0
    c = 4.0
    inv_ref, g_ref = numpy_factor(a_rows, glam, c, counts, rep)
    inv, g = np.empty((ny, rep * m)), np.empty((ny, rep * m))
    K.thomas_factor(a_rows, glam, c, counts, rep, inv, g)
    assert_array_equal(inv, inv_ref)
    assert_array_equal(g, g_ref)

    v = rng.standard_normal((ny, rep * m))
    ref = v.copy()
    numpy_thomas(ref, g_ref, inv_ref)
    K.thomas_solve(v, g, inv)
    assert_array_equal(v, ref)


def test_thomas_solves_the_systems():
    ny, m = 30, 4
    rng = np.random.default_rng(6)
    a_rows = 1.0 + rng.random(ny)
    glam = np.linspace(0.0, 3.0, m)
    counts = np.full(ny, 2.0)
    counts[[0, -1]] = 1.0
    c = 2.5
    inv, g = np.empty((ny, m)), np.empty((ny, m))
    K.thomas_factor(a_rows, glam, c, counts, 1, inv, g)
    b = rng.standard_normal((ny, m))
    v = b.copy()
    K.thomas_solve(v, g, inv)
    for k in range(m):
        A = np.diag(a_rows + glam[k] + c * counts) - c * (np.eye(ny, k=1) + np.eye(ny, k=-1))
        assert_allclose(A @ v[:, k], b[:, k], rtol=1e-13, atol=1e-13)


# ---------------------------------------------------------------------- the noise kernel


def python_demographic(rb, cc, s2dt, rng):
    """Plain-Python reference of `kernels.demographic`: same cells, same draws, same order."""
    rb, cc = rb.copy(), cc.copy()
    gap = None
    for i in range(rb.size):
        b, c = rb[i], cc[i]
        s = s2dt[0] if s2dt.size == 1 else s2dt[i]
        if not (b > 0 and c > 0 and s > 0):
            continue
        rho = b + c
        upper = c < b
        x = min(b, c) / rho
        lam = 2.0 / s
        m = lam * x
        if m < NK.SMALL_MEAN:
            if gap is None:
                gap = rng.standard_exponential()
            n, rem = 0, m
            while gap < rem:
                n += 1
                rem -= gap
                gap = rng.standard_exponential()
            gap -= rem
        else:
            n = rng.poisson(m)
        xs = min(rng.standard_gamma(float(n)) / lam, 1.0) if n > 0 else 0.0
        small = xs * rho
        large = rho - small
        rb[i], cc[i] = (large, small) if upper else (small, large)
    return rb, cc


def test_demographic_kernel_equals_python_reference():
    rng0 = np.random.default_rng(7)
    n = 3000
    rho = rng0.uniform(0.5, 2.0, n)
    # fractions from round-off level to 1/2, both sides: m from ~1e-12 to ~4e3
    x = 10.0 ** rng0.uniform(-16, np.log10(0.5), n)
    u = np.where(rng0.random(n) < 0.5, x, 1.0 - x)
    rb, cc = rho * u, rho * (1.0 - u)
    kind = rng0.integers(0, 8, n)
    rb[kind == 0] = 0.0
    cc[kind == 1] = 0.0
    rb[kind == 2] = cc[kind == 2] = 0.0
    for s2dt in (np.array([0.05**2 * 0.05]), rng0.uniform(0.0, 1e-3, n)):
        a, b = np.random.default_rng(8), np.random.default_rng(8)
        want_rb, want_c = python_demographic(rb, cc, s2dt, a)
        got_rb, got_c = rb.copy(), cc.copy()
        active = NK.demographic(got_rb, got_c, s2dt, b)
        assert active == np.count_nonzero((rb > 0) & (cc > 0) & (s2dt > 0))
        assert_array_equal(got_rb, want_rb)
        assert_array_equal(got_c, want_c)
        assert a.bit_generator.state == b.bit_generator.state
        with np.errstate(divide="ignore", invalid="ignore"):
            m = 2.0 * np.minimum(rb, cc) / (rb + cc) / s2dt
        m = m[(kind > 2) & (s2dt > 0)]
        assert np.any(m < 1e-6) and np.any((m > 1) & (m < 10)) and np.any(m > 100)


@njit
def _poisson_many(rng, lam, out):
    for i in range(lam.size):
        out[i] = NK.poisson_ptrs(rng, lam[i])


@njit
def _gamma_exp_many(rng, shape, g, e):
    for i in range(shape.size):
        g[i] = rng.standard_gamma(shape[i])
    for i in range(e.size):
        e[i] = rng.standard_exponential()


def test_poisson_ptrs_draws_numpys_numbers():
    """The kernel's Poisson sampler (m ≥ 10) is numpy's, number for number (numba's own
    ``Generator.poisson`` is not: it accepts k = 0 too often, P(0) ≈ 2 e^{-m} at m = 10)."""
    r = np.random.default_rng(11)
    lam = np.concatenate([10.0 + r.random(200_000), 10.0 ** r.uniform(1.0, 3.7, 200_000)])
    got = np.empty(lam.size, np.int64)
    a, b = np.random.default_rng(12), np.random.default_rng(12)
    _poisson_many(a, lam, got)
    assert_array_equal(got, b.poisson(lam))
    assert a.bit_generator.state == b.bit_generator.state
    # and the law at the switch-over mean: P(0) = e^{-10.1} within 5 standard errors
    n = 4_000_000
    zeros = np.empty(n, np.int64)
    _poisson_many(np.random.default_rng(13), np.full(n, 10.1), zeros)
    p = math.exp(-10.1)
    assert abs(np.mean(zeros == 0) - p) <= 5 * math.sqrt(p / n)


def test_numba_gamma_and_exponential_are_numpys():
    """The kernel calls numba's ``standard_gamma`` and ``standard_exponential`` on the numpy
    Generator: they draw numpy's numbers (shapes 1, 2, and up to 5000, as n in the kernel)."""
    r = np.random.default_rng(14)
    shape = np.concatenate(
        [np.ones(1000), np.full(1000, 2.0), r.integers(1, 5000, 20_000).astype(float)]
    )
    g, e = np.empty(shape.size), np.empty(50_000)
    a, b = np.random.default_rng(15), np.random.default_rng(15)
    _gamma_exp_many(a, shape, g, e)
    assert_array_equal(g, b.standard_gamma(shape))
    assert_array_equal(e, b.standard_exponential(e.size))
    assert a.bit_generator.state == b.bit_generator.state
