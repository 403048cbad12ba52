"""Overdamped mechanics (RKC2, error control): kernel vs reference, analytic pair relaxation,
the order of the tolerance, stability on the stiffness bound, torque-switch brackets."""

import math
from itertools import pairwise

import numpy as np
import pytest

from particles import (
    Box,
    CellParams,
    CellState,
    brute_force_pairs,
    chatter_after_division,
    contact_forces,
    contact_stiffness,
    divide,
    no_chatter,
    relax,
    relax_reference,
    rkc_coefficients,
    rkc_stages,
    velocities,
)
from particles.bench import dense_colony
from particles.geometry import segment_closest_reference
from particles.motion import RHO_MARGIN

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
    assert (ia.n_evals, ia.n_rejected, ia.limits) == (ib.n_evals, ib.n_rejected, ib.limits)
    assert ia.n_rejected > 0  # the error control did reject steps
    assert ia.t == pytest.approx(ib.t, rel=1e-9)
    assert ia.dt_min == pytest.approx(ib.dt_min, rel=1e-9)
    assert ia.dt_max == pytest.approx(ib.dt_max, rel=1e-9)
    assert ia.max_overlap == pytest.approx(ib.max_overlap, rel=1e-9)
    # round-off differences only (summation order of the forces, ulp of cos/sin)
    for k in ("x", "y", "theta"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=0, atol=1e-9)
    assert np.array_equal(a.length, st.length) and np.array_equal(a.id, st.id)


def test_kernel_matches_reference_to_the_end_of_the_span():
    """The whole span, with Verlet-list rebuilds, rejected steps and several stages."""
    st, box = small_colony(22, n=25)
    a, ia = relax(st.copy(), P, box, 2e-3)
    b, ib = relax_reference(st.copy(), P, box, 2e-3)
    assert ia.t == ib.t == 2e-3
    assert (ia.n_steps, ia.n_evals, ia.n_rejected) == (ib.n_steps, ib.n_evals, ib.n_rejected)
    assert ia.n_rebuilds > 1 and ia.n_rejected > 0
    for k in ("x", "y", "theta"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=0, atol=1e-9)


def test_stiff_colony_kernel_matches_reference_with_many_stages():
    """A compressed lattice over a span far above 1/ρ: steps of many stages, same result."""
    st, box = dense_colony(60, P, squeeze=0.05, fill=1.0, seed=5)
    p = CellParams(tolerance=1e-2)
    a, ia = relax(st.copy(), p, box, 0.05)
    b, ib = relax_reference(st.copy(), p, box, 0.05)
    assert ia.max_stages == ib.max_stages >= 6
    assert (ia.n_steps, ia.n_evals) == (ib.n_steps, ib.n_evals)
    # round-off (1e-15 µm at these coordinates) grows through the Chebyshev recurrence (its
    # internal amplification is O(s²) for s stages) and the jammed contacts: 1e-8 µm
    for k in ("x", "y", "theta"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=0, atol=1e-8)


def hertz_pair(p, t_span, h0=0.2, l=2.0):
    """Two collinear rods overlapping end to end by h0, relaxed for t_span: (h / exact - 1).

    Each rod feels F = E d0^{1/2} h^{3/2} and moves at F/(ζ l), so the gap closes at twice that:
    dh/dt = -2 E d0^{1/2} h^{3/2}/(ζ l)  =>  d(h^{-1/2})/dt = E d0^{1/2}/(ζ l), i.e.
    h(t) = (h0^{-1/2} + E √d0 t/(ζ l))^{-2}.
    """
    box = Box(40, 40)
    st = CellState.from_arrays([10.0, 10.0 + l + p.d0 - h0], [10.0, 10.0], [0, 0], [l, l])
    st, info = relax(st, p, box, t_span)
    h = p.d0 - (st.x[1] - st.x[0] - l)
    exact = (h0**-0.5 + p.E * math.sqrt(p.d0) * t_span / (p.zeta * l)) ** -2
    # symmetric: no rotation, no sideways motion, centre of mass fixed
    assert np.all(st.theta == 0) and np.all(st.y == 10.0)
    assert st.x.mean() == pytest.approx(10.0 + 0.5 * (l + p.d0 - h0), abs=1e-12)
    return h / exact - 1, exact, info


def test_pair_relaxation_matches_analytic_at_defaults_and_tight():
    """The issue's transient (h0 = 0.2 µm for 0.004 h, exact 0.0365 µm): within 2% at the
    default tolerance, within 0.1% at 1e-6."""
    err, exact, info = hertz_pair(P, 0.004)
    assert exact == pytest.approx(0.0365, abs=1e-4)
    assert abs(err) < 0.02, err
    assert info.n_steps < 30  # explicit Euler at max_move 0.01 took 396 sub-steps for 1%
    err, _, _ = hertz_pair(CellParams(tolerance=1e-6), 0.004)
    assert abs(err) < 1e-3, err


def test_halving_the_tolerance_reduces_the_error_by_the_order():
    """Error per step <= tol with a second-order step (local error ∝ dt³) gives dt ∝ tol^{1/3}
    and a global error ∝ dt² ∝ tol^{2/3}: halving tol divides the error by 2^{2/3} = 1.59. The
    step count is an integer (~50–80 here) and the controller's factor 0.8 err^{-1/3} lands
    each run at a different fraction of tol, so the ratio scatters by ~10%: within 12%."""
    errs = [hertz_pair(CellParams(tolerance=t), 0.004)[0] for t in (4e-6, 2e-6, 1e-6)]
    for e1, e2 in pairwise(errs):
        assert e1 / e2 == pytest.approx(2 ** (2 / 3), rel=0.12), errs


def test_rkc_polynomial_is_second_order_and_stable_on_the_stiffness_bound():
    """On dy/dt = λ y the s-stage recurrence gives y_1 = P_s(z) y_0, z = λ dt:
    P_s(z) = 1 + z + z²/2 + O(z³), and |P_s(z)| <= 1 on [-dt ρ', 0] for the stage count chosen
    for ρ (ρ' = RHO_MARGIN ρ, what the step is stable for)."""

    def P_s(s, z):
        c = rkc_coefficients(s)
        y2, y1 = 1.0, 1.0 + c[2, 1] * z
        for j in range(2, s + 1):
            y2, y1 = (
                y1,
                (1 - c[0, j] - c[1, j])
                + c[0, j] * y1
                + c[1, j] * y2
                + c[2, j] * z * (y1 - c[3, j]),
            )
        return y1

    for s in (2, 3, 10, 50, 200):
        z = 1e-3
        assert P_s(s, -z) == pytest.approx(1 - z + z * z / 2, abs=z**3)
    for dt_rho in (0.5, 3.0, 50.0, 1e3, 1e4):
        s = rkc_stages(dt_rho, 1.0)
        zs = -np.linspace(0.0, RHO_MARGIN * dt_rho, 4001)
        assert np.abs([P_s(s, z) for z in zs]).max() <= 1.0 + 1e-12, (dt_rho, s)
        assert s <= 2 + math.sqrt(1.54 * RHO_MARGIN * dt_rho + 1)  # ~ sqrt(dt ρ), not dt ρ


def test_the_stiffness_bound_does_not_hold_the_step():
    """A compressed lattice over 0.1 h: the steps are many times 1/ρ (explicit Euler's bound),
    each of s ~ (dt ρ)^{1/2} stages, so the force evaluations are a fraction of the T ρ sub-steps
    of Euler (the first steps of the transient are set by accuracy); the Hertz energy falls and
    nothing blows up."""
    st, box = dense_colony(400, P, squeeze=0.05, fill=1.0, seed=3)
    x0, y0, th0 = st.x.copy(), st.y.copy(), st.theta.copy()
    i, j = brute_force_pairs(x0, y0, box, P.l_max + P.d0)
    rho = contact_stiffness(x0, y0, th0, st.length, i, j, box, P.d0, P.E, P.zeta).max()
    e0 = hertz_energy(st, P, box)
    st, info = relax(st, CellParams(tolerance=1e-2), box, 0.1)
    assert info.dt_max * rho > 50 and info.max_stages >= 10
    assert info.n_evals < 0.3 * 0.1 * rho
    assert hertz_energy(st, P, box) < 0.85 * e0  # the lattice expands into its free strip
    assert np.all(np.isfinite(st.x))


def test_max_move_caps_the_step():
    """One step: no centre moves more than max_move d0 at the start velocity."""
    st, box = dense_colony(300, P, squeeze=0.05, fill=1.0, seed=4)
    x0, y0 = st.x.copy(), st.y.copy()
    i, j = brute_force_pairs(x0, y0, box, P.l_max + P.d0)
    fx, fy, tau = contact_forces(x0, y0, st.theta, st.length, i, j, box, P.d0, P.E)
    vx, vy, w = velocities(fx, fy, tau, st.length, P)
    p = CellParams(max_move=1e-3, tolerance=0.1)
    st, info = relax(st, p, box, 1.0, max_steps=1, dt0=1.0)
    assert info.limits[1] == 1
    assert info.dt_max == pytest.approx(
        min(p.max_move * p.d0 / np.hypot(vx, vy).max(),
            p.max_move * p.d0 / (np.abs(w) * (0.5 * st.length + P.r0)).max()), rel=1e-12
    )  # fmt: skip


def test_rotation_rate():
    """A T contact turns the bar with ω = 12 τ/(ζ l³) (one tiny step)."""
    box = Box(40, 40)
    st = CellState.from_arrays([20, 20.2], [20, 21.6], [0, math.pi / 2], [2.0, 2.0])
    fx, fy, tau = contact_forces(st.x, st.y, st.theta, st.length, [0], [1], box, P.d0, P.E)
    st, info = relax(st, P, box, 1e-9)
    assert st.theta[0] == pytest.approx(12 * tau[0] * 1e-9 / (P.zeta * 2.0**3), rel=1e-6)
    assert st.theta[0] < 0  # pushed down right of its centre: clockwise
    assert st.y[0] == pytest.approx(20 + fy[0] * 1e-9 / (P.zeta * 2.0), rel=1e-6)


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
    """A compressed jittered lattice relaxes: the Hertz energy falls call after call."""
    st, box = dense_colony(400, P, squeeze=0.02, fill=1.0, seed=3)
    energies = [hertz_energy(st, P, box)]
    for _ in range(10):
        st, info = relax(st, P, box, 1e-3)
        energies.append(hertz_energy(st, P, box))
    e = np.array(energies)
    assert e[-1] < 0.7 * e[0]
    assert np.all(np.diff(e) < 0)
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
    assert info.limits == (1, 0, 0, 0) and info.n_evals == 1
    assert st.equals(before)


def test_max_steps_and_validation():
    st, box = dense_colony(100, P, squeeze=0.05, fill=1.0)
    st, info = relax(st, P, box, 10.0, max_steps=7)
    assert info.n_steps == 7 and info.t < 10.0
    assert sum(info.limits) + info.n_rejected == 7 and info.limits[0] == 0
    st2, info2 = relax(st, P, box, 0.0)
    assert info2.n_steps == 0
    with pytest.raises(ValueError):
        relax(CellState.from_arrays([1, 2], [1, 1], [0, 0], [3, 3]), P, Box(7, 7), 1.0)
    with pytest.raises(ValueError):
        relax(st, P, box, -1.0)
    with pytest.raises(ValueError, match="dt0 must be"):
        relax(st, P, box, 1.0, dt0=-1.0)
    with pytest.raises(ValueError, match="tolerance must be in"):
        CellParams(tolerance=0.0)


def test_the_proposed_step_carries_over():
    """dt_next of one call is a good first step of the next: no rejections at its start."""
    st, box = dense_colony(200, P, squeeze=0.05, fill=1.0, seed=2)
    st, i1 = relax(st, P, box, 2e-3)
    st2, i2 = relax(st.copy(), P, box, 2e-3, dt0=i1.dt_next)
    _, i3 = relax(st.copy(), P, box, 2e-3)
    assert i2.n_evals < i3.n_evals


def sandwich():
    """A short rod pressed between two long parallel rods, slightly tilted.

    Its torque is -F (both contacts at its ends) for θ > 0 and +F for θ < 0: discontinuous at
    θ = 0, where an explicit step chatters. The long rods are held in place.
    """
    st = CellState.from_arrays(
        [10.0, 10.0, 10.0], [10.0, 9.15, 10.85], [0.02, 0.0, 0.0], [1.0, 3.0, 3.0]
    )
    return st, Box(30.0, 30.0), np.array([False, True, True])


@pytest.mark.parametrize("tol", [1e-3, 2.5e-4, 1e-5])
def test_torque_chatter_is_bracketed_onto_the_switching_orientation(tol):
    """The tilt first decays at |ω| ≈ 12 F/(ζ l³) ≈ 1e3 rad/h, i.e. in ≈ 2e-5 h; then the rod
    sits on θ = 0 (the Filippov solution): its cap tip within the tolerance of it, in a few dozen
    force evaluations (an unbracketed explicit step would chatter at |ω| dt ~ tol, i.e. take
    2e-2 h × 1e3 rad/h × 1 µm / tol ≥ 2e4 steps)."""
    st, box, held = sandwich()
    p = CellParams(tolerance=tol)
    tip = 0.5 * 1.0 + P.r0
    a, info = relax(st.copy(), p, box, 2e-2, held=held)
    assert abs(a.theta[0]) * tip <= tol * p.d0, a.theta[0]
    assert a.y[0] == pytest.approx(10.0, abs=1e-12)  # symmetric: no net force across
    np.testing.assert_array_equal(a.x[1:], st.x[1:])  # held rods did not move
    assert info.n_evals < 100, info
    # the reference too (at the switch round-off picks the side, so the two agree to the
    # bracket only)
    b, ib = relax_reference(st.copy(), p, box, 2e-2, held=held)
    assert abs(b.theta[0]) * tip <= tol * p.d0 and ib.n_evals < 100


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


def test_parallel_contact_loop_is_deterministic_and_matches_serial():
    """The contact loop cut into chunks (one force buffer per thread, summed in chunk order):
    the same chunk count gives the same colony bit for bit, and any count the serial one to
    round-off (the sums are only reordered)."""
    st, box = dense_colony(500, P, squeeze=0.05, fill=1.0, seed=6)
    runs = [relax(st.copy(), P, box, 2e-3, threads=k) for k in (1, 2, 2, 3)]
    (s1, i1), (s2, i2), (s2b, _), (s3, i3) = runs
    assert s2.equals(s2b)
    assert i1.n_evals == i2.n_evals == i3.n_evals
    for other in (s2, s3):
        for k in ("x", "y", "theta"):
            np.testing.assert_allclose(getattr(other, k), getattr(s1, k), rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="threads must be"):
        relax(st.copy(), P, box, 1e-3, threads=0)


_THREADS_SCRIPT = """
import numba
from particles import CellParams, relax
from particles.bench import dense_colony
P = CellParams()
st, box = dense_colony(300, P, squeeze=0.05, fill=1.0, seed=7)
out = []
for nt in (1, 2):
    numba.set_num_threads(nt)
    out.append(relax(st.copy(), P, box, 2e-3, threads=2))
    assert numba.get_num_threads() == nt  # restored after the call
assert out[0][0].equals(out[1][0]) and out[0][1] == out[1][1]
print("same")
"""


def test_the_number_of_threads_does_not_change_the_colony():
    """The per-cell loops run in parallel, their sums serially in cell order: two chunks of the
    contact loop give the same colony bit for bit on one thread as on two (in a process with
    two numba threads, whatever this one has: CI runs with NUMBA_NUM_THREADS=1); the default is
    serial below PARALLEL_MIN_CELLS and numba's thread count from there on."""
    import os
    import subprocess
    import sys

    import numba

    from particles.motion import PARALLEL_MIN_CELLS, _chunks

    env = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    done = subprocess.run([sys.executable, "-c", _THREADS_SCRIPT], env=env,
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "same"
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert _chunks(None, PARALLEL_MIN_CELLS) == 1
    finally:
        numba.set_num_threads(before)
    assert _chunks(None, PARALLEL_MIN_CELLS - 1) == 1
    assert _chunks(None, PARALLEL_MIN_CELLS) == before


def test_kernel_matches_reference_with_chatter_caps_carried_in_and_out():
    """Caps given to a call are the kernel's and the reference's starting caps, and both write
    the same caps back (in the caller's order, whatever the bin sort did)."""
    st, box = small_colony(23, n=30)
    ca = no_chatter(st.n)
    a, _ = relax(st.copy(), P, box, 1e-3, chatter=ca)
    assert (ca >= 0).any()  # some cells were bracketed
    cb = ca.copy()
    a2, ia = relax(a.copy(), P, box, 1e-3, chatter=ca)
    b2, ib = relax_reference(a.copy(), P, box, 1e-3, chatter=cb)
    assert (ia.n_steps, ia.n_evals, ia.n_rejected) == (ib.n_steps, ib.n_evals, ib.n_rejected)
    for k in ("x", "y", "theta"):
        np.testing.assert_allclose(getattr(a2, k), getattr(b2, k), rtol=0, atol=1e-9)
    np.testing.assert_allclose(ca, cb, rtol=1e-9, atol=0)
    # caps change what the call does: the same call without them takes another path
    _, i0 = relax(a.copy(), P, box, 1e-3)
    assert (i0.n_steps, i0.n_evals) != (ia.n_steps, ia.n_evals)


def test_carried_caps_keep_a_rod_on_its_switch_in_fewer_evaluations():
    """The sandwiched rod relaxed in 20 short calls (as the coupling steps of a run): with the
    caps carried from call to call it stays on its switch (cap tip within the tolerance) and
    each call after the first costs fewer force evaluations than when every call has to find
    the switch again."""
    st, box, held = sandwich()
    tip = 0.5 * 1.0 + P.r0
    runs = {}
    for carry in (False, True):
        a = st.copy()
        chat = no_chatter(a.n) if carry else None
        evals, dt0 = [], None
        for _ in range(20):
            a, info = relax(a, P, box, 1e-3, held=held, dt0=dt0, chatter=chat)
            evals.append(info.n_evals)
            dt0 = info.dt_next
        assert abs(a.theta[0]) * tip <= P.tolerance * P.d0
        runs[carry] = evals
    assert sum(runs[True][1:]) < 0.5 * sum(runs[False][1:]), runs


def test_chatter_after_division_keeps_survivors_and_uncaps_daughters():
    st = CellState.from_arrays([5.0, 10.0, 15.0], [5.0, 5.0, 5.0], [0.0, 0.0, 0.0],
                               [3.0, 2.0, 3.0], ready=[True, False, True])  # fmt: skip
    chat = np.array([[0.1, 0.2, 0.3], [1.0, 2.0, 3.0]])
    ids = st.id.copy()

    class Always:  # every ready cell divides, no kick
        def random(self, n):
            return np.zeros(n)

        def uniform(self, lo, hi, size):
            return np.zeros(size)

    st, mothers = divide(st, CellParams(kick=0.0), Box(40.0, 40.0), 0.01, Always())
    assert mothers.size == 2 and st.n == 5
    out = chatter_after_division(chat, ids, st)
    np.testing.assert_array_equal(out[:, 1], chat[:, 1])  # the survivor keeps its caps
    assert (out[:, [0, 2, 3, 4]] == -1.0).all()  # daughters start uncapped
    with pytest.raises(ValueError, match="chatter"):
        relax(st, P, Box(40.0, 40.0), 1e-3, chatter=np.zeros((2, 3)))


def test_small_rotations_by_series_equal_cos_and_sin_to_round_off():
    """The stage rotation's Taylor polynomials (|a| < ROT_SERIES) against the library."""
    from particles.motion import ROT_SERIES, _cos_sin

    a = np.concatenate([np.linspace(-ROT_SERIES, ROT_SERIES, 2001)[1:-1], [0.0, 1e-300, 0.5]])
    cs = np.array([_cos_sin(v) for v in a])
    np.testing.assert_allclose(cs[:, 0], np.cos(a), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(cs[:, 1], np.sin(a), rtol=4.5e-16, atol=0)
