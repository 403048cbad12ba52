"""Overdamped adaptive mechanics: kernel vs reference, analytic pair relaxation, step bounds."""

import math

import numpy as np
import pytest

from particles import (
    Box,
    CellParams,
    CellState,
    RestState,
    brute_force_pairs,
    contact_forces,
    contact_stiffness,
    relax,
    relax_reference,
    velocities,
)
from particles.bench import dense_colony
from particles.geometry import segment_closest_reference

P = CellParams()


def hertz_energy(st, p, box):
    """U = Σ (2/5) E d0^{1/2} h^{5/2}, whose gradient is the Hertz force."""
    x, y, th, ln = st.x, st.y, st.theta, st.length
    i, j = brute_force_pairs(x, y, box, ln.max() + p.d0)
    r = segment_closest_reference(
        x[i], y[i], th[i], ln[i], x[j], y[j], th[j], ln[j], box.Lx, box.Ly
    )
    h = np.clip(p.d0 - r[4], 0, None)
    return float((0.4 * p.E * math.sqrt(p.d0) * h**2.5).sum())


def small_colony(seed, n=40, L=14.0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, L, n)
    y = rng.uniform(0, L, n)
    th = rng.uniform(-np.pi, np.pi, n)
    ln = rng.uniform(P.l_d, P.l_max, n)
    return CellState.from_arrays(x, y, th, ln), Box(L, L)


def test_kernel_matches_numpy_reference():
    st, box = small_colony(21)
    a, ia = relax(st.copy(), P, box, 1.0, max_steps=25)
    b, ib = relax_reference(st.copy(), P, box, 1.0, max_steps=25)
    assert ia.n_steps == ib.n_steps == 25
    assert ia.t == pytest.approx(ib.t, rel=1e-9)
    assert ia.dt_min == pytest.approx(ib.dt_min, rel=1e-9)
    assert ia.dt_max == pytest.approx(ib.dt_max, rel=1e-9)
    assert ia.max_overlap == pytest.approx(ib.max_overlap, rel=1e-9)
    # round-off differences (summation order, ulp of cos/sin) stay far below the 1e-2 d0 step
    for k in ("x", "y", "theta"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=0, atol=1e-9)
    assert np.array_equal(a.length, st.length) and np.array_equal(a.id, st.id)


def test_kernel_matches_reference_to_the_end_of_the_span():
    """To round-off, except where a cell sits on a switching point of its contact torque.

    In this colony cell 2 chatters across an orientation where its torque jumps (-290 to +83
    rad/h, a closest-point switch) and the bracketing rule converges onto that orientation; at
    4e-16 rad from it round-off picks the side, and from then on the two implementations differ
    by at most the bracket, i.e. by less than one sub-step's rotation bound max_move d0 / tip.
    Every other cell agrees to round-off.
    """
    st, box = small_colony(22, n=25)
    a, ia = relax(st.copy(), P, box, 2e-3)
    b, ib = relax_reference(st.copy(), P, box, 2e-3)
    assert ia.t == ib.t == 2e-3
    assert ia.n_steps == ib.n_steps
    tip = 0.5 * st.length + P.r0
    bound = {"x": P.max_move * P.d0, "y": P.max_move * P.d0, "theta": P.max_move * P.d0 / tip}
    for k in ("x", "y", "theta"):
        diff = np.abs(getattr(a, k) - getattr(b, k))
        assert np.all(diff <= bound[k]), k
        assert np.count_nonzero(diff > 1e-9) <= 2, k  # cell 2 and at most one contact partner


def test_pair_relaxation_matches_analytic():
    """Two collinear rods overlapping end to end by h0.

    Each rod feels F = E d0^{1/2} h^{3/2} and moves at F/(ζ l), so the gap closes at twice that:
    dh/dt = -2 E d0^{1/2} h^{3/2}/(ζ l)  =>  d(h^{-1/2})/dt = E d0^{1/2}/(ζ l), i.e.
    h(t) = (h0^{-1/2} + E √d0 t/(ζ l))^{-2}. Explicit Euler with steps of at most m d0 per rod has a
    relative error of about m d0/h (module docstring of particles.motion); with m = 1e-4 and
    h >= 0.0088 that is <= 1.2%, inside the 2% required.
    """
    p = CellParams(max_move=1e-4)
    l, h0 = 2.0, 0.1
    box = Box(40, 40)
    st = CellState.from_arrays([10.0, 10.0 + l + p.d0 - h0], [10.0, 10.0], [0, 0], [l, l])
    a = p.E * math.sqrt(p.d0) / (p.zeta * l)
    t = 0.0
    steps = 0
    for _ in range(10):
        st, info = relax(st, p, box, 1e-3)
        t += info.t
        steps += info.n_steps
        h = p.d0 - (st.x[1] - st.x[0] - l)
        exact = (h0**-0.5 + a * t) ** -2
        err = h / exact - 1
        assert abs(err) <= 1.5 * p.max_move * p.d0 / exact
        assert abs(err) < 0.02
    assert exact < 0.01  # relaxed by a factor > 10
    # symmetric: no rotation, no sideways motion, centre of mass fixed
    assert np.all(st.theta == 0) and np.all(st.y == 10.0)
    assert st.x.mean() == pytest.approx(10.0 + 0.5 * (l + p.d0 - h0), abs=1e-12)
    # first order: halving max_move halves the error
    st2 = CellState.from_arrays([10.0, 10.0 + l + p.d0 - h0], [10.0, 10.0], [0, 0], [l, l])
    st2, _ = relax(st2, CellParams(max_move=2e-4), box, t)
    err2 = (p.d0 - (st2.x[1] - st2.x[0] - l)) / exact - 1
    assert err2 / err == pytest.approx(2.0, rel=0.1)


def test_step_bounds_hold():
    """One sub-step: no centre moves more than max_move d0, no cap tip more than that by
    rotation, and Λ dt <= safety."""
    st, box = dense_colony(300, P, squeeze=0.05, fill=1.0, seed=4)
    x0, y0, th0 = st.x.copy(), st.y.copy(), st.theta.copy()
    i, j = brute_force_pairs(x0, y0, box, P.l_max + P.d0)
    lam = contact_stiffness(x0, y0, th0, st.length, i, j, box, P.d0, P.E, P.zeta)
    st, info = relax(st, P, box, 1.0, max_steps=1)
    dt = info.dt_min
    dx, dy = box.min_image(st.x - x0, st.y - y0)
    step = P.max_move * P.d0
    assert np.hypot(dx, dy).max() <= step * (1 + 1e-12)
    assert (np.abs(st.theta - th0) * (0.5 * st.length + P.r0)).max() <= step * (1 + 1e-12)
    assert lam.max() * dt <= P.safety * (1 + 1e-12)
    # and one of the three bounds is active
    fx, fy, tau = contact_forces(x0, y0, th0, st.length, i, j, box, P.d0, P.E)
    vx, vy, w = velocities(fx, fy, tau, st.length, P)
    tight = max(
        np.hypot(vx, vy).max() * dt / step,
        (np.abs(w) * (0.5 * st.length + P.r0)).max() * dt / step,
        lam.max() * dt / P.safety,
    )
    assert tight == pytest.approx(1.0, rel=1e-9)


def test_rotation_rate():
    """A T contact turns the bar with ω = 12 τ/(ζ l³)."""
    p = CellParams(max_move=1e-6)
    box = Box(40, 40)
    st = CellState.from_arrays([20, 20.2], [20, 21.6], [0, math.pi / 2], [2.0, 2.0])
    fx, fy, tau = contact_forces(st.x, st.y, st.theta, st.length, [0], [1], box, p.d0, p.E)
    st, info = relax(st, p, box, 1.0, max_steps=1)
    dt = info.dt_min
    assert st.theta[0] == pytest.approx(12 * tau[0] * dt / (p.zeta * 2.0**3), rel=1e-12)
    assert st.theta[0] < 0  # pushed down right of its centre: clockwise
    assert st.y[0] == pytest.approx(20 + fy[0] * dt / (p.zeta * 2.0), rel=1e-14)


def test_short_rods_use_guarded_length():
    p = CellParams()
    box = Box(40, 40)
    st = CellState.from_arrays([20, 20.8], [20, 20], [0, 0], [0.0, 0.0])  # two discs
    fx, fy, tau = contact_forces(st.x, st.y, st.theta, st.length, [0], [1], box, p.d0, p.E)
    vx, vy, w = velocities(fx, fy, tau, st.length, p)
    assert vx[1] == pytest.approx(fx[1] / (p.zeta * p.d0))
    st, info = relax(st, p, box, 1e-2)
    assert np.all(np.isfinite(st.x)) and st.x[1] - st.x[0] > 0.99 * p.d0


def test_dense_colony_energy_decreases():
    """A compressed jittered lattice relaxes without the explicit-Euler instability: the Hertz
    energy falls; single-step increases stay at round-off/nonlinearity level (<1e-3 relative)."""
    st, box = dense_colony(400, P, squeeze=0.02, fill=1.0, seed=3)
    energies = [hertz_energy(st, P, box)]
    for _ in range(40):
        st, info = relax(st, P, box, 1.0, max_steps=1)
        energies.append(hertz_energy(st, P, box))
    e = np.array(energies)
    assert e[-1] < 0.7 * e[0]
    assert np.max(np.diff(e)) <= 1e-3 * e[0]
    assert np.all(np.isfinite(st.x))


def test_periodic_wrap_and_translation_invariance():
    box = Box(12.0, 12.0)
    base = CellState.from_arrays(
        [6.0, 8.5, 6.5], [6.0, 6.3, 7.0], [0.1, -0.2, 1.4], [2.5, 2.0, 3.0]
    )
    moved = base.copy()
    # shift the whole cluster so that it straddles the corner (x, y = 0)
    sx, sy = -7.5, -6.6
    wx, wy = box.wrap(base.x + sx, base.y + sy)
    moved.x[:] = wx
    moved.y[:] = wy
    a, ia = relax(base, P, box, 5e-3)
    b, ib = relax(moved, P, box, 5e-3)
    assert ia.n_steps == ib.n_steps > 1
    dx, dy = box.min_image(b.x - (a.x + sx), b.y - (a.y + sy))
    assert np.abs(dx).max() < 1e-9 and np.abs(dy).max() < 1e-9
    np.testing.assert_allclose(b.theta, a.theta, atol=1e-9)
    assert np.all((b.x >= 0) & (b.x < box.Lx) & (b.y >= 0) & (b.y < box.Ly))


def test_no_contacts_one_step_nothing_moves():
    st = CellState.from_arrays([2, 8], [2, 8], [0, 1], [2, 2])
    before = st.copy()
    st, info = relax(st, P, Box(20, 20), 0.5)
    assert info.n_steps == 1 and info.t == 0.5 and info.max_overlap == 0
    assert info.limits == (1, 0, 0, 0)
    assert st.equals(before)


def test_max_steps_and_validation():
    st, box = dense_colony(100, P, squeeze=0.05, fill=1.0)
    st, info = relax(st, P, box, 10.0, max_steps=7)
    assert info.n_steps == 7 and info.t < 10.0
    assert sum(info.limits) == 7 and info.limits[0] == 0
    st2, info2 = relax(st, P, box, 0.0)
    assert info2.n_steps == 0
    with pytest.raises(ValueError):
        relax(CellState.from_arrays([1, 2], [1, 1], [0, 0], [3, 3]), P, Box(7, 7), 1.0)
    with pytest.raises(ValueError):
        relax(st, P, box, -1.0)


def sandwich():
    """A short rod pressed between two long parallel rods, slightly tilted.

    Its torque is -F (both contacts at its ends) for θ > 0 and +F for θ < 0: discontinuous at
    θ = 0, where explicit Euler chatters. The long rods are held in place.
    """
    st = CellState.from_arrays(
        [10.0, 10.0, 10.0], [10.0, 9.15, 10.85], [0.02, 0.0, 0.0], [1.0, 3.0, 3.0]
    )
    return st, Box(30.0, 30.0), np.array([False, True, True])


def test_torque_chatter_is_bracketed_onto_the_switching_orientation():
    st, box, held = sandwich()
    a, info = relax(st.copy(), P, box, 2e-3, held=held)
    # the tilt first decays at |ω| ≈ 12 F/(ζ l³) ≈ 1e3 rad/h, i.e. in ≈ 2e-5 h; then the rod sits
    # on θ = 0 (the Filippov solution), within the bracket of its last sub-steps
    assert abs(a.theta[0]) < 1e-6
    assert a.y[0] == pytest.approx(10.0, abs=1e-12)  # symmetric: no net force across
    np.testing.assert_array_equal(a.x[1:], st.x[1:])  # held rods did not move
    # the chatter does not set the step: only the approach does (tip travel 0.02 rad × 1 µm in
    # moves of at most max_move d0 = 0.01 µm, plus the step that overshoots), then the stiffness
    # bound takes over
    tip = 0.5 * 1.0 + P.r0
    assert info.limits[2] <= math.ceil(0.02 * tip / (P.max_move * P.d0)) + 1, info.limits
    # and the step count is that of the stiffness bound, not of a 1e-2 d0 tip move per step
    # (2e-3 h at ≈ 1e-5 h per chattering step would be ≈ 200 steps)
    assert info.n_steps < 60, info.n_steps
    b, _ = relax_reference(st.copy(), P, box, 2e-3, held=held)
    assert abs(b.theta[0]) < 1e-6 and b.y[0] == pytest.approx(10.0, abs=1e-12)


def test_held_cells_push_but_do_not_move():
    st, box, held = sandwich()
    st.x[0] = 11.2  # off-centre: the short rod is pushed sideways and rotated
    a, ia = relax(st.copy(), P, box, 1e-3, held=held)
    b, ib = relax_reference(st.copy(), P, box, 1e-3, held=held)
    for k in ("x", "y", "theta"):
        np.testing.assert_array_equal(getattr(a, k)[1:], getattr(st, k)[1:])
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=0, atol=1e-9)
    assert abs(a.theta[0] - st.theta[0]) > 1e-3  # the free rod did move
    assert ia.n_steps == ib.n_steps
    with pytest.raises(ValueError, match="held must be a boolean array"):
        relax(st.copy(), P, box, 1e-3, held=np.array([0, 1, 1]))


# ---------------------------------------------------------------------- resting cells


def gapped_lattice_with_grown_core():
    """A lattice of rods (sides 0.1 d0, tips 0.3 d0 apart: no contact) around a core that grew.

    The eight core rods grew by 0.5 µm into their row neighbours: they push, and the push
    spreads outwards; the rest of the lattice is exactly still until it arrives.
    """
    st, box = dense_colony(400, squeeze=-0.1, seed=3, fill=0.9)
    core = np.hypot(st.x - box.Lx / 2, st.y - box.Ly / 2) < 3.0
    st.length[core] += 0.5
    return st, box, np.where(core, 0.5, 0.0)


def creeping_strip():
    """A compressed strip relaxed for 1 h: every cell still creeps (0.05–1.4 µm/h)."""
    st, box = dense_colony(300, squeeze=0.05, seed=3)
    st, _ = relax(st, P, box, 1.0)
    return st, box


def lag(a, b, box):
    """Centre displacement plus cap-tip displacement by rotation between two states (µm)."""
    dx, dy = box.min_image(a.x - b.x, a.y - b.y)
    return np.hypot(dx, dy) + np.abs(a.theta - b.theta) * (0.5 * a.length + P.r0)


def run_calls(relax_fn, st, p, box, calls, rest=None, grown=None):
    """``calls`` relax calls of 0.01 h (``grown`` passed to the first); returns state and infos."""
    infos = []
    for k in range(calls):
        g = grown if (k == 0 and rest is not None) else None
        st, info = relax_fn(st, p, box, 0.01, rest=rest, grown=g)
        infos.append(info)
    return st, infos


def test_resting_kernel_matches_numpy_reference():
    st, box, grown = gapped_lattice_with_grown_core()
    ra, rb = RestState.fresh(st.n, P), RestState.fresh(st.n, P)
    a, ia = run_calls(relax, st.copy(), P, box, 3, ra, grown)
    b, ib = run_calls(relax_reference, st.copy(), P, box, 3, rb, grown)
    assert ia[0].resting == 0  # nothing measured yet: every cell is integrated once
    assert [i.resting for i in ia] == [i.resting for i in ib] and ia[-1].resting > 100
    assert [i.n_steps for i in ia] == [i.n_steps for i in ib]
    assert [i.redos for i in ia] == [i.redos for i in ib]
    for k in ("x", "y", "theta"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=0, atol=1e-9)
    # a budget is charged the displacements (centre plus tip) of its up to ~10 neighbours, each
    # agreeing to the 1e-9 of the positions; a measured speed is a displacement / 0.01 h
    np.testing.assert_allclose(ra.budget, rb.budget, rtol=0, atol=2e-8)
    np.testing.assert_allclose(ra.speed, rb.speed, rtol=0, atol=1e-7)
    # the resting cells did not move in the last call; the core did
    before, _ = run_calls(relax, st.copy(), P, box, 2, RestState.fresh(st.n, P), grown)
    still = (a.x == before.x) & (a.y == before.y) & (a.theta == before.theta)
    assert still.sum() >= ia[-1].resting
    assert lag(a, st, box)[grown > 0].max() > 1e-3


def test_cells_that_leave_out_nothing_rest_exactly():
    """With a vanishing rest speed only cells that did not move at all, with nothing moving
    near them, rest, and the run is the fully integrated one bit for bit."""
    st, box, grown = gapped_lattice_with_grown_core()
    p = CellParams(rest_speed=1e-300)
    rest = RestState(np.full(st.n, 1e-290), np.full(st.n, np.inf))
    s1, infos = run_calls(relax, st.copy(), p, box, 10, rest, grown)
    s2, _ = run_calls(relax, st.copy(), p, box, 10)
    assert min(i.resting for i in infos[1:]) > 100
    for k in ("x", "y", "theta"):
        np.testing.assert_array_equal(getattr(s1, k), getattr(s2, k))
    np.testing.assert_array_equal(rest.budget, 1e-290)


def test_the_budget_bounds_what_resting_leaves_out():
    """Over 30 calls of a creeping strip, no cell strays from the fully integrated one by more
    than its allowance ``rest_lag d0``, though the allowance is nearly used up."""
    st, box = creeping_strip()
    p = CellParams(rest_speed=0.1)
    rest = RestState.fresh(st.n, p)
    s1, infos = run_calls(relax, st.copy(), p, box, 30, rest)
    s2, _ = run_calls(relax, st.copy(), p, box, 30)
    allowance = p.rest_lag * p.d0
    assert sum(i.resting for i in infos) > 0
    assert rest.budget.min() >= 0 and rest.budget.min() < 0.1 * allowance  # nearly all spent
    assert lag(s1, s2, box).max() <= allowance


def test_a_resting_cell_over_its_budget_is_redone():
    """A cell of the still lattice is shoved into its row neighbour: it pushes its integrated
    neighbours into cells that chose to rest, whose budgets cannot cover that, so the call is
    redone with them integrated, in the kernel and the reference alike."""
    st, box, grown = gapped_lattice_with_grown_core()
    ra = RestState.fresh(st.n, P)
    st, _ = relax(st, P, box, 0.01, rest=ra, grown=grown)  # measures the speeds
    far = int(np.argmax(np.hypot(st.x - box.Lx / 2, st.y - box.Ly / 2)))
    st.x[far] = (st.x[far] + 0.6) % box.Lx  # the tips were 0.3 apart: now 0.3 overlap
    ra.speed[far] = np.inf  # moved by hand: unmeasured
    rb = RestState(ra.budget.copy(), ra.speed.copy())
    a, ia = relax(st.copy(), P, box, 0.01, rest=ra)
    b, ib = relax_reference(st.copy(), P, box, 0.01, rest=rb)
    assert ia.redos == ib.redos >= 1 and ia.resting == ib.resting > 100
    assert ia.redo_steps > 0 and ra.budget.min() >= 0
    np.testing.assert_allclose(ra.budget, rb.budget, rtol=0, atol=2e-8)
    for k in ("x", "y", "theta"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=0, atol=1e-9)


def test_rest_state_follows_division():
    rest = RestState(np.array([0.01, 0.002, 0.005]), np.array([1e-4, 2e-4, 3e-4]))
    rest.divided(np.array([0, 2]))
    np.testing.assert_array_equal(rest.budget, [0.01, 0.002, 0.005, 0.01, 0.005])
    np.testing.assert_array_equal(rest.speed, [np.inf, 2e-4, np.inf, np.inf, np.inf])


def test_resting_inputs_are_checked():
    st, box, grown = gapped_lattice_with_grown_core()
    bad = RestState(np.full(st.n, 0.01, np.float32), np.zeros(st.n))
    with pytest.raises(ValueError, match="rest.budget must be a float64 array"):
        relax(st.copy(), P, box, 0.01, rest=bad)
    with pytest.raises(ValueError, match="grown must be a non-negative array"):
        relax(st.copy(), P, box, 0.01, rest=RestState.fresh(st.n, P), grown=-grown)
    with pytest.raises(ValueError, match="grown is given without rest"):
        relax(st.copy(), P, box, 0.01, grown=grown)
    with pytest.raises(ValueError, match="rest_speed must be > 0"):
        CellParams(rest_speed=0.0)
