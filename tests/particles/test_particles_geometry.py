"""Closest points of two rod axes: fixtures, exact and dense-sampling references, periodicity."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particles.geometry import (
    PARALLEL_EPS,
    segment_closest,
    segment_closest_many,
    segment_closest_reference,
)

INF = math.inf


def closest(xi, yi, thi, li, xj, yj, thj, lj, Lx=INF, Ly=INF):
    out = segment_closest_many([xi], [yi], [thi], [li], [xj], [yj], [thj], [lj], Lx, Ly)
    return tuple(float(o[0]) for o in out)


def enumerate_reference(xi, yi, thi, li, xj, yj, thj, lj):
    """Independent exact minimum: |P(s) - Q(t)|² is a convex quadratic on a rectangle, so its
    minimum is the interior stationary point (if inside) or on one of the 4 edges, where the 1-D
    minimum is a clamped projection. Returns the distance (no periodicity)."""
    u = np.array([math.cos(thi), math.sin(thi)])
    v = np.array([math.cos(thj), math.sin(thj)])
    d = np.array([xi - xj, yi - yj])
    a, b = li / 2, lj / 2
    cands = []
    for s in (-a, a):
        t = np.clip(v @ (d + s * u), -b, b)
        cands.append((s, t))
    for t in (-b, b):
        s = np.clip(-(u @ (d - t * v)), -a, a)
        cands.append((s, t))
    c = u @ v
    den = 1 - c * c
    if den > 1e-14:
        p, q = u @ d, v @ d
        s = (c * q - p) / den
        t = q + s * c
        if abs(s) <= a and abs(t) <= b:
            cands.append((s, t))
    return min(float(np.linalg.norm(d + s * u - t * v)) for s, t in cands)


def dense_reference(xi, yi, thi, li, xj, yj, thj, lj, m=401):
    s = np.linspace(-li / 2, li / 2, m)
    t = np.linspace(-lj / 2, lj / 2, m)
    px = xi + s * math.cos(thi)
    py = yi + s * math.sin(thi)
    qx = xj + t * math.cos(thj)
    qy = yj + t * math.sin(thj)
    dist = np.hypot(px[:, None] - qx[None, :], py[:, None] - qy[None, :])
    # D(s, t) is 1-Lipschitz in s and in t (unit axes), so the grid minimum exceeds the true
    # minimum by at most half a grid spacing in each parameter.
    tol = 0.5 * (li + lj) / (m - 1)
    return float(dist.min()), tol


def check_consistent(res, xi, yi, thi, li, xj, yj, thj, lj):
    s, t, dx, dy, r = res
    assert abs(s) <= li / 2 + 1e-15 and abs(t) <= lj / 2 + 1e-15
    px, py = xi + s * math.cos(thi), yi + s * math.sin(thi)
    qx, qy = xj + t * math.cos(thj), yj + t * math.sin(thj)
    assert dx == pytest.approx(px - qx, abs=1e-12)
    assert dy == pytest.approx(py - qy, abs=1e-12)
    assert r == pytest.approx(math.hypot(dx, dy), abs=1e-12)


@pytest.mark.parametrize("thj", [0.0, math.pi])
def test_parallel_offset_midpoint(thj):
    # j (length 2) shifted by 0.5 along and 0.8 across: overlap of projections [-0.5, 1]
    res = closest(0, 0, 0, 2, 0.5, 0.8, thj, 2)
    s, t, dx, dy, r = res
    assert r == pytest.approx(0.8, abs=1e-14)
    assert s == pytest.approx(0.25, abs=1e-14)  # midpoint of the overlap: no spurious torque
    assert (dx, dy) == pytest.approx((0.0, -0.8), abs=1e-14)
    check_consistent(res, 0, 0, 0, 2, 0.5, 0.8, thj, 2)


def test_collinear_end_to_end_overlapping_and_apart():
    s, t, dx, dy, r = closest(0, 0, 0, 2, 2.5, 0, 0, 2)  # ends at 1 and 1.5
    assert (s, t, r) == pytest.approx((1.0, -1.0, 0.5), abs=1e-14)
    assert dx == pytest.approx(-0.5, abs=1e-14)
    s, t, dx, dy, r = closest(0, 0, 0, 2, 6.0, 0, math.pi, 2)  # antiparallel, gap 4
    assert (s, r) == pytest.approx((1.0, 4.0), abs=1e-14)
    assert t == pytest.approx(1.0, abs=1e-14)  # j's end nearest i is its "+" end (θ = π)
    s, t, dx, dy, r = closest(0, 0, 0, 2, -2.9, 0, 0, 2)  # j behind i, gap 0.9
    assert (s, t, r) == pytest.approx((-1.0, 1.0, 0.9), abs=1e-14)


def test_collinear_overlapping_axes():
    s, t, dx, dy, r = closest(0, 0, 0, 2, 1.0, 0, 0, 2)  # axes overlap on [0, 1]
    assert r == pytest.approx(0.0, abs=1e-15)
    assert (s, t) == pytest.approx((0.5, -0.5), abs=1e-14)


def test_crossing_x():
    s, t, dx, dy, r = closest(0, 0, 0, 2, 0, 0, math.pi / 2, 2)
    assert (s, t, r) == pytest.approx((0, 0, 0), abs=1e-15)
    s, t, dx, dy, r = closest(0, 0, 0, 2, 0.3, 0.2, math.pi / 2, 2)  # cross at (0.3, 0)
    assert (s, t, r) == pytest.approx((0.3, -0.2, 0.0), abs=1e-14)
    s, t, dx, dy, r = closest(0, 0, 0.3, 3, 0.1, 0.05, 2.0, 3)  # oblique crossing
    assert r == pytest.approx(0.0, abs=1e-14)


def test_coincident():
    for th in (0.0, 0.7, math.pi / 2):
        s, t, dx, dy, r = closest(1, 2, th, 2.5, 1, 2, th, 2.5)
        assert (s, t, r) == pytest.approx((0, 0, 0), abs=1e-14)
    s, t, dx, dy, r = closest(1, 2, 0.4, 2.5, 1, 2, 0.4 + math.pi, 2.5)  # reversed
    assert r == pytest.approx(0, abs=1e-14)


def test_end_to_side_t():
    # j vertical above i, its lower end at (0.2, 0.6)
    s, t, dx, dy, r = closest(0, 0, 0, 2, 0.2, 1.6, math.pi / 2, 2)
    assert (s, t, r) == pytest.approx((0.2, -1.0, 0.6), abs=1e-14)
    assert (dx, dy) == pytest.approx((0.0, -0.6), abs=1e-14)
    # j beyond i's end: end to end diagonal
    s, t, dx, dy, r = closest(0, 0, 0, 2, 1.3, 1.4, math.pi / 2, 2)
    assert (s, t) == pytest.approx((1.0, -1.0), abs=1e-14)
    assert r == pytest.approx(math.hypot(0.3, 0.4), abs=1e-14)


def test_zero_length_rods_are_spheres():
    s, t, dx, dy, r = closest(0, 0, 0.3, 0.0, 0.6, 0.8, 1.1, 0.0)
    assert (s, t, r) == pytest.approx((0, 0, 1.0), abs=1e-14)
    s, t, dx, dy, r = closest(0, 0, 0.0, 2.0, 0.5, 0.7, 1.1, 0.0)  # sphere beside a rod
    assert (s, r) == pytest.approx((0.5, 0.7), abs=1e-14)


def _random_pairs(rng, n):
    xi = rng.uniform(-1, 1, n)
    yi = rng.uniform(-1, 1, n)
    xj = rng.uniform(-2, 2, n)
    yj = rng.uniform(-2, 2, n)
    thi = rng.uniform(-math.pi, math.pi, n)
    thj = rng.uniform(-math.pi, math.pi, n)
    k = n // 4  # near-parallel, exactly parallel and antiparallel cases
    thj[:k] = thi[:k] + rng.choice([0.0, 1e-9, 1e-6, 1e-4, 1e-2, math.pi], k)
    li = rng.uniform(0, 3, n)
    lj = rng.uniform(0, 3, n)
    return xi, yi, thi, li, xj, yj, thj, lj


def test_random_against_exact_and_dense_references():
    rng = np.random.default_rng(1)
    args = _random_pairs(rng, 300)
    res = segment_closest_many(*args)
    for k in range(300):
        a = [float(v[k]) for v in args]
        rk = tuple(float(o[k]) for o in res)
        check_consistent(rk, *a)
        exact = enumerate_reference(*a)
        # the exact edge enumeration and the clamped algorithm agree to round-off, except that
        # near-parallel rods take the midpoint of the parallel problem (error bound of
        # PARALLEL_EPS: 2 (a + b) sqrt(eps))
        c = math.cos(a[2] - a[6])
        par = 0.0
        if 1 - c * c <= 2 * PARALLEL_EPS:  # margin: the kernel's c differs by round-off
            par = (a[3] + a[7]) * math.sqrt(2 * PARALLEL_EPS)
        assert exact - 1e-12 <= rk[4] <= exact + 1e-12 + par
        if k < 60:
            dense, tol = dense_reference(*a)
            # never worse than any sampled pair of points (up to the parallel allowance)
            assert rk[4] <= dense + 1e-12 + par
            assert dense - rk[4] <= tol


def test_kernel_matches_numpy_reference():
    rng = np.random.default_rng(2)
    args = _random_pairs(rng, 2000)
    got = segment_closest_many(*args, 3.7, 4.1)
    ref = segment_closest_reference(*args, 3.7, 4.1)
    # cos/sin of numba and numpy may differ by an ulp; the clamped solution is Lipschitz in the
    # inputs away from the parallel threshold, exact parallels are exactly representable
    for g, r in zip(got, ref, strict=True):
        np.testing.assert_allclose(g, r, rtol=0, atol=1e-11)


def test_scalar_kernel_matches_many():
    s, t, dx, dy, r = segment_closest(0.0, 0.0, 1.0, 0.0, 1.0, 0.2, 1.6, 0.0, 1.0, 1.0, INF, INF)
    assert (s, t, r) == pytest.approx((0.2, -1.0, 0.6), abs=1e-14)


def test_periodic_minimum_image_across_boundary():
    L = 10.0
    # two vertical rods on either side of x = 0: axis gap 0.7 through the boundary
    s, t, dx, dy, r = closest(0.2, 5.0, math.pi / 2, 2, 9.5, 5.5, math.pi / 2, 2, L, L)
    assert r == pytest.approx(0.7, abs=1e-13)
    assert dx == pytest.approx(0.7, abs=1e-13)
    # the same as the unwrapped pair
    rng = np.random.default_rng(3)
    for _ in range(50):
        a = _random_pairs(rng, 1)
        a = [float(v[0]) for v in a]
        shift_x, shift_y = rng.integers(-3, 4) * L, rng.integers(-3, 4) * L
        ref = closest(*a)
        b = list(a)
        b[4] += shift_x
        b[5] += shift_y
        got = closest(*b, L, L)
        assert got == pytest.approx(ref, abs=1e-12)


coord = st.floats(-3, 3, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
half_len = st.floats(0, 3, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(coord, coord, angle, half_len, coord, coord, angle, half_len, st.booleans())
def test_property_exact_minimum(xi, yi, thi, li, xj, yj, thj, lj, parallel):
    if parallel:
        thj = thi
    a = (xi, yi, thi, li, xj, yj, thj, lj)
    res = closest(*a)
    check_consistent(res, *a)
    c = math.cos(thi - thj)
    par = (li + lj) * math.sqrt(2 * PARALLEL_EPS) if 1 - c * c <= 2 * PARALLEL_EPS else 0.0
    exact = enumerate_reference(*a)
    assert exact - 1e-12 <= res[4] <= exact + 1e-12 + par
    # symmetric in the two rods
    swapped = closest(xj, yj, thj, lj, xi, yi, thi, li)
    assert swapped[4] == pytest.approx(res[4], abs=1e-12 + par)
