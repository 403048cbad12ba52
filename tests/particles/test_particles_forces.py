"""Hertz contact forces and torques: kernel vs reference, Newton's third law, torque balance."""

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
    forces,
)

P = CellParams()
E, D0 = P.E, P.d0


def random_colony(rng, n, L):
    x = rng.uniform(0, L, n)
    y = rng.uniform(0, L, n)
    th = rng.uniform(-np.pi, np.pi, n)
    ln = rng.uniform(P.l_d, P.l_max, n)
    return x, y, th, ln


BIG = Box(1e3, 1e3)


def pair_forces(xi, yi, thi, li, xj, yj, thj, lj, box=BIG):
    x, y, th, ln = (np.array(v, float) for v in ((xi, xj), (yi, yj), (thi, thj), (li, lj)))
    return contact_forces(x, y, th, ln, [0], [1], box, D0, E)


def test_kernel_matches_reference_random_colony():
    rng = np.random.default_rng(11)
    box = Box(18.0, 15.0)
    x, y, th, ln = random_colony(rng, 120, 18.0)  # dense: many overlaps, also across the edges
    y = y * 15.0 / 18.0
    i, j = brute_force_pairs(x, y, box, P.l_max + D0)
    got = contact_forces(x, y, th, ln, i, j, box, D0, E)
    ref = contact_forces_reference(x, y, th, ln, i, j, box, D0, E)
    scale = E * np.sqrt(D0) * D0**1.5  # largest possible single-contact force (h = d0)
    for g, r in zip(got, ref, strict=True):
        np.testing.assert_allclose(g, r, rtol=0, atol=1e-11 * scale)
    lam = contact_stiffness(x, y, th, ln, i, j, box, D0, E, P.zeta)
    lam_ref = contact_stiffness_reference(x, y, th, ln, i, j, box, D0, E, P.zeta)
    np.testing.assert_allclose(lam, lam_ref, rtol=1e-12, atol=0)
    assert np.count_nonzero(got[0]) > 60  # the test exercised contacts
    # total force vanishes (pairwise equal and opposite)
    fsum = np.abs(got[0]).sum() + np.abs(got[1]).sum()
    assert abs(got[0].sum()) < 1e-13 * fsum and abs(got[1].sum()) < 1e-13 * fsum
    # the state-level convenience gives the same
    st = CellState.from_arrays(x, y, th, ln)
    for g, r in zip(forces(st, P, box), ref, strict=True):
        np.testing.assert_allclose(g, r, rtol=0, atol=1e-11 * scale)


def test_newton_third_law_and_torque_balance_isolated_pairs():
    """For each isolated pair: F_i = -F_j and τ_i + τ_j + r_i × F_i + r_j × F_j = 0 (the force is
    central between the contact points), with r_j the image of j nearest to i."""
    rng = np.random.default_rng(12)
    L = 20.0
    box = Box(L, L)
    n_contact = 0
    for _ in range(300):
        xi, yi = rng.uniform(0, L, 2)
        thi, thj = rng.uniform(-np.pi, np.pi, 2)
        li, lj = rng.uniform(0, P.l_max, 2)
        ang = rng.uniform(0, 2 * np.pi)
        dist = rng.uniform(0, 0.5 * (li + lj) + D0)
        xj, yj = xi + dist * math.cos(ang), yi + dist * math.sin(ang)
        wx, wy = box.wrap(xj, yj)  # stored wrapped; the pair may straddle the boundary
        fx, fy, tau = pair_forces(xi, yi, thi, li, float(wx), float(wy), thj, lj, box)
        assert fx[0] == -fx[1] and fy[0] == -fy[1]
        if fx[0] == 0 and fy[0] == 0:
            continue
        n_contact += 1
        F = math.hypot(fx[0], fy[0])
        moment = tau[0] + tau[1] + (xi * fy[0] - yi * fx[0]) + (xj * fy[1] - yj * fx[1])
        assert abs(moment) <= 1e-12 * F * (L + P.l_max)
    assert n_contact > 100


def test_hertz_magnitude_parallel_no_torque():
    h = 0.1
    fx, fy, tau = pair_forces(0, 0, 0, 2, 0.5, D0 - h, 0, 2)
    F = E * math.sqrt(D0) * h**1.5
    assert fy[0] == pytest.approx(-F, rel=1e-12) and fy[1] == pytest.approx(F, rel=1e-12)
    assert fx[0] == pytest.approx(0, abs=1e-12 * F)
    # the contact sits at the middle of the overlap of the two rods (s = 0.25, t = -0.25): both
    # rods turn clockwise; aligned side-by-side rods get no torque
    assert tau == pytest.approx([-0.25 * F, -0.25 * F], rel=1e-12)
    fx, fy, tau = pair_forces(0, 0, 0, 2, 0, D0 - h, math.pi, 2)
    assert fy[1] == pytest.approx(F, rel=1e-12)
    assert tau == pytest.approx([0, 0], abs=1e-12 * F)


def test_end_to_side_torque():
    # j vertical above i with its lower end at (0.2, 0.6): h = 0.4, torque only on i
    fx, fy, tau = pair_forces(0, 0, 0, 2, 0.2, 1.6, math.pi / 2, 2)
    F = E * math.sqrt(D0) * 0.4**1.5
    assert fy == pytest.approx([-F, F], rel=1e-12)
    assert tau[0] == pytest.approx(-0.2 * F, rel=1e-12)  # (0.2, 0) × (0, -F)
    assert tau[1] == pytest.approx(0.0, abs=1e-12 * F)  # force along j's axis


def test_collinear_end_to_end_axial():
    h = 0.2
    fx, fy, tau = pair_forces(0, 0, 0, 2, 2 + D0 - h, 0, 0, 2)
    F = E * math.sqrt(D0) * h**1.5
    assert fx == pytest.approx([-F, F], rel=1e-12)
    assert np.all(fy == 0) and np.all(tau == 0)


def test_no_force_when_apart_or_touching():
    for d in (D0, D0 + 1e-9, 2.5):
        fx, fy, tau = pair_forces(0, 0, 0, 2, 0, d, 0, 2)
        assert np.all(fx == 0) and np.all(fy == 0) and np.all(tau == 0)


def test_coincident_rods_pushed_apart_along_normal():
    fx, fy, tau = pair_forces(3, 3, 0.3, 2, 3, 3, 0.3, 2)
    F = E * math.sqrt(D0) * D0**1.5
    n = np.array([-math.sin(0.3), math.cos(0.3)])
    assert (fx[0], fy[0]) == pytest.approx(tuple(F * n), rel=1e-12)
    assert (fx[1], fy[1]) == pytest.approx(tuple(-F * n), rel=1e-12)
    assert np.all(np.isfinite(tau))


def test_periodic_pair_equals_shifted_pair():
    rng = np.random.default_rng(13)
    L = 12.0
    box = Box(L, L)
    for _ in range(50):
        xi, yi = rng.uniform(-0.5, 0.5, 2)  # near the corner: the pair straddles both edges
        th = rng.uniform(-np.pi, np.pi, 2)
        ln = rng.uniform(1, 3, 2)
        xj, yj = xi + rng.uniform(-2, 2), yi + rng.uniform(-2, 2)
        ref = pair_forces(xi + 6, yi + 6, th[0], ln[0], xj + 6, yj + 6, th[1], ln[1], box)
        wi, wj = box.wrap([xi, xj], [yi, yj])
        got = pair_forces(wi[0], wj[0], th[0], ln[0], wi[1], wj[1], th[1], ln[1], box)
        for g, r in zip(got, ref, strict=True):
            np.testing.assert_allclose(g, r, rtol=1e-9, atol=1e-9 * E)


def test_crossing_rods_push_centres_apart_symmetrically():
    # X crossing: the axis separation is round-off, so the push is along the centre line
    box = Box(30, 30)
    x, y, th, ln = np.array([10.0, 10.3]), np.array([10.0, 10.4]), np.array([0.2, 1.7]), [2.5, 2.5]
    fx, fy, tau = contact_forces(x, y, th, ln, [0], [1], box, D0, E)
    n = np.array([-0.3, -0.4]) / 0.5
    F = E * math.sqrt(D0) * D0**1.5
    assert (fx[0], fy[0]) == pytest.approx(tuple(F * n), rel=1e-6)
    # exchanging the two cells exchanges the results (no dependence on the pair order)
    gx, gy, gt = contact_forces(x[::-1], y[::-1], th[::-1], ln[::-1], [0], [1], box, D0, E)
    np.testing.assert_allclose([gx[::-1], gy[::-1], gt[::-1]], [fx, fy, tau], rtol=1e-9, atol=1e-6)
