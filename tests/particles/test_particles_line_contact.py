"""Line contact of nearly parallel rods (``CellParams.line_contact``): the centroid law against
its analytic form, continuity where the closest points switch, the closest points beyond the
width, kernel against numpy reference, Newton's third law and the moment balance, and the
mechanics step with it against the numpy reference step."""

import math

import numpy as np
import pytest

from particles import (
    Box,
    CellParams,
    CellState,
    brute_force_pairs,
    contact_forces,
    contact_forces_reference,
    contact_stiffness,
    contact_stiffness_reference,
    relax,
    relax_reference,
)
from particles.geometry import (
    line_contact_point,
    line_contact_point_reference,
    segment_closest_reference,
)

P = CellParams()
E, D0 = P.E, P.d0
W = 0.3
BIG = Box(1e3, 1e3)


def pair(thi, yj=0.9, xj=0.0, li=2.0, lj=2.0, line=W, thj=0.0):
    x, y = np.array([500.0, 500.0 + xj]), np.array([500.0, 500.0 + yj])
    th, ln = np.array([thi, thj]), np.array([li, lj])
    return contact_forces(x, y, th, ln, [0], [1], BIG, D0, E, line)


def test_torque_slope_through_parallel_is_the_centroid_law():
    """Rod i (l = 2) beside rod j (l = 4), centres 0.9 apart (overlap 0.1 at the centre), i
    rotated by δ. Along i the overlap is ``h(s) = 0.1 + s sin δ`` on the whole of ``[-1, 1]``, its
    centroid ``s_c = sin δ / 0.3`` (a trapezoid: ``L²/(12 h̄) sin δ``). The closest points are
    i's end ``s_e = sign δ`` and its foot on j, overlap ``h = 0.1 + |sin δ|``; seen from j the
    line contact is deepest at the foot of i's end, ``h_j = (cos δ + |sin δ| - 0.9)/cos δ``, so
    the weight is ``w = h_j/h`` and ``s* = s_c + (1 - w)(s_e - s_c)``: ``τ_i = -F(h) s* cos δ``
    with ``F = E d0^{1/2} h^{3/2}``, up to the direction of the force (the separation of the two
    centroid points, off the normal by O(δ²)). The slope at δ = 0 is ``-F(0.1)/0.3``; the
    closest-point law instead jumps by ``2 F`` there."""
    F0 = E * math.sqrt(D0) * 0.1**1.5
    for eps in (1e-5, 1e-3, 1e-2):
        for d in (eps, -eps):
            tau = pair(d, lj=4.0)[2][0]
            a = abs(math.sin(d))
            h = 0.1 + a
            w = (math.cos(d) + a - 0.9) / (math.cos(d) * h)
            sc = math.sin(d) / 0.3
            s = sc + (1 - w) * (math.copysign(1.0, d) - sc)
            exact = -E * math.sqrt(D0) * h**1.5 * s * math.cos(d)
            assert tau == pytest.approx(exact, rel=5 * d * d + 1e-12)
    slope = (pair(1e-7, lj=4.0)[2][0] - pair(-1e-7, lj=4.0)[2][0]) / 2e-7
    assert slope == pytest.approx(-F0 / 0.3, rel=1e-5)
    # (|δ| = 1e-5: beyond PARALLEL_EPS, where the closest points are the ends, not the midpoint)
    jump = pair(1e-5, lj=4.0, line=0.0)[2][0] - pair(-1e-5, lj=4.0, line=0.0)[2][0]
    assert abs(jump) == pytest.approx(2 * F0, rel=2e-4)


@pytest.mark.parametrize("xj", [0.0, 0.7, 1.6])
def test_forces_and_torques_are_continuous_in_the_angle(xj):
    """Sweep δ over [-0.5, 0.5] rad in steps of 1e-5 (rods side by side, staggered by xj): with
    the line contact no force or torque changes by more than 1e-3 F(0.1) between neighbouring
    angles (its Lipschitz constant is ≈ F L²/(12 h̄) ≈ 3.3 F per rad, i.e. 3e-5 F a step; a
    jump of the weight or of the points would be a sizeable fraction of F); the closest-point
    law jumps at δ = 0 by more than that (the switch the line contact removes)."""
    F0 = E * math.sqrt(D0) * 0.1**1.5
    n = 100_001
    d = np.linspace(-0.5, 0.5, n)
    x = np.empty(2 * n)
    y = np.empty(2 * n)
    x[0::2], y[0::2] = 500.0, 500.0
    x[1::2], y[1::2] = 500.0 + xj, 500.0 + 0.9
    th = np.zeros(2 * n)
    th[0::2] = d
    ln = np.full(2 * n, 2.0)
    i = np.arange(0, 2 * n, 2)
    out = {}
    for line in (W, 0.0):
        fx, fy, tau = contact_forces(x, y, th, ln, i, i + 1, BIG, D0, E, line)
        out[line] = [a.reshape(n, 2) for a in (fx, fy, tau)]
    for a in out[W]:
        assert np.abs(np.diff(a, axis=0)).max() < 1e-3 * F0
    assert np.abs(np.diff(out[0.0][2], axis=0)).max() > 0.1 * F0
    # beyond the width the two laws are the same law
    far = np.abs(np.sin(d)) >= W
    for a, b in zip(out[W], out[0.0], strict=True):
        np.testing.assert_array_equal(a[far], b[far])
        assert not np.array_equal(a[~far], b[~far])


def random_near_parallel(rng, n, L, spread):
    x = rng.uniform(0, L, n)
    y = rng.uniform(0, L, n)
    th = rng.normal(0.0, spread, n) + np.pi * rng.integers(0, 2, n)  # some antiparallel
    ln = rng.uniform(P.l_d, P.l_max, n)
    return x, y, th, ln


def test_kernel_matches_reference_on_a_dense_nearly_aligned_colony():
    rng = np.random.default_rng(31)
    box = Box(16.0, 14.0)
    x, y, th, ln = random_near_parallel(rng, 110, 16.0, 0.15)
    y = y * 14.0 / 16.0
    i, j = brute_force_pairs(x, y, box, P.l_max + D0)
    got = contact_forces(x, y, th, ln, i, j, box, D0, E, W)
    ref = contact_forces_reference(x, y, th, ln, i, j, box, D0, E, W)
    scale = E * np.sqrt(D0) * D0**1.5
    for g, r in zip(got, ref, strict=True):
        np.testing.assert_allclose(g, r, rtol=0, atol=1e-11 * scale)
    lam = contact_stiffness(x, y, th, ln, i, j, box, D0, E, P.zeta, W)
    lam_ref = contact_stiffness_reference(x, y, th, ln, i, j, box, D0, E, P.zeta, W)
    np.testing.assert_allclose(lam, lam_ref, rtol=1e-12, atol=0)
    # the colony exercised the line contact: many contacts with weight 1 and some in the blend
    s, t, dx, dy, r = segment_closest_reference(
        x[i], y[i], th[i], ln[i], x[j], y[j], th[j], ln[j], box.Lx, box.Ly
    )
    on = r < D0
    cx, cy = box.min_image(x[i] - x[j], y[i] - y[j])
    w = line_contact_point_reference(
        cx[on], cy[on], np.cos(th[i][on]), np.sin(th[i][on]), 0.5 * ln[i][on],
        np.cos(th[j][on]), np.sin(th[j][on]), 0.5 * ln[j][on], s[on], t[on], D0 - r[on], D0, W,
    )[2]  # fmt: skip
    assert (w > 0.99).sum() > 30 and ((w > 0) & (w < 1)).sum() > 5 and (w == 0).sum() > 5
    # and the laws differ there
    assert not np.allclose(got[2], contact_forces(x, y, th, ln, i, j, box, D0, E)[2])


def test_scalar_kernel_matches_reference_pair_by_pair():
    rng = np.random.default_rng(32)
    n = 4000
    dx0, dy0 = rng.uniform(-2, 2, n), rng.uniform(-1.2, 1.2, n)
    thi = rng.normal(0, 0.2, n)
    thj = rng.normal(0, 0.2, n) + np.pi * rng.integers(0, 2, n)
    a, b = rng.uniform(0, 1.5, n), rng.uniform(0, 1.5, n)
    s, t, _, _, r = segment_closest_reference(dx0, dy0, thi, 2 * a, 0.0, 0.0, thj, 2 * b)
    on = r < D0
    args = [v[on] for v in (dx0, dy0, np.cos(thi), np.sin(thi), a, np.cos(thj), np.sin(thj), b,
                            s, t, D0 - r)]  # fmt: skip
    ref = line_contact_point_reference(*args, D0, W)
    got = np.array([line_contact_point(*(float(v[k]) for v in args), D0, W)
                    for k in range(on.sum())]).T  # fmt: skip
    for g, rr in zip(got, ref, strict=True):
        np.testing.assert_allclose(g, rr, rtol=0, atol=1e-12)
    assert ((ref[2] > 0) & (ref[2] < 1)).sum() > 50
    # the points stay on the rods
    assert np.all(np.abs(got[0]) <= args[4] + 1e-15) and np.all(np.abs(got[1]) <= args[7] + 1e-15)


def test_newton_third_law_and_moment_balance_with_line_contact():
    """The force stays central between the points of application: F_i = -F_j and
    τ_i + τ_j + r_i × F_i + r_j × F_j = 0 for isolated nearly parallel pairs."""
    rng = np.random.default_rng(33)
    n_line = 0
    for _ in range(400):
        thi = rng.uniform(-np.pi, np.pi)
        thj = thi + rng.normal(0, 0.2) + np.pi * rng.integers(0, 2)
        li, lj = rng.uniform(0, P.l_max, 2)
        along, across = rng.uniform(-0.5 * (li + lj), 0.5 * (li + lj)), rng.uniform(-1, 1)
        xi, yi = 500.0, 500.0
        xj = xi + along * math.cos(thi) - across * math.sin(thi)
        yj = yi + along * math.sin(thi) + across * math.cos(thi)
        x, y = np.array([xi, xj]), np.array([yi, yj])
        th, ln = np.array([thi, thj]), np.array([li, lj])
        fx, fy, tau = contact_forces(x, y, th, ln, [0], [1], BIG, D0, E, W)
        assert fx[0] == -fx[1] and fy[0] == -fy[1]
        if fx[0] == 0 and fy[0] == 0:
            continue
        F = math.hypot(fx[0], fy[0])
        moment = tau[0] + tau[1] + (xi * fy[0] - yi * fx[0]) + (xj * fy[1] - yj * fx[1])
        assert abs(moment) <= 1e-11 * F * (1000 + P.l_max)
        if abs(math.sin(thi - thj)) < W:
            n_line += not np.array_equal(tau, contact_forces(x, y, th, ln, [0], [1], BIG, D0, E)[2])
    assert n_line > 100


def test_relax_with_line_contact_matches_the_numpy_reference():
    rng = np.random.default_rng(34)
    box = Box(14.0, 12.0)
    x, y, th, ln = random_near_parallel(rng, 60, 14.0, 0.2)
    y = y * 12.0 / 14.0
    p = CellParams(line_contact=W)
    st = CellState.from_arrays(x, y, th, ln)
    a, ia = relax(st.copy(), p, box, 2e-3)
    b, ib = relax_reference(st.copy(), p, box, 2e-3)
    assert (ia.n_steps, ia.n_evals, ia.n_rejected) == (ib.n_steps, ib.n_evals, ib.n_rejected)
    dx, dy = box.min_image(a.x - b.x, a.y - b.y)
    assert np.hypot(dx, dy).max() < 1e-9 and np.abs(a.theta - b.theta).max() < 1e-9
    c, _ = relax(st.copy(), CellParams(), box, 2e-3)
    assert np.abs(c.theta - a.theta).max() > 1e-3  # the law made a difference


def test_line_contact_is_validated():
    with pytest.raises(ValueError, match="line_contact"):
        CellParams(line_contact=1.5)
    with pytest.raises(ValueError, match="line_contact"):
        CellParams(line_contact=-0.1)
