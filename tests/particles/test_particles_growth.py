"""Growth law, division geometry and ids, and the statistics of the division rate."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from particles import (
    Box,
    CellParams,
    CellState,
    divide,
    grow,
    grow_lengths,
    grow_lengths_reference,
    growth_rate,
)
from particles.geometry import segment_closest_reference

P = CellParams()


def test_lone_cell_follows_the_growth_law():
    c = 3.0
    l0 = P.l_d
    t_end = 0.9
    sol = solve_ivp(
        lambda t, l: growth_rate(l, c, P),
        (0, t_end),
        [l0],
        rtol=1e-12,
        atol=1e-14,
        dense_output=True,
    )
    st = CellState.from_arrays([5.0], [5.0], [0.3], [l0])
    t = 0.0
    for dt in np.full(9, t_end / 9):
        st = grow(st, c, P, dt)
        t += dt
        assert st.length[0] == pytest.approx(sol.sol(t)[0], rel=1e-9)
    # one big step is the same (exact integral at fixed c)
    st1 = grow(CellState.from_arrays([5.0], [5.0], [0.3], [l0]), c, P, t_end)
    assert st1.length[0] == pytest.approx(st.length[0], rel=1e-12)
    # closed form
    alpha = P.phi * (c / (1 + c)) / P.area_mean
    shift = math.pi * P.r0 / 2
    assert st1.length[0] == pytest.approx((l0 + shift) * math.exp(2 * P.r0 * alpha * t_end) - shift)
    assert not st1.ready[0] and st1.x[0] == 5.0 and st1.theta[0] == 0.3


def test_clamped_at_lmax_becomes_ready():
    c = 3.0
    alpha = P.phi * (c / (1 + c)) / P.area_mean
    shift = math.pi * P.r0 / 2
    t_star = math.log((P.l_max + shift) / (P.l_d + shift)) / (2 * P.r0 * alpha)
    st = CellState.from_arrays([5.0, 5.0], [5.0, 8.0], [0, 0], [P.l_d, P.l_d])
    st = grow(st, np.array([c, c]), P, t_star * (1 - 1e-6))
    assert np.all(~st.ready) and np.all(st.length < P.l_max)
    st = grow(st, c, P, t_star * 2e-6)
    assert np.all(st.ready) and np.all(st.length == P.l_max)
    st = grow(st, c, P, 10.0)  # ready cells do not grow
    assert np.all(st.length == P.l_max)


def test_no_growth_without_nutrient():
    st = CellState.from_arrays([1, 2, 3], [1, 1, 1], [0, 0, 0], [1.0, 1.5, 2.0])
    st = grow(st, np.array([0.0, -1.0, 0.0]), P, 5.0)
    assert np.array_equal(st.length, [1.0, 1.5, 2.0])


def test_kernel_matches_reference():
    rng = np.random.default_rng(31)
    n = 1000
    ln = rng.uniform(P.l_d, P.l_max, n)
    ready = rng.random(n) < 0.2
    ln[ready] = P.l_max
    c = rng.uniform(-1, 50, n)
    for dt in (1e-4, 0.05, 0.7):
        lk, rk = ln.copy(), ready.copy()
        grow_lengths(lk, rk, c, P, dt)
        lr, rr = grow_lengths_reference(ln, ready, c, P, dt)
        np.testing.assert_allclose(lk, lr, rtol=1e-14, atol=0)
        assert np.array_equal(rk, rr)
        assert np.all((lk >= P.l_d) & (lk <= P.l_max))


def test_division_geometry_ids_and_box():
    p = CellParams(kick=0.0, k_div=1e9)  # divides with probability 1 within the step
    box = Box(20.0, 20.0)
    rng = np.random.default_rng(0)
    x = np.array([10.0, 0.3, 19.9, 5.0])
    y = np.array([10.0, 5.0, 19.95, 5.0])
    th = np.array([0.4, 0.0, math.pi / 4, 1.0])
    ln = np.array([P.l_max, P.l_max, P.l_max, 2.0])
    ready = np.array([True, True, True, False])
    st = CellState.from_arrays(x, y, th, ln, ready=ready, ids=[10, 11, 12, 13])
    st, mothers = divide(st, p, box, 0.1, rng)
    assert sorted(mothers.tolist()) == [10, 11, 12]
    assert st.n == 7
    ids = st.id.tolist()
    assert len(set(ids)) == 7 and not set(ids) & {10, 11, 12} and 13 in ids
    assert st.next_id == 20
    assert np.all((st.x >= 0) & (st.x < box.Lx) & (st.y >= 0) & (st.y < box.Ly))
    assert not st.ready.any()
    # daughters: slot k (first) and slot 4 + k (second), end to end along the mother's axis
    for k in range(3):
        a, b = k, 4 + k
        assert st.length[a] == st.length[b] == pytest.approx(P.l_d)
        assert 2 * st.length[a] + P.d0 == pytest.approx(ln[k])  # total length kept
        dx, dy = box.min_image(st.x[b] - st.x[a], st.y[b] - st.y[a])
        assert math.hypot(dx, dy) == pytest.approx(P.l_d + P.d0)
        assert math.atan2(dy, dx) == pytest.approx(th[k])
        # their midpoint is the mother's centre
        cx, cy = box.wrap(st.x[a] + 0.5 * dx, st.y[a] + 0.5 * dy)
        ex, ey = box.wrap(x[k], y[k])
        assert box.min_image(cx - ex, cy - ey) == pytest.approx((0, 0), abs=1e-12)
        # inner caps touch: axis distance exactly d0
        r = segment_closest_reference(
            st.x[a], st.y[a], st.theta[a], st.length[a], st.x[b], st.y[b], st.theta[b],
            st.length[b], box.Lx, box.Ly,
        )[4]  # fmt: skip
        assert float(r) == pytest.approx(P.d0, abs=1e-12)


def test_division_kicks_are_bounded_and_independent():
    p = CellParams(kick=0.1, k_div=1e9)
    n = 2000
    st = CellState.from_arrays(
        np.full(n, 10.0), np.full(n, 10.0), np.zeros(n), np.full(n, P.l_max), ready=np.ones(n, bool)
    )
    st, mothers = divide(st, p, Box(20, 20), 1.0, np.random.default_rng(1))
    ka, kb = st.theta[:n], st.theta[n:]
    assert np.all(np.abs(st.theta) <= 0.1)
    # uniform on [-kick, kick]: variance kick²/3; 4 standard errors
    assert np.var(ka) == pytest.approx(0.01 / 3, abs=4 * 0.01 / 3 * math.sqrt(0.8 / n))
    assert abs(np.corrcoef(ka, kb)[0, 1]) < 4 / math.sqrt(n)


def test_division_rate_matches_k_div():
    """Waiting times (in steps) of ready cells are geometric with p = 1 - exp(-k_div dt); their
    mean is 1/p ± sd/sqrt(n) with sd = sqrt(1-p)/p. In continuous time dt/p - dt/2 = 1/k_div up
    to O(k dt²). Checked within 4 standard errors."""
    p = CellParams(k_div=0.1)
    n, dt = 4000, 0.5
    box = Box(50, 50)
    rng = np.random.default_rng(2)
    st = CellState.from_arrays(
        rng.uniform(0, 50, n),
        rng.uniform(0, 50, n),
        rng.uniform(0, 6, n),
        np.full(n, P.l_max),
        ready=np.ones(n, bool),
    )
    wait = np.full(n, -1)
    for step in range(1, 400):
        st, mothers = divide(st, p, box, dt, rng)  # daughters are not ready: never divide
        wait[mothers] = step
    assert np.all(wait > 0)
    q = -math.expm1(-p.k_div * dt)
    se = math.sqrt(1 - q) / q / math.sqrt(n)
    assert abs(wait.mean() - 1 / q) < 4 * se
    assert abs(dt * wait.mean() - dt / 2 - 1 / p.k_div) < 4 * dt * se + p.k_div * dt**2
    # the spread is geometric too: variance (1-q)/q²; the sample variance has sd
    # var sqrt((κ - 1)/n), kurtosis κ = 9 + q²/(1-q)
    var = (1 - q) / q**2
    kappa = 9 + q * q / (1 - q)
    assert abs(wait.var() - var) < 4 * var * math.sqrt((kappa - 1) / n)
    # ids: mothers retired, 2n unique daughters
    assert st.n == 2 * n and np.unique(st.id).size == 2 * n and st.id.min() >= n


def test_same_seed_same_divisions():
    def run(seed):
        st = CellState.from_arrays(
            np.linspace(1, 19, 50), np.full(50, 10.0), np.zeros(50), np.full(50, P.l_max),
            ready=np.ones(50, bool),
        )  # fmt: skip
        rng = np.random.default_rng(seed)
        for _ in range(5):
            st, _ = divide(st, P, Box(20, 20), 2.0, rng)
        return st

    assert run(5).equals(run(5))
    assert not run(5).equals(run(6))
